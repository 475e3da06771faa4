//! Registration without a start pose: a global search over a [`SearchRegion`]
//! (docs/global-search.md gives the reasoning and the measurements).
//!
//! Three stages, each cheaper per pose than the next:
//!
//! 1. **Rotations on coarse DRRs** ([`coarse`]): every rotation of a grid over the region
//!    (about 20 degrees apart), each with the translation the images themselves give
//!    (centroids triangulated across views, then the best 2D shift of each view's DRR), ranked
//!    twice: by `1 - NCC` at the best shifts on DRRs of at most 32 px a side (the outline), and
//!    by the method's measure at those poses on views of at most 64 px (the inside).
//! 2. **Candidates refined on small images**: 6 rotations taken in turn from the two rankings,
//!    at least 25 degrees apart, are each registered by the local pipeline (the method's
//!    optimiser: the MRF by default) on views of at most 64 px a side, kept inside the region.
//! 3. **Finalists refined at full size**: the best of them and the best one further than
//!    [`DISTINCT_MM`] from it are registered on the full views; the lower cost at the finest
//!    level wins. When the other costs within [`AMBIGUITY_MARGIN`] of it, the verdict says the
//!    answer is ambiguous.
//!
//! The baseline in the same framework, [`register_multistart`], replaces stage 1 by a fixed
//! grid of starts (rolls every 45 degrees, both orientations, at the region's centre) with
//! wide initial ranges, as multi-start searches do (Otake et al. 2013 with CMA-ES).

pub mod coarse;
mod region;

pub use region::{region_angles, Orientation, RegionAngles, SearchRegion};

use std::time::Instant;

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use serde::Serialize;

use crate::confidence::flag_ambiguity;
use crate::error::{Error, Result};
use crate::eval::mean_tre;
use crate::geometry::{rotation_from_angles_deg, Pose, PoseParams};
use crate::grid::Grid3;
use crate::optim::Objective;
use crate::pyramid::downsample_volume;
use crate::register::{
    check_views, downsampled_view, register_checked, Progress, RegistrationObjective,
    RegistrationOptions, RegistrationResult, View,
};
use crate::volume::Volume;
use coarse::{anatomy_in_world, attenuation_centroid, rotation_grid, score_rotations, CoarseView};

crate::closed_choice! {
    /// How a search without a start finds its candidates (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum GlobalMethod as "global method" {
        /// A rotation grid scored on coarse DRRs with translations from the images
        /// ([`register_global`]). The default.
        #[default]
        Grid = "grid",
        /// A fixed grid of starts refined by the local pipeline ([`register_multistart`]): the
        /// brute-force baseline.
        Multistart = "multistart",
    }
}

crate::closed_choice! {
    /// Where a registration starts (a closed choice): the case file's `[start] search`, the
    /// command line's `--start`.
    #[derive(Default)]
    #[non_exhaustive]
    pub enum StartSearch as "start search" {
        /// From the given start pose, by the local pipeline ([`crate::register()`]). The default.
        #[default]
        Local = "local",
        /// No start pose: the global search over the region ([`register_global`]).
        Global = "global",
        /// No start pose: the multi-start baseline over the region ([`register_multistart`]).
        Multistart = "multistart",
    }
}

/// Where a registration starts: a pose, or a search over a region without one.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Start {
    /// From this pose, by the local pipeline ([`crate::register()`]).
    Pose(Pose),
    /// No start pose: the global search over the region ([`register_global`]).
    Global(SearchRegion),
    /// No start pose: the multi-start baseline over the region ([`register_multistart`]).
    Multistart(SearchRegion),
}

impl Start {
    /// The start pose, when there is one.
    pub fn pose(&self) -> Option<&Pose> {
        match self {
            Start::Pose(p) => Some(p),
            Start::Global(_) | Start::Multistart(_) => None,
        }
    }

    /// The searched region, when there is no start pose.
    pub fn region(&self) -> Option<&SearchRegion> {
        match self {
            Start::Pose(_) => None,
            Start::Global(r) | Start::Multistart(r) => Some(r),
        }
    }

    /// Its kind, by name.
    pub fn search(&self) -> StartSearch {
        match self {
            Start::Pose(_) => StartSearch::Local,
            Start::Global(_) => StartSearch::Global,
            Start::Multistart(_) => StartSearch::Multistart,
        }
    }

