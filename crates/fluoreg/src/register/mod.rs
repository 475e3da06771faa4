//! The registration pipeline: pyramid levels x (renderer, metric, optimiser).
//!
//! For every level from coarse to fine, the volume, the target images and the cameras are
//! taken at that level's resolution, the metric is prepared on each target, and the optimiser
//! minimises `C(p) = sum_k w_k cost_k(DRR_k(p), J_k) / sum_k w_k` over the six pose parameters
//! (Zikic et al. 2010, eq. 1, with optional view weights), starting where the previous level
//! ended.

mod assessment;
mod detect_intensity;
mod intensity;
mod levels;
mod objective;
mod options;
mod sample;

pub use detect_intensity::{
    choose_intensity_model, detect_intensity_model, IntensityCues, IntensityDetection,
};
pub use intensity::IntensityModel;
pub use levels::{build_levels, Level};
pub(crate) use levels::{downsampled_view, matched_volume};
pub use objective::{GuardCounts, RegistrationObjective, SearchGuard};
pub use options::{
    deprecated_method_keys, OptimizerChoice, RegistrationOptions, DEFAULT_COARSE_SLAB_VOXELS,
    RENAMED_METHOD_KEYS,
};
pub(crate) use sample::row_spans;
pub use sample::{support_radius, PixelSample};

use std::time::Instant;

use serde::Serialize;

use assessment::{render_evidence, AssessedView};

use crate::confidence::{assess, Confidence, ConfidenceThresholds, Evidence};
use crate::error::{Error, Result};
use crate::geometry::{Camera, Pose, PoseParams};
use crate::global::{GlobalReport, SearchRegion};
use crate::metric::{Mask, Metric};
use crate::optim::{IterationRecord, LevelOptimizer, LevelPlan, Objective, Termination};
use crate::render::Renderer;
use crate::volume::{Image2, Volume};

/// One X-ray view: its calibrated camera, the target image (same size as the detector), an
/// optional mask of the pixels to use, and its weight in the multi-view cost.
#[derive(Clone, Debug)]
pub struct View {
    /// A name for logs and files, e.g. `ap`.
    pub name: String,
    /// The view's geometry.
    pub camera: Camera,
    /// The X-ray (or target DRR), row-major, `camera.width() x camera.height()`.
    pub image: Image2<f32>,
    /// Pixels to use (`true`); `None` uses all.
    pub mask: Option<Mask>,
    /// Weight `w_k > 0` in `C = sum_k w_k cost_k / sum_k w_k`. Default 1.
    pub weight: f64,
    /// What the image's values are; [`register`] converts it to a target once
    /// ([`IntensityModel::registration_target`]). Default `line-integral`.
    pub intensity: IntensityModel,
}

impl View {
    /// A view with no mask and weight 1.
    pub fn new(name: impl Into<String>, camera: Camera, image: Image2<f32>) -> Self {
        Self {
            name: name.into(),
            camera,
            image,
            mask: None,
            weight: 1.0,
            intensity: IntensityModel::LineIntegral,
        }
    }

    /// The same view with a mask.
    pub fn with_mask(mut self, mask: Mask) -> Self {
        self.mask = Some(mask);
        self
    }

    /// The view with its image converted to what the measures compare DRRs with
    /// ([`IntensityModel::registration_target`]) and its mask to the pixels they use
    /// ([`IntensityModel::registration_mask`]); its model is then `line-integral` for a
    /// converted raw image.
    pub fn as_registration_target(&self) -> View {
        let image = self
            .intensity
            .registration_target(&self.image, self.mask.as_ref());
        let mask = self
            .intensity
            .registration_mask(&self.image, self.mask.as_ref());
        let intensity = match self.intensity {
            IntensityModel::Raw => IntensityModel::LineIntegral,
            other => other,
        };
        View {
            image,
            mask,
            intensity,
            ..self.clone()
        }
    }

    /// The same view with another intensity model.
    pub fn with_intensity(mut self, intensity: IntensityModel) -> Self {
        self.intensity = intensity;
        self
    }

    /// The same view with another weight.
    pub fn with_weight(mut self, weight: f64) -> Self {
        self.weight = weight;
        self
    }
}

