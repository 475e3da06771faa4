//! The registration pipeline: pyramid levels x (renderer, metric, optimiser).
//!
//! For every level from coarse to fine, the volume, the target images and the cameras are
//! taken at that level's resolution, the metric is prepared on each target, and the optimiser
//! minimises `C(p) = sum_k w_k cost_k(DRR_k(p), J_k) / sum_k w_k` over the six pose parameters
//! (Zikic et al. 2010, eq. 1, with optional view weights), starting where the previous level
//! ended.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::geometry::{Camera, Pose, PoseParams};
use crate::metric::{Mask, Metric, MetricChoice, PreparedMetric};
use crate::optim::mrf::{self, MrfOptions, MrfState, SolverChoice, UpdateRule};
use crate::optim::nelder_mead::{NelderMead, NelderMeadOptions};
use crate::optim::{CmaEs, CmaEsOptions, ContinuousOptimizer, Powell};
use crate::optim::{IterationRecord, Objective, StopRule};
use crate::pyramid::{downsample_image, downsample_mask, downsample_volume};
use crate::render::{render_batch_into, DrrValue, RayMarcher};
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
        }
    }

    /// The same view with a mask.
    pub fn with_mask(mut self, mask: Mask) -> Self {
        self.mask = Some(mask);
        self
    }

    /// The same view with another weight.
    pub fn with_weight(mut self, weight: f64) -> Self {
        self.weight = weight;
        self
    }
}

/// The optimiser (a closed choice).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OptimizerChoice {
    /// The MRF method of Zikic et al. (2010).
    Mrf {
        /// Labels per parameter (odd, >= 3).
        labels: usize,
        /// Range shrink factor per iteration.
        alpha: f64,
        /// Inference method of each iteration.
        solver: SolverChoice,
        /// How each update is applied.
        rule: UpdateRule,
    },
    /// The Nelder-Mead simplex, initial steps equal to the search ranges.
    NelderMead,
    /// Powell's direction set with Brent line searches, initial directions the search ranges.
    Powell,
    /// CMA-ES, initial standard deviations the search ranges.
    CmaEs {
        /// Offspring per generation; `None`: `4 + floor(3 ln 6)` = 9.
        population: Option<usize>,
        /// Sampling seed (level `l` uses `seed + l`).
        seed: u64,
    },
}

impl OptimizerChoice {
    /// The MRF with the paper's defaults (7 labels, alpha 0.66, exact inference, the paper's
    /// update rule).
    pub fn mrf() -> Self {
        OptimizerChoice::Mrf {
            labels: 7,
            alpha: 0.66,
            solver: SolverChoice::Exact,
            rule: UpdateRule::Paper,
        }
    }

    /// CMA-ES with its default population and seed 0.
    pub fn cmaes() -> Self {
        OptimizerChoice::CmaEs {
            population: None,
            seed: 0,
        }
    }

    /// The default iteration limit per pyramid level, sized by the work of one iteration:
    /// 25 for the MRF (hundreds of poses each), 1000 for the simplex (one to seven), 60 for
    /// Powell (six line searches), 300 for CMA-ES (one generation of about nine).
    pub fn default_max_iterations_per_level(&self) -> usize {
        match self {
            OptimizerChoice::Mrf { .. } => 25,
            OptimizerChoice::NelderMead => 1000,
            OptimizerChoice::Powell => 60,
            OptimizerChoice::CmaEs { .. } => 300,
        }
    }

    /// A short name: `mrf`, `simplex`, `powell` or `cmaes`.
    pub fn name(&self) -> &'static str {
        match self {
            OptimizerChoice::Mrf { .. } => "mrf",
            OptimizerChoice::NelderMead => "simplex",
            OptimizerChoice::Powell => "powell",
            OptimizerChoice::CmaEs { .. } => "cmaes",
        }
    }
}