    /// A search of kind `search` over `region` (`local` needs a pose: `None`).
    pub fn search_over(search: StartSearch, region: SearchRegion) -> Option<Start> {
        match search {
            StartSearch::Global => Some(Start::Global(region)),
            StartSearch::Multistart => Some(Start::Multistart(region)),
            StartSearch::Local => None,
        }
    }
}

/// Register from `start`: [`crate::register()`] from a pose, [`register_global`] or
/// [`register_multistart`] over a region. The one dispatch of every front end.
pub fn register_from(
    volume: &Volume<f32>,
    views: &[View],
    start: &Start,
    options: &RegistrationOptions,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<RegistrationResult> {
    match start {
        Start::Pose(pose) => crate::register::register(volume, views, pose, options, progress),
        Start::Global(region) => register_global(volume, views, region, options, progress),
        Start::Multistart(region) => register_multistart(volume, views, region, options, progress),
    }
}

/// Rotation grid spacing of stage 1, degrees: any rotation of the region is within about
/// 17 degrees of a grid rotation, inside the local pipeline's reach (25 degrees).
pub const GRID_STEP_DEG: f64 = 20.0;
/// Stage 1's DRRs have at most this many pixels a side.
pub const COARSE_SIDE: usize = 32;
/// Stage 2's views have at most this many pixels a side.
pub const REFINE_SIDE: usize = 64;
/// Candidates taken from stage 1 to stage 2.
pub const CANDIDATES: usize = 6;
/// Stage 1's candidates are at least this far apart in rotation, degrees.
pub const CANDIDATE_SEPARATION_DEG: f64 = 25.0;
/// Two poses further apart than this (mean displacement of the CT's box corners, mm) are
/// different answers: the second finalist is the best candidate this far from the first, and
/// an ambiguity needs a rival this far away.
pub const DISTINCT_MM: f64 = 10.0;
/// A rival whose finest-level cost lies within this fraction of the cost range (from the
/// chosen cost to the measure's worst) of the chosen one makes the answer ambiguous
/// (docs/confidence.md gives the calibration).
pub const AMBIGUITY_MARGIN: f64 = 0.02;
/// The baseline's starts: rolls this far apart (both orientations, tilt 0).
pub const MULTISTART_ROLL_STEP_DEG: f64 = 45.0;

/// One candidate of a global search, as result.json records it.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[non_exhaustive]
pub struct CandidateReport {
    /// Its pose parameters after the stage that last refined it (library parameters).
    pub params: PoseParams,
    /// Its cost there (stage 2's on small views, or the finest level's for a finalist).
    pub cost: f64,
    /// The stage that last refined it: 2 (small views) or 3 (full size, a finalist).
    pub stage: usize,
    /// Mean displacement of the CT's box corners from the chosen pose, mm.
    pub distance_mm: f64,
}

/// What a global search did.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[non_exhaustive]
pub struct GlobalReport {
    /// How its candidates were found.
    pub method: GlobalMethod,
    /// The region searched.
    pub region: SearchRegion,
    /// Rotations scored in stage 1 (the baseline: starts).
    pub rotations_scored: usize,
    /// The candidates, best first; the chosen one has `distance_mm` 0.
    pub candidates: Vec<CandidateReport>,
    /// Index of the chosen candidate in `candidates`.
    pub chosen: usize,
    /// DRRs of the search besides the chosen finalist's own registration (its `levels`):
    /// stages 1 and 2, the other finalist's registration and assessment, and the two
    /// finalists' costs. The result's `drr_count` includes them.
    pub search_drr_count: usize,
    /// Seconds of stages 1 and 2 (the result's `wall_s` is the whole search's).
    pub search_wall_s: f64,
    /// The rival's relative cost gap `(c2 - c1) / (worst - c1)` (`None`: no rival further
    /// than 10 mm, the search's distinct distance).
    pub rival_gap: Option<f64>,
}

/// Every check a global search makes before it renders: the options, the region, the views
/// and a finite volume (no start pose is read).
pub fn check_global_inputs(
    volume: &Volume<f32>,
    views: &[View],
    region: &SearchRegion,
    options: &RegistrationOptions,
) -> Result<()> {
    options.validate()?;
    region.validate()?;
    check_views(views, options.levels)?;
    volume.check_finite()?;
    volume.check_attenuates()
}

/// Register without a start pose: the three stages of the module documentation over
/// `region`, with `options` for the local refinements. The result's pose lies in the region;
/// its `global` field records the candidates.
pub fn register_global(
    volume: &Volume<f32>,
    views: &[View],
    region: &SearchRegion,
    options: &RegistrationOptions,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<RegistrationResult> {
    check_global_inputs(volume, views, region, options)?;
    let started = Instant::now();
    let centre = volume.grid.centre_in_ct();
    let (coarse_views, coarse_volume) = at_most(volume, views, COARSE_SIDE)?;
    let targets: Vec<CoarseView> = coarse_views
        .iter()
        .map(|v| CoarseView::new(v.as_registration_target()))
        .collect();
    let renderer = options
        .renderer
        .build(&coarse_volume, Some(options.slab_voxels))?;
    let rotations = rotation_grid(region, GRID_STEP_DEG);
    progress(Progress::Global {
        stage: format!(
            "scoring {} rotations on {} x {} px",
            rotations.len(),
            coarse_views[0].camera.width(),
            coarse_views[0].camera.height()
        ),
    });
    let m_ct = attenuation_centroid(&coarse_volume);
    let anatomy = anatomy_in_world(&targets);
    let by_shape = score_rotations(&renderer, &targets, &rotations, &m_ct, &anatomy, centre);
    drop(renderer);
    crate::cancel::check()?;
    let (small_views, small_volume) = at_most(volume, views, REFINE_SIDE)?;
    let small_renderer = options
        .renderer
        .build(&small_volume, Some(options.slab_voxels))?;
    let by_measure = ranked_by_the_measure(small_renderer, &small_views, options, &by_shape)?;
    let cameras: Vec<_> = views.iter().map(|v| &v.camera).collect();
    let starts = candidates(region, &cameras, &by_measure, &by_shape);
    // Each rotation is rendered twice: for its shifts, and at its pose for the measure.
    let stage1_drrs = 2 * rotations.len() * views.len();
    search_from(
        volume,
        views,
        region,
        options,
        Search {
            method: GlobalMethod::Grid,
            starts,
            ranges: None,
            small: Some((small_views, small_volume)),
            scored: rotations.len(),
            drrs: stage1_drrs,
            started,
        },
        progress,
    )
}

/// Stage 1's second cue: every pose of `scored` (its translation from the images) costed by
/// the method's own measure on the views of stage 2's size, best first. The shifts' global
/// NCC ranks rotations by the CT's outline, which every rotation of a head matches closely
/// (0.99); the local measure at 64 px sees the inside, but on processed radiographs it can
/// miss what the outline catches: the candidates take from both rankings ([`candidates`]).
fn ranked_by_the_measure(
    renderer: Box<dyn crate::Renderer>,
    views: &[View],
    options: &RegistrationOptions,
    scored: &[coarse::Scored],
) -> Result<Vec<coarse::Scored>> {
    let targets: Vec<View> = views.iter().map(View::as_registration_target).collect();
    let metric = options.metric.build();
    let centre = scored
        .first()
        .map_or_else(Point3::origin, |s| s.pose.centre_in_ct);
    let objective = RegistrationObjective::new(
        renderer,
        &targets,
        metric.as_ref(),
        centre,
        options.drr_value,
    )?;
    let points: Vec<Vec<f64>> = scored.iter().map(|s| s.pose.params.to_vec()).collect();
    let mut ranked: Vec<coarse::Scored> = scored
        .iter()
        .zip(objective.cost_batch(&points))
        .map(|(s, cost)| coarse::Scored { pose: s.pose, cost })
        .collect();
    ranked.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    Ok(ranked)
}

/// Stage 2's starts: [`CANDIDATES`] poses taken in turn from the two rankings of stage 1
/// (the measure's first, then the outline's: each cue catches rotations the other ranks
/// low), each moved into the region and at least [`CANDIDATE_SEPARATION_DEG`] from those
/// already taken.
fn candidates(
    region: &SearchRegion,
    cameras: &[&crate::Camera],
    by_measure: &[coarse::Scored],
    by_shape: &[coarse::Scored],
) -> Vec<Pose> {
    let mut by_shape = by_shape.to_vec();
    by_shape.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    let mut queues = [by_measure.iter(), by_shape.iter()];
    let mut starts: Vec<Pose> = Vec::new();
    let mut exhausted = [false; 2];
    let mut turn = 0;
    while starts.len() < CANDIDATES && !exhausted.iter().all(|&e| e) {
        let queue = &mut queues[turn % 2];
        let next = queue.find_map(|s| {
            into_region(region, &s.pose, cameras).filter(|pose| {
                starts
                    .iter()
                    .all(|p| rotation_between_deg(p, pose) >= CANDIDATE_SEPARATION_DEG)
            })
        });
        match next {
            Some(pose) => starts.push(pose),
            None => exhausted[turn % 2] = true,
        }
        turn += 1;
    }
    starts
}

/// The brute-force baseline: the local pipeline (with `options`, its initial ranges widened
/// to half the start grid's spacing) from a fixed grid of starts over the region, then the
/// same finalists and choice as [`register_global`].
pub fn register_multistart(
    volume: &Volume<f32>,
    views: &[View],
    region: &SearchRegion,
    options: &RegistrationOptions,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<RegistrationResult> {
    check_global_inputs(volume, views, region, options)?;
    let started = Instant::now();
    let centre = volume.grid.centre_in_ct();
    let cameras: Vec<_> = views.iter().map(|v| &v.camera).collect();
    let [from, to] = region.roll_deg;
    let rolls = (((to - from) / MULTISTART_ROLL_STEP_DEG).round() as usize).max(1);
    let mut starts = Vec::new();
    for &feet in region.orientation.flips() {
        for k in 0..rolls {
            let roll = from + (to - from) * (k as f64 + 0.5) / rolls as f64;
            let r = region::rotation_of(&Vector3::z(), feet, roll);
            let pose = region::pose_of(&r, &Point3::origin(), centre);
            if region.contains(&pose, cameras.iter().copied()) {
                starts.push(pose);
            }
        }
    }
    let half = 0.5 * MULTISTART_ROLL_STEP_DEG;
    let scored = starts.len();
    search_from(
        volume,
        views,
        region,
        options,
        Search {
            method: GlobalMethod::Multistart,
            starts,
            ranges: Some([2.0 * half, 2.0 * half, 2.0 * half, half, half, half]),
            small: None,
            scored,
            drrs: 0,
            started,
        },
        progress,
    )
}

/// Stage 1's outcome: where stages 2 and 3 start.
struct Search {
    method: GlobalMethod,
    starts: Vec<Pose>,
    /// Stage 2's initial ranges, when not the options' own.
    ranges: Option<PoseParams>,
    /// The views and volume of at most [`REFINE_SIDE`] px, when stage 1 made them already.
    small: Option<(Vec<View>, Volume<f32>)>,
    scored: usize,
    drrs: usize,
    started: Instant,
}

/// A refined candidate.
struct Refined {
    result: RegistrationResult,
    stage: usize,
}

/// Stages 2 and 3 from `search.starts`: stage 2 with `search.ranges` in place of the
/// options' initial ranges when given, stage 3 with `options` as they are.
fn search_from(
    volume: &Volume<f32>,
    views: &[View],
    region: &SearchRegion,
    options: &RegistrationOptions,
    mut search: Search,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<RegistrationResult> {
    if search.starts.is_empty() {
        return Err(Error::invalid(
            "search region",
            "a region with a pose whose CT centre projects inside every detector",
            format!("{region:?}"),
        ));
    }
    let stage2_options = RegistrationOptions {
        ranges: search.ranges.unwrap_or(options.ranges),
        ..options.clone()
    };
    let small = match search.small.take() {
        Some(small) => small,
        None => at_most(volume, views, REFINE_SIDE)?,
    };
    let (mut refined, stage2_drrs) =
        refine_on_small_views(small, region, &stage2_options, &search.starts, progress)?;
    let drrs = search.drrs + stage2_drrs;
    let search_wall_s = search.started.elapsed().as_secs_f64();
    let grid = &volume.grid;
    let mut finalists = vec![0];
    if let Some(second) = (1..refined.len()).find(|&i| {
        pose_distance_mm(grid, &refined[0].result.pose, &refined[i].result.pose) > DISTINCT_MM
    }) {
        finalists.push(second);
    }
    for (n, &i) in finalists.iter().enumerate() {
        progress(Progress::Global {
            stage: format!(
                "refining finalist {} of {} at full size",
                n + 1,
                finalists.len()
            ),
        });
        let start = refined[i].result.pose;
        let result = register_checked(volume, views, &start, options, Some(region), &mut |_| {})?;
        refined[i] = Refined { result, stage: 3 };
    }
    choose(
        volume,
        views,
        region,
        options,
        refined,
        &finalists,
        search,
        drrs,
        search_wall_s,
    )
}

/// Stage 2: each start registered on the views of at most [`REFINE_SIDE`] px (and the volume
/// downsampled with them), inside the region;
/// the refined candidates best first, and the DRRs they took.
fn refine_on_small_views(
    (small_views, small_volume): (Vec<View>, Volume<f32>),
    region: &SearchRegion,
    options: &RegistrationOptions,
    starts: &[Pose],
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<(Vec<Refined>, usize)> {
    let small_options = RegistrationOptions {
        levels: options.levels.min(max_levels(&small_views)),
        ..options.clone()
    };
    let (w, h) = (
        small_views[0].camera.width(),
        small_views[0].camera.height(),
    );
    let mut drrs = 0;
    let mut refined = Vec::new();
    for (i, start) in starts.iter().enumerate() {
        progress(Progress::Global {
            stage: format!(
                "refining candidate {} of {} on {w} x {h} px",
                i + 1,
                starts.len()
            ),
        });
        let result = register_checked(
            &small_volume,
            &small_views,
            start,
            &small_options,
            Some(region),
            &mut |_| {},
        )?;
        drrs += result.drr_count + result.confidence.drr_count;
        refined.push(Refined { result, stage: 2 });
    }
    refined.sort_by(|a, b| a.result.final_cost.total_cmp(&b.result.final_cost));
    Ok((refined, drrs))
}

/// The finalist of lower finest-level cost, with the report of every candidate and the
/// ambiguity test against the other finalist.
#[allow(
    clippy::too_many_arguments,
    reason = "the stages' outcomes, passed once"
)]
fn choose(
    volume: &Volume<f32>,
    views: &[View],
    region: &SearchRegion,
    options: &RegistrationOptions,
    mut refined: Vec<Refined>,
    finalists: &[usize],
    search: Search,
    search_drrs: usize,
    search_wall_s: f64,
) -> Result<RegistrationResult> {
    let (costs, worst) = finest_costs(volume, views, options, &refined, finalists)?;
    let best_n = (0..finalists.len())
        .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))
        .expect("one finalist");
    let chosen = finalists[best_n];
    let chosen_pose = refined[chosen].result.pose;
    let grid = &volume.grid;
    // Two finalists that ended at one pose are one answer: no rival.
    let rival_gap = (finalists.len() > 1)
        .then(|| 1 - best_n)
        .filter(|&other| {
            let other_pose = refined[finalists[other]].result.pose;
            pose_distance_mm(grid, &chosen_pose, &other_pose) > DISTINCT_MM
        })
        .map(|other| (costs[other] - costs[best_n]) / (worst - costs[best_n]).max(1e-12));
    let mut candidates: Vec<CandidateReport> = refined
        .iter()
        .map(|r| CandidateReport {
            params: r.result.pose.params,
            cost: r.result.final_cost,
            stage: r.stage,
            distance_mm: pose_distance_mm(grid, &chosen_pose, &r.result.pose),
        })
        .collect();
    // Finalists first (the chosen one at index 0), then the others by their stage-2 cost.
    let mut order: Vec<usize> = vec![chosen];
    order.extend(finalists.iter().copied().filter(|&i| i != chosen));
    order.extend((0..refined.len()).filter(|i| !finalists.contains(i)));
    candidates = order.iter().map(|&i| candidates[i].clone()).collect();
    // The other finalist's full-size registration and assessment, and the two costs on one
    // objective, are the search's work too.
    let other_finalists: usize = finalists
        .iter()
        .filter(|&&i| i != chosen)
        .map(|&i| refined[i].result.drr_count + refined[i].result.confidence.drr_count)
        .sum();
    let search_drrs = search_drrs + other_finalists + finalists.len() * views.len();
    let mut result = refined.swap_remove(chosen).result;
    if let Some(gap) = rival_gap {
        let rival = &candidates[1];
        flag_ambiguity(
            &mut result.confidence,
            gap,
            rival.distance_mm,
            AMBIGUITY_MARGIN,
        );
    }
    result.drr_count += search_drrs;
    result.wall_s = search.started.elapsed().as_secs_f64() - result.confidence.wall_s;
    result.global = Some(GlobalReport {
        method: search.method,
        region: region.clone(),
        rotations_scored: search.scored,
        candidates,
        chosen: 0,
        search_drr_count: search_drrs,
        search_wall_s,
        rival_gap,
    });
    Ok(result)
}

/// The finalists' costs on one objective (the finest level, every pixel: the same numbers
/// for both) and that objective's worst value.
fn finest_costs(
    volume: &Volume<f32>,
    views: &[View],
    options: &RegistrationOptions,
    refined: &[Refined],
    finalists: &[usize],
) -> Result<(Vec<f64>, f64)> {
    let targets: Vec<View> = views.iter().map(View::as_registration_target).collect();
    let renderer = options.renderer.build(volume, Some(options.slab_voxels))?;
    let metric = options.metric.build();
    let centre = volume.grid.centre_in_ct();
    let objective = RegistrationObjective::new(
        renderer,
        &targets,
        metric.as_ref(),
        centre,
        options.drr_value,
    )?;
    let points: Vec<Vec<f64>> = finalists
        .iter()
        .map(|&i| refined[i].result.pose.params.to_vec())
        .collect();
    Ok((objective.cost_batch(&points), objective.worst_cost()))
}

/// The largest pyramid depth views allow (their smallest side at least 8 px on the coarsest).
fn max_levels(views: &[View]) -> usize {
    let side = views
        .iter()
        .map(|v| v.camera.width().min(v.camera.height()))
        .min()
        .unwrap_or(8);
    let mut levels = 1;
    while levels < 12 && side >= 8 << levels {
        levels += 1;
    }
    levels
}

/// The views downsampled until their largest side is at most `side` px, and the volume
/// downsampled as often (while it keeps 16 voxels a side).
fn at_most(volume: &Volume<f32>, views: &[View], side: usize) -> Result<(Vec<View>, Volume<f32>)> {
    let mut views = views.to_vec();
    let mut volume = volume.clone();
    while views
        .iter()
        .any(|v| v.camera.width().max(v.camera.height()) > side)
    {
        views = views.iter().map(downsampled_view).collect::<Result<_>>()?;
        if volume.grid.dims.iter().all(|&n| n >= 32) {
            volume = downsample_volume(&volume)?;
        }
    }
    Ok((views, volume))
}

/// The pose moved into the region when only its translation leaves it (each axis clamped to
/// the box); `None` when its rotation is outside or its centre does not project inside every
/// detector.
fn into_region(region: &SearchRegion, pose: &Pose, cameras: &[&crate::Camera]) -> Option<Pose> {
    let mut centre = SearchRegion::centre_in_world(pose);
    for i in 0..3 {
        let h = region.translation_mm[i];
        centre[i] = centre[i].clamp(-h, h);
    }
    let r = rotation_from_angles_deg([pose.params[3], pose.params[4], pose.params[5]]);
    let moved = region::pose_of(&r, &centre, pose.centre_in_ct);
    region
        .contains(&moved, cameras.iter().copied())
        .then_some(moved)
}

/// The angle between two poses' rotations, degrees.
fn rotation_between_deg(a: &Pose, b: &Pose) -> f64 {
    let ra: Matrix3<f64> = rotation_from_angles_deg([a.params[3], a.params[4], a.params[5]]);
    let rb: Matrix3<f64> = rotation_from_angles_deg([b.params[3], b.params[4], b.params[5]]);
    Rotation3::from_matrix_unchecked(ra.transpose() * rb)
        .angle()
        .to_degrees()
}

/// The mean displacement of the CT's eight box corners between two poses, mm: how different
/// two answers are, whatever the parameters.
pub fn pose_distance_mm(grid: &Grid3, a: &Pose, b: &Pose) -> f64 {
    let ct_from_index = grid.ct_from_index();
    let corners: Vec<Point3<f64>> = (0..8)
        .map(|c: usize| {
            let at = |axis: usize| {
                if c & (1 << axis) == 0 {
                    -0.5
                } else {
                    grid.dims[axis] as f64 - 0.5
                }
            };
            let idx = nalgebra::Vector4::new(at(0), at(1), at(2), 1.0);
            Point3::from((ct_from_index * idx).xyz())
        })
        .collect();
    mean_tre(&a.world_from_ct(), &b.world_from_ct(), &corners)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::confidence::Verdict;
    use crate::eval::{default_target_points, score};
    use crate::geometry::CArm;
    use crate::phantom::{head_phantom, PhantomOptions};
    use crate::render::{render, DrrValue, RayMarcher};

    /// A small phantom (32^3 voxels of 6 mm) and its AP and lateral views of 48 px of 5 mm.
    fn small_setup(mirrored: bool) -> (Volume<f32>, Vec<crate::Camera>) {
        let mut volume = head_phantom(&PhantomOptions {
            seed: 2,
            dims: [32; 3],
            voxel_mm: 6.0,
        })
        .unwrap();
        if mirrored {
            // The left half copied onto the right: a left-right symmetric head.
            let [nx, ny, nz] = volume.grid.dims;
            for k in 0..nz {
                for j in 0..ny {
                    for i in nx / 2..nx {
                        let row = (k * ny + j) * nx;
                        volume.data[row + i] = volume.data[row + nx - 1 - i];
                    }
                }
            }
        }
        let cameras = [0.0, 90.0]
            .iter()
            .map(|&a| {
                CArm::reference(48, 48, 5.0)
                    .with_angles(a, 0.0)
                    .camera()
                    .unwrap()
            })
            .collect();
        (volume, cameras)
    }

    fn pose_at(
        volume: &Volume<f32>,
        tilt_deg: f64,
        azimuth_deg: f64,
        feet: bool,
        roll_deg: f64,
        centre_world: [f64; 3],
    ) -> Pose {
        let (t, a) = (tilt_deg.to_radians(), azimuth_deg.to_radians());
        let d = Vector3::new(t.sin() * a.cos(), t.sin() * a.sin(), t.cos());
        let r = region::rotation_of(&d, feet, roll_deg);
        region::pose_of(&r, &Point3::from(centre_world), volume.grid.centre_in_ct())
    }

    fn views_at(volume: &Volume<f32>, cameras: &[crate::Camera], truth: &Pose) -> Vec<View> {
        let renderer = RayMarcher::new(volume, None).unwrap();
        cameras
            .iter()
            .zip(["ap", "lateral"])
            .map(|(c, name)| {
                View::new(
                    name,
                    c.clone(),
                    render(&renderer, c, &truth.world_from_ct(), DrrValue::LineIntegral),
                )
            })
            .collect()
    }

    fn options() -> RegistrationOptions {
        RegistrationOptions::default().with_levels(2)
    }

    #[test]
    fn truths_off_any_grid_are_found_from_no_start() {
        let (volume, cameras) = small_setup(false);
        let points = default_target_points(&volume.grid);
        let region = SearchRegion::default();
        // Rolls of 37, 143 and 251 degrees, tilts and translations off the 20-degree grid,
        // one of them feet-first.
        let truths = [
            pose_at(&volume, 13.0, 71.0, false, 37.0, [23.0, -31.0, 12.0]),
            pose_at(&volume, 31.0, 200.0, true, 143.0, [-41.0, 17.0, -27.0]),
            pose_at(&volume, 38.0, 305.0, false, 251.0, [8.0, 44.0, 36.0]),
        ];
        for truth in truths {
            assert!(region.contains(&truth, &cameras));
            let views = views_at(&volume, &cameras, &truth);
            let result =
                register_global(&volume, &views, &region, &options(), &mut |_| {}).unwrap();
            let found = score(&truth, &result.pose, cameras.iter(), &points);
            assert!(
                found.tre_mm < 2.0,
                "truth {:?}: TRE {} mm",
                truth.params,
                found.tre_mm
            );
            assert!(region.contains(&result.pose, &cameras));
            let report = result.global.as_ref().unwrap();
            assert_eq!(report.candidates[report.chosen].distance_mm, 0.0);
            // Every DRR is counted once: the chosen finalist's levels and the search's.
            let levels: usize = result.levels.iter().map(|l| l.drr_count).sum();
            assert_eq!(result.drr_count, levels + report.search_drr_count);
            assert!(report.search_drr_count > 2 * report.rotations_scored);
            // Noise-free targets can leave the local verdict doubtful (each view's step is
            // many of its tiny standard deviations); never failed, never ambiguous.
            let reasons = &result.confidence.reasons;
            assert_ne!(result.confidence.verdict, Verdict::Failed, "{reasons:?}");
            assert!(
                !reasons.iter().any(|r| r.starts_with("ambiguous")),
                "{reasons:?}"
            );
        }
    }

    #[test]
    fn translations_from_the_images_land_near_the_truth() {
        let (volume, cameras) = small_setup(false);
        let truth = pose_at(&volume, 20.0, 40.0, false, -60.0, [35.0, -25.0, 45.0]);
        let views = views_at(&volume, &cameras, &truth);
        let (coarse_views, coarse_volume) = at_most(&volume, &views, COARSE_SIDE).unwrap();
        let targets: Vec<CoarseView> = coarse_views.into_iter().map(CoarseView::new).collect();
        let renderer = RayMarcher::new(&coarse_volume, None).unwrap();
        let m_ct = attenuation_centroid(&coarse_volume);
        let r = rotation_from_angles_deg([truth.params[3], truth.params[4], truth.params[5]]);
        // From the centroids alone, then with the best shifts at the true rotation.
        let anatomy = anatomy_in_world(&targets);
        let true_anatomy = truth.world_from_ct() * m_ct;
        assert!(
            (anatomy - true_anatomy).norm() < 10.0,
            "centroids: {anatomy} vs {true_anatomy}"
        );
        let scored = score_rotations(
            &renderer,
            &targets,
            &[r],
            &m_ct,
            &anatomy,
            truth.centre_in_ct,
        );
        let centre = SearchRegion::centre_in_world(&scored[0].pose);
        let true_centre = SearchRegion::centre_in_world(&truth);
        // Within one coarse pixel at the isocentre (24 px of 10 mm, magnification 1.5: 6.7 mm).
        assert!(
            (centre - true_centre).norm() < 6.7,
            "{centre} vs {true_centre}"
        );
    }

    #[test]
    fn a_region_without_the_truth_returns_a_pose_inside_it_and_no_ok() {
        let (volume, cameras) = small_setup(false);
        let truth = pose_at(&volume, 10.0, 0.0, true, 20.0, [10.0, 0.0, -20.0]);
        let views = views_at(&volume, &cameras, &truth);
        let region = SearchRegion {
            orientation: Orientation::HeadFirst,
            ..SearchRegion::default()
        };
        let result = register_global(&volume, &views, &region, &options(), &mut |_| {}).unwrap();
        assert!(region.contains(&result.pose, &cameras));
        assert_ne!(
            result.confidence.verdict,
            Verdict::Ok,
            "{:?}",
            result.confidence
        );
    }

    #[test]
    fn a_left_right_symmetric_head_seen_from_the_front_is_ambiguous() {
        let (volume, cameras) = small_setup(true);
        let truth = pose_at(&volume, 15.0, 110.0, false, 25.0, [-12.0, 20.0, 15.0]);
        let views = views_at(&volume, &cameras[..1], &truth);
        let region = SearchRegion::default();
        let result = register_global(&volume, &views, &region, &options(), &mut |_| {}).unwrap();
        let report = result.global.as_ref().unwrap();
        assert!(
            report.rival_gap.is_some_and(|g| g < AMBIGUITY_MARGIN),
            "{report:?}"
        );
        assert_eq!(result.confidence.verdict, Verdict::Doubtful);
        assert!(result
            .confidence
            .reasons
            .iter()
            .any(|r| r.starts_with("ambiguous")));
    }
}