/// What a registration reports while it runs.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub enum Progress<'a> {
    /// A pyramid level starts.
    Level {
        /// The level (0 = finest).
        level: usize,
        /// Number of levels.
        levels: usize,
        /// Detector size of the first view at this level.
        detector: (usize, usize),
        /// Smallest voxel size at this level, mm.
        voxel_mm: f64,
    },
    /// An optimiser iteration ended.
    Iteration(&'a IterationRecord),
    /// A global search moved on to another stage (`stage` says which, in words); its local
    /// refinements report nothing else.
    Global {
        /// What it does now, e.g. `refining candidate 2 of 6 on 64 x 64 px`.
        stage: String,
    },
}

/// Per-level figures.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct LevelSummary {
    /// The level (0 = finest).
    pub level: usize,
    /// Detector size of the first view (columns, rows).
    #[serde(rename = "detector_px")]
    pub detector: (usize, usize),
    /// Smallest voxel size, mm.
    pub voxel_mm: f64,
    /// Iterations made at this level.
    pub iterations: usize,
    /// Why the optimiser stopped on this level.
    pub termination: Termination,
    /// DRRs rendered at this level (all views).
    pub drr_count: usize,
    /// Wall time, seconds.
    pub wall_s: f64,
}

/// The outcome of a registration.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct RegistrationResult {
    /// The pose found.
    pub pose: Pose,
    /// The mean cost over views at the found pose, finest level.
    pub final_cost: f64,
    /// Cost evaluations (one evaluation = one pose, all views), all levels: the objectives'
    /// count, the same one the history's records carry.
    pub cost_evaluations: usize,
    /// DRRs rendered, all views and levels (the final cost included).
    pub drr_count: usize,
    /// Wall time, seconds (pyramid building included).
    pub wall_s: f64,
    /// Every iteration, all levels.
    pub history: Vec<IterationRecord>,
    /// One entry per level, in run order (coarse to fine).
    pub levels: Vec<LevelSummary>,
    /// How sure the result is ([`Confidence`], docs/confidence.md); its DRRs and time are its own, not in
    /// `drr_count` and `wall_s`.
    pub confidence: Confidence,
    /// What the search guard did ([`RegistrationOptions::search_bound`],
    /// [`RegistrationOptions::min_coverage`]).
    pub search: SearchReport,
    /// What the global search did (`None` for a registration from a given start).
    pub global: Option<GlobalReport>,
}

/// A found pose this close to the global search's region boundary (degrees of tilt or roll,
/// mm of translation) lies at the bound: the search was stopped by the region. About 2 % of
/// the default region lies this close to its edge (1 % by tilt, 0.75 % by translation), the
/// price of calling every stop at the edge `failed`.
pub const REGION_EDGE: f64 = 0.25;

/// What the search guard did over a registration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
#[non_exhaustive]
pub struct SearchReport {
    /// Poses the optimiser asked for beyond the search bound (charged the worst cost).
    pub poses_outside_bound: usize,
    /// View DRRs that showed too little of the CT (charged the view's worst cost).
    pub drrs_without_ct: usize,
    /// The found pose lies within 2 % of the bound on some parameter: the search was stopped
    /// by the bound, not by the images, and the result should not be trusted.
    pub at_bound: bool,
}