/// Registration settings. Units: mm for translations, degrees for rotations.
#[derive(Clone, Debug, PartialEq)]
pub struct RegistrationOptions {
    /// Pyramid levels (1 = full resolution only). Default 3.
    pub levels: usize,
    /// Similarity measure. Default local NCC with 11-pixel windows.
    pub metric: MetricChoice,
    /// Optimiser. Default the MRF.
    pub optimizer: OptimizerChoice,
    /// Initial search ranges `[tx, ty, tz, rx, ry, rz]`: the MRF's label half-ranges and the
    /// simplex's initial steps. Default 15 mm and 9 degrees.
    pub ranges: PoseParams,
    /// Stop tolerance at the finest level, per parameter. Default 0.1 mm and 0.06 degrees.
    pub tolerance: PoseParams,
    /// Level `l` (0 = finest) stops at `tolerance * factor^l`. Default 4.
    pub coarse_tolerance_factor: f64,
    /// Iteration limit per level; `None` takes the optimiser's default
    /// ([`OptimizerChoice::default_max_iterations_per_level`]).
    pub max_iterations_per_level: Option<usize>,
    /// Ray-marching step as a fraction of the level's smallest voxel size. Default 0.5.
    pub step_fraction: f64,
    /// What the DRRs hold; must match the targets. Default the line integral.
    pub drr_value: DrrValue,
}

impl Default for RegistrationOptions {
    fn default() -> Self {
        Self {
            levels: 3,
            metric: MetricChoice::LocalNcc { patch: 11 },
            optimizer: OptimizerChoice::mrf(),
            ranges: [15.0, 15.0, 15.0, 9.0, 9.0, 9.0],
            tolerance: [0.1, 0.1, 0.1, 0.06, 0.06, 0.06],
            coarse_tolerance_factor: 4.0,
            max_iterations_per_level: None,
            step_fraction: 0.5,
            drr_value: DrrValue::LineIntegral,
        }
    }
}

impl RegistrationOptions {
    /// These options with another optimiser.
    pub fn with_optimizer(mut self, optimizer: OptimizerChoice) -> Self {
        self.optimizer = optimizer;
        self
    }

    /// These options with another pyramid depth.
    pub fn with_levels(mut self, levels: usize) -> Self {
        self.levels = levels;
        self
    }

    /// These options with another metric.
    pub fn with_metric(mut self, metric: MetricChoice) -> Self {
        self.metric = metric;
        self
    }

    /// Fails with the field named when a setting is out of range.
    pub fn validate(&self) -> Result<()> {
        if self.levels == 0 {
            return Err(Error::invalid("levels", "at least 1", self.levels));
        }
        for (name, values) in [("ranges", &self.ranges), ("tolerance", &self.tolerance)] {
            if let Some(i) = values.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(Error::invalid(
                    format!("{name}[{i}]"),
                    "a finite value > 0 (mm or degrees)",
                    values[i],
                ));
            }
        }
        if !(self.coarse_tolerance_factor.is_finite() && self.coarse_tolerance_factor >= 1.0) {
            return Err(Error::invalid(
                "coarse_tolerance_factor",
                "a finite factor >= 1",
                self.coarse_tolerance_factor,
            ));
        }
        if !(self.step_fraction.is_finite() && self.step_fraction > 0.0) {
            return Err(Error::invalid(
                "step_fraction",
                "a finite fraction > 0",
                self.step_fraction,
            ));
        }
        if self.max_iterations_per_level == Some(0) {
            return Err(Error::invalid("max_iterations_per_level", "at least 1", 0));
        }
        if let Some(mrf) = self.mrf_options() {
            mrf.validate()?;
        }
        if let MetricChoice::LocalNcc { patch } = self.metric {
            if patch < 3 || patch % 2 == 0 {
                return Err(Error::invalid(
                    "patch",
                    "an odd window side >= 3 pixels",
                    patch,
                ));
            }
        }
        Ok(())
    }

    /// The MRF settings, when the optimiser is the MRF.
    fn mrf_options(&self) -> Option<MrfOptions> {
        match self.optimizer {
            OptimizerChoice::Mrf {
                labels,
                alpha,
                solver,
                rule,
            } => Some(MrfOptions {
                labels,
                alpha,
                initial_ranges: self.ranges.to_vec(),
                solver,
                rule,
            }),
            _ => None,
        }
    }

    /// The stop tolerance of level `l`.
    fn level_tolerance(&self, level: usize) -> Vec<f64> {
        let f = self.coarse_tolerance_factor.powi(level as i32);
        self.tolerance.iter().map(|t| t * f).collect()
    }
}

/// What a registration reports while it runs.
#[derive(Clone, Debug)]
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
}