/// Register `volume` (mu in 1/mm, in its CT frame) to the views, starting from `initial`
/// (whose rotation centre is kept). `progress` is called on the calling thread.
///
/// ```
/// use fluoreg::eval::{default_target_points, score};
/// use fluoreg::{head_phantom, register, render, CArm, DrrValue, PhantomOptions, Pose};
/// use fluoreg::{RayMarcher, RegistrationOptions, View};
///
/// // A small phantom, and AP and lateral targets rendered 5 mm / 3 degrees from the start.
/// let volume = head_phantom(&PhantomOptions { seed: 0, dims: [32; 3], voxel_mm: 6.0 })?;
/// let centre = volume.grid.centre_in_ct();
/// let truth = Pose::new([4.0, -3.0, 2.0, 2.0, 0.0, -3.0], centre);
/// let renderer = RayMarcher::new(&volume, None)?;
/// let mut views = Vec::new();
/// for (name, primary_deg) in [("ap", 0.0), ("lateral", 90.0)] {
///     let camera = CArm::reference(48, 48, 5.0).with_angles(primary_deg, 0.0).camera()?;
///     let target = render(&renderer, &camera, &truth.world_from_ct(), DrrValue::LineIntegral);
///     views.push(View::new(name, camera, target));
/// }
/// let start = Pose::new([0.0; 6], centre);
/// let options = RegistrationOptions::default().with_levels(2);
/// let result = register(&volume, &views, &start, &options, &mut |_| {})?;
/// let points = default_target_points(&volume.grid);
/// let found = score(&truth, &result.pose, views.iter().map(|v| &v.camera), &points);
/// assert!(found.tre_mm < 1.0, "TRE {} mm", found.tre_mm);
/// # Ok::<(), fluoreg::Error>(())
/// ```
pub fn register(
    volume: &Volume<f32>,
    views: &[View],
    initial: &Pose,
    options: &RegistrationOptions,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<RegistrationResult> {
    check_inputs(volume, views, initial, options)?;
    register_checked(volume, views, initial, options, None, progress)
}

/// [`register`] on inputs already checked, the search kept inside `region` when one is given
/// (the global search's refinements: the region replaces the bound about the start, and a
/// found pose at the region's edge is reported `at_bound`).
pub(crate) fn register_checked(
    volume: &Volume<f32>,
    views: &[View],
    initial: &Pose,
    options: &RegistrationOptions,
    region: Option<&SearchRegion>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<RegistrationResult> {
    let started = Instant::now();
    let smallest_side = views
        .iter()
        .map(|v| v.camera.width().min(v.camera.height()))
        .min()
        .unwrap_or(0);
    let depth = options.pyramid_depth(smallest_side);
    let line_integral: Vec<bool> = views
        .iter()
        .map(|v| v.intensity == IntensityModel::LineIntegral)
        .collect();
    let targets: Vec<View> = views.iter().map(View::as_registration_target).collect();
    // A processed view's own exclusions may leave nothing: refused as an empty mask is.
    check_views(&targets, options.levels)?;
    let centre_in_world = initial.world_from_ct() * volume.grid.centre_in_ct();
    let levels = build_levels(volume, &targets, options, depth, &centre_in_world)?;
    let metric = options.metric.build();
    let mut optimizer = options.level_optimizer();
    let mut run = Run::from(initial);
    for level in &levels {
        crate::cancel::check()?;
        progress(Progress::Level {
            level: level.index,
            levels: depth,
            detector: level.detector(),
            voxel_mm: level.voxel_mm,
        });
        let context = LevelContext {
            level,
            metric: metric.as_ref(),
            centre_in_ct: initial.centre_in_ct,
            start: &initial.params,
            line_integral: &line_integral,
            options,
            region,
        };
        let renderer = options
            .renderer
            .build(&level.volume, Some(level.slab_voxels))?;
        run.level(&context, renderer, optimizer.as_mut(), progress)?;
        crate::cancel::check()?;
    }
    run.finish(initial, options, region, &metric.name(), started)
}

/// Every check [`register`] makes of its inputs before it renders anything, for callers that
/// want to refuse a case without registering it (`fluoreg info case.toml`): the options, the
/// views (sizes, weights, finite pixels, a mask that keeps something, an image that is not
/// constant, unique plain names), a finite volume, and a finite start at which the CT projects
/// onto every detector.
pub fn check_inputs(
    volume: &Volume<f32>,
    views: &[View],
    initial: &Pose,
    options: &RegistrationOptions,
) -> Result<()> {
    options.validate()?;
    check_views(views, options.levels)?;
    volume.check_finite()?;
    volume.check_attenuates()?;
    if let Some(i) = initial.params.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            format!("initial pose parameter {i}"),
            "a finite value",
            initial.params[i],
        ));
    }
    check_start_in_view(volume, views, initial)
}

/// What one level's run needs besides the renderer and the optimiser.
struct LevelContext<'a> {
    level: &'a Level<'a>,
    metric: &'a dyn Metric,
    centre_in_ct: nalgebra::Point3<f64>,
    /// The registration's start: the centre of the search bound.
    start: &'a [f64],
    /// Per view, whether its target was given as line integrals (a DRR-like image, on which
    /// the confidence's linear-model tests apply; `raw` and `processed` images are real
    /// radiographs, which no DRR explains up to noise).
    line_integral: &'a [bool],
    options: &'a RegistrationOptions,
    /// The global search's region, in place of the bound about the start.
    region: Option<&'a SearchRegion>,
}

/// A registration in progress: where it is, and what it has counted and recorded.
struct Run {
    params: Vec<f64>,
    history: Vec<IterationRecord>,
    levels: Vec<LevelSummary>,
    evaluations: usize,
    drrs: usize,
    final_cost: f64,
    /// What the finest level rendered for the confidence assessment.
    evidence: Option<Evidence>,
    guard: GuardCounts,
}

impl From<&Pose> for Run {
    /// A run about to start at `initial`.
    fn from(initial: &Pose) -> Self {
        Self {
            params: initial.params.to_vec(),
            history: Vec::new(),
            levels: Vec::new(),
            evaluations: 0,
            drrs: 0,
            final_cost: f64::NAN,
            evidence: None,
            guard: GuardCounts::default(),
        }
    }
}

/// The pixels each view traces and scores at one level: a sample of them
/// (`sample_rays`), or with masks each mask (and the support the measure reads around it);
/// `None`: every pixel of every view.
fn level_samples(context: &LevelContext<'_>) -> Option<Vec<PixelSample>> {
    let views = &context.level.views;
    let metric = &context.options.metric;
    if let Some(rays) = context.options.sample_rays {
        return Some(PixelSample::for_views(views, rays, metric));
    }
    if views.iter().all(|v| v.mask.is_none()) {
        return None;
    }
    let support = support_radius(metric);
    Some(
        views
            .iter()
            .map(|v| match &v.mask {
                Some(mask) => PixelSample::within_mask(mask, support),
                None => {
                    let (w, h) = (v.camera.width(), v.camera.height());
                    PixelSample::stratified(w, h, w * h, support, None)
                }
            })
            .collect(),
    )
}

/// The guarded objective of one level over its views (or their samples).
fn level_objective<R: Renderer>(
    context: &LevelContext<'_>,
    renderer: R,
    samples: Option<&[PixelSample]>,
) -> Result<RegistrationObjective<R>> {
    let (views, metric) = (&context.level.views, context.metric);
    let (centre, value) = (context.centre_in_ct, context.options.drr_value);
    let objective = match samples {
        None => RegistrationObjective::new(renderer, views, metric, centre, value)?,
        Some(samples) => {
            RegistrationObjective::sampled(renderer, views, samples, metric, centre, value)?
        }
    };
    let guarded = objective.guarded(context.start, context.options.search_guard());
    Ok(match context.region {
        Some(region) => guarded.within_region(region),
        None => guarded,
    })
}