/// Per-level figures.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelSummary {
    /// The level (0 = finest).
    pub level: usize,
    /// Detector size of the first view.
    pub detector: (usize, usize),
    /// Smallest voxel size, mm.
    pub voxel_mm: f64,
    /// Iterations made at this level.
    pub iterations: usize,
    /// DRRs rendered at this level (all views).
    pub drr_count: usize,
    /// Wall time, seconds.
    pub wall_s: f64,
}

/// The outcome of a registration.
#[derive(Clone, Debug)]
pub struct RegistrationResult {
    /// The pose found.
    pub pose: Pose,
    /// The mean cost over views at the found pose, finest level.
    pub final_cost: f64,
    /// Cost evaluations (one evaluation = one pose, all views).
    pub cost_evaluations: usize,
    /// DRRs rendered, all views and levels (the final cost included).
    pub drr_count: usize,
    /// Wall time, seconds (pyramid building included).
    pub wall_s: f64,
    /// Every iteration, all levels.
    pub history: Vec<IterationRecord>,
    /// One entry per level, coarse to fine.
    pub levels: Vec<LevelSummary>,
}

/// The registration cost at one resolution:
/// `C(p) = sum_k w_k cost_k(DRR_k(p), J_k) / sum_k w_k`, the weighted mean over views of the
/// prepared metric between each target (within its mask) and the DRR of the volume at the pose
/// with parameters `p` (about a fixed rotation centre). With equal weights it is the paper's
/// `(1/n) sum_k`. It counts its evaluations and DRRs; batches are rendered in chunks of at most
/// 64 MiB of pixels per view.
pub struct RegistrationObjective {
    renderer: RayMarcher,
    views: Vec<(Camera, Box<dyn PreparedMetric>, f64)>,
    centre_in_ct: Point3<f64>,
    value: DrrValue,
    evaluations: AtomicUsize,
    drrs: AtomicUsize,
}

/// Upper bound on the pixels rendered in one batch (all poses of a chunk): 64 MiB of f32.
const BATCH_PIXELS: usize = 16 << 20;

impl RegistrationObjective {
    /// An objective over `renderer`'s volume for the views, each target prepared once with
    /// `metric` (within its mask), with poses about `centre_in_ct`. Fails when a mask does not
    /// fit its image or the metric's settings are invalid.
    pub fn new(
        renderer: RayMarcher,
        views: &[View],
        metric: &dyn Metric,
        centre_in_ct: Point3<f64>,
        value: DrrValue,
    ) -> Result<Self> {
        let views = views
            .iter()
            .map(|v| {
                let prepared = metric.prepare(&v.image, v.mask.as_ref())?;
                Ok((v.camera.clone(), prepared, v.weight))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            renderer,
            views,
            centre_in_ct,
            value,
            evaluations: AtomicUsize::new(0),
            drrs: AtomicUsize::new(0),
        })
    }

    /// Poses evaluated so far (one evaluation = one pose, all views).
    pub fn evaluations(&self) -> usize {
        self.evaluations.load(Ordering::Relaxed)
    }

    /// DRRs rendered so far.
    pub fn drr_count(&self) -> usize {
        self.drrs.load(Ordering::Relaxed)
    }
}

impl Objective for RegistrationObjective {
    fn dim(&self) -> usize {
        6
    }

    fn cost_batch(&self, points: &[Vec<f64>]) -> Vec<f64> {
        let poses: Vec<Isometry3<f64>> = points
            .iter()
            .map(|p| {
                let params: PoseParams = p.as_slice().try_into().expect("six pose parameters");
                Pose::new(params, self.centre_in_ct).world_from_ct()
            })
            .collect();
        let mut total = vec![0.0f64; poses.len()];
        let mut buffer = Vec::new();
        for (camera, metric, weight) in &self.views {
            let pixels = camera.width() * camera.height();
            let chunk = (BATCH_PIXELS / pixels).max(1);
            for (c, poses_chunk) in poses.chunks(chunk).enumerate() {
                buffer.resize(poses_chunk.len() * pixels, 0.0f32);
                render_batch_into(&self.renderer, camera, poses_chunk, self.value, &mut buffer);
                let costs: Vec<f64> = buffer
                    .par_chunks(pixels)
                    .map(|img| metric.cost(img))
                    .collect();
                for (t, cost) in total[c * chunk..].iter_mut().zip(costs) {
                    *t += weight * cost;
                }
            }
        }
        let total_weight: f64 = self.views.iter().map(|(_, _, w)| w).sum();
        self.evaluations.fetch_add(poses.len(), Ordering::Relaxed);
        self.drrs
            .fetch_add(poses.len() * self.views.len(), Ordering::Relaxed);
        total.into_iter().map(|t| t / total_weight).collect()
    }
}

/// Register `volume` (mu in 1/mm, in its CT frame) to the views, starting from `initial`
/// (whose rotation centre is kept). `progress` is called on the calling thread.
pub fn register(
    volume: &Volume<f32>,
    views: &[View],
    initial: &Pose,
    options: &RegistrationOptions,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<RegistrationResult> {
    let started = Instant::now();
    options.validate()?;
    check_views(views, options.levels)?;
    volume.check_finite()?;
    if let Some(i) = initial.params.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            format!("initial pose parameter {i}"),
            "a finite value",
            initial.params[i],
        ));
    }

    // Coarse volumes (level 1 and up); level 0 is the input itself.
    let mut coarse_volumes: Vec<Volume<f32>> = Vec::new();
    for _ in 1..options.levels {
        let finer = coarse_volumes.last().unwrap_or(volume);
        coarse_volumes.push(downsample_volume(finer)?);
    }
    // Per view: the view at each level (index = level).
    let mut view_levels: Vec<Vec<View>> = Vec::new();
    for view in views {
        let mut levels = vec![view.clone()];
        for _ in 1..options.levels {
            let finer = levels.last().expect("level 0 present");
            levels.push(View {
                name: finer.name.clone(),
                camera: finer.camera.downsampled()?,
                image: downsample_image(&finer.image),
                mask: finer.mask.as_ref().map(downsample_mask),
                weight: finer.weight,
            });
        }
        view_levels.push(levels);
    }

    let metric = options.metric.build();
    let mut params = initial.params.to_vec();
    let mut history = Vec::new();
    let mut summaries = Vec::new();
    let mut total_evaluations = 0;
    let mut total_drrs = 0;
    let mrf_options = options.mrf_options();
    let mut mrf_state = mrf_options.as_ref().map(MrfState::new);
    let mut final_cost = f64::NAN;

    for level in (0..options.levels).rev() {
        let level_started = Instant::now();
        let vol = if level == 0 {
            volume
        } else {
            &coarse_volumes[level - 1]
        };
        let voxel_mm = vol.grid.min_spacing_mm();
        let renderer = RayMarcher::new(vol, Some(options.step_fraction * voxel_mm))?;
        let level_views: Vec<View> = view_levels.iter().map(|l| l[level].clone()).collect();
        let objective = RegistrationObjective::new(
            renderer,
            &level_views,
            metric.as_ref(),
            initial.centre_in_ct,
            options.drr_value,
        )?;
        let detector = (
            view_levels[0][level].camera.width(),
            view_levels[0][level].camera.height(),
        );
        progress(Progress::Level {
            level,
            levels: options.levels,
            detector,
            voxel_mm,
        });
        let stop = StopRule {
            tolerance: options.level_tolerance(level),
            max_iterations: options
                .max_iterations_per_level
                .unwrap_or_else(|| options.optimizer.default_max_iterations_per_level()),
        };
        let before = history.len();
        let mut on_iteration = |r: &IterationRecord| {
            let mut r = r.clone();
            r.level = level;
            progress(Progress::Iteration(&r));
            history.push(r);
        };
        params = match (&mrf_options, mrf_state.as_mut()) {
            (Some(mrf_options), Some(state)) => mrf::run_level(
                &objective,
                &params,
                mrf_options,
                state,
                &stop,
                level,
                &mut on_iteration,
            )?,
            _ => {
                // The coarsest level starts from the search ranges; each finer level restarts
                // the continuous optimiser at the scale the previous level was resolved to.
                let steps = if level + 1 == options.levels {
                    options.ranges.to_vec()
                } else {
                    options.level_tolerance(level + 1)
                };
                let optimizer: Box<dyn ContinuousOptimizer> = match options.optimizer {
                    OptimizerChoice::Powell => Box::new(Powell {
                        initial_steps: steps,
                    }),
                    OptimizerChoice::CmaEs { population, seed } => Box::new(CmaEs {
                        options: CmaEsOptions {
                            sigma: steps,
                            population,
                            seed: seed.wrapping_add(level as u64),
                        },
                    }),
                    _ => Box::new(NelderMead {
                        options: NelderMeadOptions::new(steps),
                    }),
                };
                let outcome = optimizer.minimise(&objective, &params, &stop, &mut on_iteration);
                outcome.best
            }
        };
        if level == 0 {
            final_cost = objective.cost(&params);
        }
        let drrs = objective.drr_count();
        total_drrs += drrs;
        total_evaluations += objective.evaluations();
        summaries.push(LevelSummary {
            level,
            detector,
            voxel_mm,
            iterations: history.len() - before,
            drr_count: drrs,
            wall_s: level_started.elapsed().as_secs_f64(),
        });
    }

    let params: PoseParams = params.as_slice().try_into().expect("six pose parameters");
    Ok(RegistrationResult {
        pose: Pose::new(params, initial.centre_in_ct),
        final_cost,
        cost_evaluations: total_evaluations,
        drr_count: total_drrs,
        wall_s: started.elapsed().as_secs_f64(),
        history,
        levels: summaries,
    })
}