impl Run {
    /// Optimise on one level, from where the previous level ended.
    fn level<R: Renderer>(
        &mut self,
        context: &LevelContext<'_>,
        renderer: R,
        optimizer: &mut dyn LevelOptimizer,
        progress: &mut dyn FnMut(Progress<'_>),
    ) -> Result<()> {
        let level = context.level;
        let started = Instant::now();
        let samples = level_samples(context);
        let objective = level_objective(context, renderer, samples.as_deref())?;
        let plan = LevelPlan {
            index: level.index,
            stop: &level.stop,
            restart_scale: &level.restart_scale,
        };
        let before = self.history.len();
        let earlier_evaluations = self.evaluations;
        let history = &mut self.history;
        let mut on_iteration = |r: &IterationRecord| {
            let mut r = r.clone();
            r.level = level.index;
            r.evaluations = earlier_evaluations + objective.evaluations();
            progress(Progress::Iteration(&r));
            history.push(r);
        };
        let outcome =
            optimizer.optimise_level(&objective, &self.params, &plan, &mut on_iteration)?;
        // A cancelled level's pose is no result: nothing more is rendered or assessed.
        crate::cancel::check()?;
        self.params = outcome.params;
        if level.index == 0 {
            self.final_cost = objective.cost(&self.params);
        }
        self.evaluations += objective.evaluations();
        self.drrs += objective.drr_count();
        let counts = objective.guard_counts();
        self.guard.outside_bound += counts.outside_bound;
        self.guard.without_ct += counts.without_ct;
        let level_drrs = objective.drr_count();
        let level_wall_s = started.elapsed().as_secs_f64();
        if level.index == 0 {
            self.evidence = Some(self.render_evidence(context, &objective, samples.as_deref()));
        }
        self.levels.push(LevelSummary {
            level: level.index,
            detector: level.detector(),
            voxel_mm: level.voxel_mm,
            iterations: self.history.len() - before,
            termination: outcome.termination,
            drr_count: level_drrs,
            wall_s: level_wall_s,
        });
        Ok(())
    }

    /// The finest level's evidence about the current pose, for the confidence assessment:
    /// each view's target, the pixels its cost used (its sample or its mask) and the DRRs
    /// about the pose, with a derivative step of 10 stop tolerances.
    fn render_evidence<R: Renderer>(
        &self,
        context: &LevelContext<'_>,
        objective: &RegistrationObjective<R>,
        samples: Option<&[PixelSample]>,
    ) -> Evidence {
        let views: Vec<AssessedView> = context
            .level
            .views
            .iter()
            .enumerate()
            .map(|(k, v)| AssessedView {
                target: &v.image,
                used: match samples {
                    Some(samples) => Some(&samples[k].mask),
                    None => v.mask.as_ref(),
                },
                line_integral: context.line_integral[k],
            })
            .collect();
        let step: [f64; 6] = std::array::from_fn(|i| 10.0 * context.options.tolerance[i]);
        render_evidence(objective, &views, &self.params, step)
    }

    /// The result once every level has run: a finite cost and pose (else an error), what the
    /// search guard did, and the confidence assessment of the finest level's evidence.
    fn finish(
        self,
        initial: &Pose,
        options: &RegistrationOptions,
        region: Option<&SearchRegion>,
        metric_name: &str,
        started: Instant,
    ) -> Result<RegistrationResult> {
        let params: PoseParams = self
            .params
            .as_slice()
            .try_into()
            .expect("six pose parameters");
        // A cost that overflowed (images of values near f32's range under `ssd`, a volume
        // whose line integrals overflow) is an error, never a result.
        if !self.final_cost.is_finite() || params.iter().any(|p| !p.is_finite()) {
            return Err(Error::invalid(
                "cost",
                format!(
                    "a finite cost and pose ({metric_name}): the images' or the volume's values \
                     are too large for it; rescale them"
                ),
                self.final_cost,
            ));
        }
        let search = SearchReport {
            poses_outside_bound: self.guard.outside_bound,
            drrs_without_ct: self.guard.without_ct,
            at_bound: match region {
                Some(region) => {
                    region.margin(&Pose::new(params, initial.centre_in_ct)) < REGION_EDGE
                }
                // At the bound; or kept at the start by it: poses beyond it were asked for
                // and the search did not get a tolerance away (a bound too tight to move in).
                None => {
                    let moved = |tolerance_steps: f64| {
                        params
                            .iter()
                            .zip(&initial.params)
                            .zip(&options.tolerance)
                            .any(|((p, s), t)| (p - s).abs() > tolerance_steps * t)
                    };
                    params
                        .iter()
                        .zip(&initial.params)
                        .zip(&options.search_bound)
                        .any(|((p, s), b)| (p - s).abs() >= 0.98 * b)
                        || (self.guard.outside_bound > 0 && !moved(1.0))
                }
            },
        };
        let mut evidence = self.evidence.expect("the finest level ran");
        evidence.at_bound = search.at_bound;
        let confidence = assess(&evidence, &ConfidenceThresholds::default());
        Ok(RegistrationResult {
            pose: Pose::new(params, initial.centre_in_ct),
            final_cost: self.final_cost,
            cost_evaluations: self.evaluations,
            drr_count: self.drrs,
            wall_s: started.elapsed().as_secs_f64() - confidence.wall_s,
            history: self.history,
            levels: self.levels,
            confidence,
            search,
            global: None,
        })
    }
}

/// Every view's image must match its detector, be finite, and survive the pyramid.
pub(crate) fn check_views(views: &[View], levels: usize) -> Result<()> {
    if views.is_empty() {
        return Err(Error::invalid("views", "at least one view", 0));
    }
    let min_side = 8usize << (levels - 1);
    for v in views {
        let (w, h) = (v.camera.width(), v.camera.height());
        if (v.image.width, v.image.height) != (w, h) {
            return Err(Error::invalid(
                format!("view '{}' image size", v.name),
                format!("the detector size {w} x {h}"),
                (v.image.width, v.image.height),
            ));
        }
        if w.min(h) < min_side {
            return Err(Error::invalid(
                format!("view '{}' detector size", v.name),
                format!("at least {min_side} pixels per side for {levels} pyramid levels"),
                (w, h),
            ));
        }
        if let Some(m) = &v.mask {
            if (m.width, m.height) != (w, h) {
                return Err(Error::invalid(
                    format!("view '{}' mask size", v.name),
                    format!("the detector size {w} x {h}"),
                    (m.width, m.height),
                ));
            }
        }
        if !(v.weight.is_finite() && v.weight > 0.0) {
            return Err(Error::invalid(
                format!("view '{}' weight", v.name),
                "a finite weight > 0",
                v.weight,
            ));
        }
        if let Some(i) = v.image.data.iter().position(|x| !x.is_finite()) {
            return Err(Error::invalid(
                format!("view '{}' pixel ({}, {})", v.name, i % w, i / w),
                "a finite value",
                v.image.data[i],
            ));
        }
        let used = |i: usize| v.mask.as_ref().is_none_or(|m| m.data[i]);
        let Some(first) = (0..v.image.data.len()).find(|&i| used(i)) else {
            return Err(Error::invalid(
                format!("view '{}' mask", v.name),
                "a mask that keeps at least one pixel",
                "no pixel",
            ));
        };
        let value = v.image.data[first];
        if (0..v.image.data.len()).all(|i| !used(i) || v.image.data[i] == value) {
            return Err(Error::invalid(
                format!("view '{}' image", v.name),
                "an image with some contrast where it is used (no measure can align to a \
                 constant)",
                format!("every pixel {value}"),
            ));
        }
    }
    check_view_names(views.iter().map(|v| v.name.as_str()))
}

/// View names become file names (`drr_<name>.png`): each must be unique and a plain name of
/// letters, digits, `_`, `-` and `.` (not starting with `.`), never a path.
pub fn check_view_names<'a>(names: impl IntoIterator<Item = &'a str>) -> Result<()> {
    let mut seen = std::collections::BTreeSet::new();
    for name in names {
        let plain = !name.is_empty()
            && name.len() <= 64
            && !name.starts_with('.')
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
        if !plain {
            return Err(Error::invalid(
                "view name",
                "1 to 64 letters, digits, '_', '-' or '.', not starting with '.' (it names \
                 output files)",
                name,
            ));
        }
        if !seen.insert(name) {
            return Err(Error::invalid(
                "view name",
                "a name no other view has (it names output files)",
                name,
            ));
        }
    }
    Ok(())
}