/// Every view's image must match its detector, be finite, and survive the pyramid.
fn check_views(views: &[View], levels: usize) -> Result<()> {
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
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::protocol::TwoViewSetup;
    use rand::SeedableRng;

    /// A 32^3 phantom and noiseless AP and lateral targets at a known pose.
    fn small_case() -> (Volume<f32>, Vec<View>) {
        let setup = TwoViewSetup::new(32, 6.0, 32, 7.0).unwrap();
        let truth = Pose::new(
            [3.0, -2.0, 1.0, 0.0, 0.0, 0.0],
            setup.volume.grid.centre_in_ct(),
        );
        let views = setup.views_at(&truth, 0.0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
        (setup.volume, views)
    }

    #[test]
    fn the_multi_view_cost_is_the_weighted_mean_of_the_view_costs() {
        let (volume, views) = small_case();
        let centre = volume.grid.centre_in_ct();
        let metric = MetricChoice::Ncc.build();
        let objective_of = |views: &[View]| {
            let renderer = RayMarcher::new(&volume, None).unwrap();
            RegistrationObjective::new(
                renderer,
                views,
                metric.as_ref(),
                centre,
                DrrValue::LineIntegral,
            )
            .unwrap()
        };
        let p = vec![1.0, 0.5, -1.0, 2.0, 0.0, 1.0];
        let single: Vec<f64> = views
            .iter()
            .map(|v| objective_of(std::slice::from_ref(v)).cost(&p))
            .collect();
        let weighted = vec![views[0].clone().with_weight(3.0), views[1].clone()];
        let combined = objective_of(&weighted);
        let expected = (3.0 * single[0] + single[1]) / 4.0;
        assert!((combined.cost(&p) - expected).abs() < 1e-12);
        assert_eq!((combined.evaluations(), combined.drr_count()), (1, 2));
    }

    #[test]
    fn bad_views_are_refused_with_the_view_named() {
        let (volume, views) = small_case();
        let start = Pose::new([0.0; 6], volume.grid.centre_in_ct());
        let options = RegistrationOptions::default().with_levels(2);
        let run = |views: &[View]| register(&volume, views, &start, &options, &mut |_| {});
        let bad_mask = vec![views[0].clone().with_mask(Image2::filled(5, 5, true))];
        let e = run(&bad_mask).unwrap_err().to_string();
        assert!(e.contains("'ap' mask size"), "{e}");
        let bad_weight = vec![views[0].clone().with_weight(0.0)];
        assert!(run(&bad_weight).unwrap_err().to_string().contains("weight"));
        let mut nan = views[1].clone();
        nan.image.data[7] = f32::NAN;
        assert!(run(&[nan])
            .unwrap_err()
            .to_string()
            .contains("pixel (7, 0)"));
        let tiny = RegistrationOptions::default().with_levels(4);
        let e = register(&volume, &views, &start, &tiny, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("at least 64 pixels"), "{e}");
    }
}