/// Refuses a start pose at which the CT's box projects onto no part of a view's detector (or
/// lies behind its source): a registration from there could only wander (the measures see no
/// CT), and it is nearly always a unit or frame mistake (metres for mm, the CT file's frame
/// for the isocentre's).
fn check_start_in_view(volume: &Volume<f32>, views: &[View], start: &Pose) -> Result<()> {
    let g = &volume.grid;
    let ct_from_index = g.ct_from_index();
    let world_from_ct = start.world_from_ct();
    // Corner `c` of the box takes the low or high face on axis `a` by bit `a` of `c`.
    let face = |c: usize, a: usize| {
        if c & (1 << a) == 0 {
            -0.5
        } else {
            g.dims[a] as f64 - 0.5
        }
    };
    let corners: Vec<nalgebra::Point3<f64>> = (0..8)
        .map(|c| {
            let idx = nalgebra::Vector4::new(face(c, 0), face(c, 1), face(c, 2), 1.0);
            world_from_ct * nalgebra::Point3::from((ct_from_index * idx).xyz())
        })
        .collect();
    for v in views {
        crate::geometry::check_source_outside_ct(
            g,
            &v.camera,
            &world_from_ct,
            &format!("start pose (view '{}')", v.name),
        )?;
        let (w, h) = (v.camera.width() as f64, v.camera.height() as f64);
        let projected: Vec<_> = corners.iter().filter_map(|p| v.camera.project(p)).collect();
        // With a corner behind the source the box straddles it: the CT fills the view.
        let onto = projected.len() < corners.len() || {
            let (lo_u, hi_u) = projected
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.x), b.max(p.x)));
            let (lo_v, hi_v) = projected
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.y), b.max(p.y)));
            hi_u >= -0.5 && lo_u <= w - 0.5 && hi_v >= -0.5 && lo_v <= h - 0.5
        };
        let in_front = !projected.is_empty();
        if !(onto && in_front) {
            return Err(Error::invalid(
                "start pose",
                format!(
                    "a pose at which the CT projects onto view '{}''s detector (check the \
                     start's units, mm, and its frame)",
                    v.name
                ),
                start.params,
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
