//! Following a fluoroscopy sequence: each frame registered from the previous one's pose.
//!
//! The first frame is registered as a single image is ([`register_from`]: a pose or the global
//! search). Every later frame starts from a motion prediction (constant velocity over the last
//! two tracked frames) and is refined by a bounded Gauss-Newton search of a normalised
//! cross-correlation in least-squares form:
//!
//! - a line-integral or raw view is compared on a fixed stratified sample of its pixels
//!   ([`PixelSample::stratified`], `rays_per_view` of them) at full resolution, through the
//!   CT at its own voxels in two-voxel slabs, by one global NCC (`fit.rs`);
//! - a processed radiograph, whose tone curve and unsharp masking only a local measure sees
//!   through, is compared over every pixel of the first pyramid level of at most 128 px a
//!   side, by local NCC over the registration's windows (`dense.rs`);
//! - the step `dp` solves the Levenberg-Marquardt equations `(H + lambda diag H) dp = g`, `H`
//!   and `g` the sum over views of `w_k Jr^T Jr` and `w_k Jr^T r` (`r` the normalised
//!   residual, `Jr` its Jacobian; Levenberg 1944, Marquardt 1963);
//! - the DRR's derivatives are the previous frame's (central differences of its assessment's
//!   15 DRRs, taken `step` away), so an iteration renders one DRR per view: the trial pose,
//!   kept when it lowers the cost `C = sum_k w_k (1 - NCC_k) / sum_k w_k` (`lambda` / 10),
//!   refused otherwise (`lambda` x 10);
//! - it stops after a step below `tolerance` in every parameter (taken unchecked: the linear
//!   model holds there), or after `max_iterations`;
//! - the verdict is the registration's ([`crate::confidence`]): the 15 poses of the
//!   assessment's stencil are rendered at the found pose and judged by the same tests, on the
//!   pixels the tracker compares; their central differences are the next frame's derivatives.
//!
//! So a frame costs at most `max_iterations + 16` DRRs per view, which each [`TrackedFrame`]
//! states. One tracking test joins the registration's: a frame whose cost rises above
//! `lost_ratio` times the median of the last good frames' costs has lost the anatomy (a jump
//! further than the local search reaches): it is `failed`, the track is lost, and the next
//! frame is re-acquired: by the local pipeline from the last good pose, then, when that fails
//! too, by the global search over the options' region.

mod dense;
mod fit;
mod motion;
mod view;

pub use motion::{BreathingMotion, SequenceMotion};

use view::{Fit, Prepared, Target, TrackView};

use std::collections::VecDeque;
use std::time::Instant;

use nalgebra::{Matrix6, Point3, Vector6};

use crate::confidence::{assess, stencil, ConfidenceThresholds, Evidence};
use crate::error::{Error, Result};
use crate::geometry::{Pose, PoseParams};
use crate::global::{register_from, SearchRegion, Start};

use crate::register::{check_views, Progress, RegistrationOptions, RegistrationResult, View};
use crate::render::{DrrValue, RayMarcher};
use crate::volume::{Image2, Volume};
use crate::{Confidence, Verdict};

crate::closed_choice! {
    /// How a frame's pose was found (a closed choice).
    #[non_exhaustive]
    pub enum FrameStatus as "frame status" {
        /// The first frame: registered as a single image is.
        Registered = "registered",
        /// From the previous frame by the tracker's local search.
        Tracked = "tracked",
        /// After a lost frame: registered again (the local pipeline from the last good pose,
        /// or the global search).
        Reacquired = "reacquired",
    }
}

crate::closed_choice! {
    /// How the tracker predicts a frame's pose from the frames before it (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum Prediction as "motion prediction" {
        /// Constant velocity: the last two tracked poses extrapolated to the frame's time
        /// (the last pose alone after a registration). The default.
        #[default]
        ConstantVelocity = "constant-velocity",
        /// The last pose.
        Hold = "hold",
    }
}

/// The tracker's settings.
#[derive(Clone, Debug)]
pub struct TrackOptions {
    /// Rays traced per view and pose of a line-integral or raw view: a stratified sample of
    /// the used pixels. Default 1024 (BENCHMARKS.md "Tracking": 2048 lower the phantom's
    /// median error from 0.09 to 0.07 mm and double the time).
    pub rays_per_view: usize,
    /// The sampled views' slab thickness, voxels of the CT at its own resolution. Default
    /// [`crate::DEFAULT_COARSE_SLAB_VOXELS`] (2), the registration's coarse levels'.
    pub slab_voxels: f64,
    /// Gauss-Newton iterations per frame at most (one DRR per view each). Default 5.
    pub max_iterations: usize,
    /// A step below this in every parameter ends a frame's search (mm, degrees). Default the
    /// registration's stop tolerance (0.1 mm, 0.06 degrees).
    pub tolerance: PoseParams,
    /// The assessment's stencil step, which is also the derivatives' (mm, degrees). Default
    /// 10 x the tolerance, as the registration's assessment.
    pub step: PoseParams,
    /// How a frame's pose is predicted.
    pub prediction: Prediction,
    /// A frame whose cost is above this many times the median cost of the track's last good
    /// frames is lost. Default 3.
    pub lost_ratio: f64,
    /// The registration of the first frame and of re-acquisitions.
    pub registration: RegistrationOptions,
    /// Where a re-acquisition searches when the local pipeline from the last good pose fails.
    pub region: SearchRegion,
}

impl Default for TrackOptions {
    fn default() -> Self {
        let registration = RegistrationOptions::default();
        let tolerance = registration.tolerance;
        Self {
            rays_per_view: 1024,
            slab_voxels: crate::DEFAULT_COARSE_SLAB_VOXELS,
            max_iterations: 5,
            tolerance,
            step: tolerance.map(|t| 10.0 * t),
            prediction: Prediction::default(),
            lost_ratio: 3.0,
            registration,
            region: SearchRegion::default(),
        }
    }
}

impl TrackOptions {
    /// Every setting checked: at least 64 rays, an iteration, positive finite tolerances and
    /// steps, a ratio above 1, valid registration options and region.
    pub fn validate(&self) -> Result<()> {
        if self.rays_per_view < 64 {
            return Err(Error::invalid(
                "rays_per_view",
                "at least 64",
                self.rays_per_view,
            ));
        }
        if !(self.slab_voxels.is_finite() && (0.25..=4.0).contains(&self.slab_voxels)) {
            return Err(Error::invalid(
                "slab_voxels",
                "a thickness in [0.25, 4] voxels",
                self.slab_voxels,
            ));
        }
        if !(1..=100).contains(&self.max_iterations) {
            return Err(Error::invalid(
                "max_iterations",
                "1 to 100 iterations per frame",
                self.max_iterations,
            ));
        }
        for (name, values) in [("tolerance", &self.tolerance), ("step", &self.step)] {
            if let Some(v) = values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(Error::invalid(name, "finite values > 0", v));
            }
        }
        if !(self.lost_ratio.is_finite() && self.lost_ratio > 1.0) {
            return Err(Error::invalid(
                "lost_ratio",
                "a finite ratio > 1",
                self.lost_ratio,
            ));
        }
        self.registration.validate()?;
        self.region.validate()
    }
}

/// One frame's outcome.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct TrackedFrame {
    /// The frame's index in the sequence (0-based).
    pub frame: usize,
    /// The frame's time, seconds.
    pub time_s: f64,
    /// The pose found.
    pub pose: Pose,
    /// The pose the motion prediction gave (for a registered frame, its start).
    pub predicted: Pose,
    /// How the pose was found.
    pub status: FrameStatus,
    /// The track is lost at this frame (its verdict is `failed`): the next frame is
    /// re-acquired.
    pub lost: bool,
    /// The tracker's cost at the pose: `sum_k w_k (1 - NCC_k) / sum_k w_k` on the sample
    /// (for a registered frame: the same, measured after the registration).
    pub cost: f64,
    /// Gauss-Newton iterations (0 for a registered frame).
    pub iterations: usize,
    /// DRRs rendered per view for this frame (registrations: every DRR of every level).
    pub drrs_per_view: usize,
    /// How sure the pose is.
    pub confidence: Confidence,
    /// Processing time of the frame, ms (from the call to its return).
    pub wall_ms: f64,
    /// The registration, for a registered or re-acquired frame.
    pub registration: Option<RegistrationResult>,
}

/// Where a frame's search ended and what it cost.
struct Search {
    pose: Pose,
    iterations: usize,
    /// DRRs rendered per view.
    rendered: usize,
    converged: bool,
}

/// What the tracker carries from frame to frame.
struct TrackState {
    pose: Pose,
    time_s: f64,
    /// The pose and time of the frame before, when both were tracked or registered in turn.
    previous: Option<(PoseParams, f64)>,
    /// Per view, per sample pixel, the DRR's derivatives at `pose`.
    jacobian: Vec<Vec<[f64; 6]>>,
    lost: bool,
    last_good: Pose,
    good_costs: VecDeque<f64>,
}

/// Costs of this many recent good frames make the lost test's reference.
const GOOD_COSTS: usize = 15;

/// A sequence tracker (see the module documentation for the method).
pub struct Tracker {
    volume: Volume<f32>,
    renderer: RayMarcher,
    template: Vec<View>,
    views: Vec<TrackView>,
    /// The cameras of the full detectors, for pictures.
    cameras: Vec<crate::geometry::Camera>,
    centre_in_ct: Point3<f64>,
    options: TrackOptions,
    state: Option<TrackState>,
    frames: usize,
}

impl Tracker {
    /// A tracker of `volume` (attenuation, 1/mm) seen by `views` (their cameras, masks,
    /// weights and intensity models; their images are not used, a frame brings its own),
    /// with poses about the volume's grid centre. Builds the renderers once: of the CT as it
    /// is for sampled views, of the CT matched to its level for a processed view.
    pub fn new(volume: Volume<f32>, views: &[View], options: TrackOptions) -> Result<Self> {
        options.validate()?;
        let centre_in_ct = volume.grid.centre_in_ct();
        check_views(views, options.registration.levels)?;
        volume.check_finite()?;
        volume.check_attenuates()?;
        // The sampled views trace the CT at its own voxels, not matched to the detector as a
        // registration's levels are: the blur of a matched volume biased the poses by up to
        // 1.3 mm (96 px of 3 mm: 0.5 mm median, against 0.02 mm); two-voxel slabs along the
        // ray halve the cost instead (the chest CT: 60 -> 34 ms a frame, poses unchanged).
        let renderer = RayMarcher::new(&volume, Some(options.slab_voxels))?;
        let tracked = views
            .iter()
            .map(|v| TrackView::new(v, &volume, &options.registration, options.rays_per_view))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            volume,
            renderer,
            template: views.to_vec(),
            views: tracked,
            cameras: views.iter().map(|v| v.camera.clone()).collect(),
            centre_in_ct,
            options,
            state: None,
            frames: 0,
        })
    }

    /// The rotation centre of every pose, CT mm.
    pub fn centre_in_ct(&self) -> Point3<f64> {
        self.centre_in_ct
    }

    /// View `k`'s whole DRR (line integrals) at `pose`, by the tracker's renderer of the
    /// sampled views (the CT at its own voxels), for pictures of a track. Fails for a view it
    /// does not have.
    pub fn drr(&self, k: usize, pose: &Pose) -> Result<Image2<f32>> {
        let camera = self.cameras.get(k).ok_or_else(|| {
            Error::invalid(
                "view",
                format!("one of the {} views", self.cameras.len()),
                k,
            )
        })?;
        Ok(crate::render::render(
            &self.renderer,
            camera,
            &pose.world_from_ct(),
            DrrValue::LineIntegral,
        ))
    }

    /// The views' cameras (the full detectors), in order: a frame's images are of their sizes.
    pub fn cameras(&self) -> &[crate::geometry::Camera] {
        &self.cameras
    }

    /// Whether the track is lost (the last frame failed): the next frame is re-acquired.
    pub fn is_lost(&self) -> bool {
        self.state.as_ref().is_some_and(|s| s.lost)
    }

    /// The first frame (`images`, one per view, taken at `time_s`), registered from `start`;
    /// starts a new track (a tracker can be started again).
    pub fn start(
        &mut self,
        images: &[Image2<f32>],
        time_s: f64,
        start: &Start,
        progress: &mut dyn FnMut(Progress<'_>),
    ) -> Result<TrackedFrame> {
        let started = Instant::now();
        self.frames = 0;
        self.state = None;
        let frame =
            self.register_frame(images, time_s, start, FrameStatus::Registered, progress)?;
        Ok(self.finish(frame, started))
    }

    /// The next frame (`images`, one per view, taken at `time_s`): tracked from the previous
    /// one, or re-acquired when the track is lost. Fails before [`Tracker::start`].
    pub fn update(&mut self, images: &[Image2<f32>], time_s: f64) -> Result<TrackedFrame> {
        crate::cancel::check()?;
        let started = Instant::now();
        let Some(state) = &self.state else {
            return Err(Error::invalid(
                "tracker",
                "a first frame (Tracker::start) before the next",
                "none",
            ));
        };
        if !time_s.is_finite() {
            return Err(Error::invalid("frame time", "a finite time, s", time_s));
        }
        let frame = if state.lost {
            let start = Start::Pose(state.last_good);
            let mut frame =
                self.register_frame(images, time_s, &start, FrameStatus::Reacquired, &mut |_| {})?;
            if frame.confidence.verdict == Verdict::Failed {
                let region = Start::Global(self.options.region.clone());
                let global = self.register_frame(
                    images,
                    time_s,
                    &region,
                    FrameStatus::Reacquired,
                    &mut |_| {},
                )?;
                let spent = frame.drrs_per_view;
                frame = global;
                frame.drrs_per_view += spent;
            }
            frame
        } else {
            self.track_frame(images, time_s)?
        };
        Ok(self.finish(frame, started))
    }

    /// Number the frame, time it, and keep the track's state.
    fn finish(&mut self, mut frame: TrackedFrame, started: Instant) -> TrackedFrame {
        frame.frame = self.frames;
        self.frames += 1;
        frame.wall_ms = 1e3 * started.elapsed().as_secs_f64();
        frame
    }

    /// Check a frame's images against the views: one per view, of its detector's size,
    /// finite.
    fn check_images(&self, images: &[Image2<f32>]) -> Result<()> {
        if images.len() != self.views.len() {
            return Err(Error::SizeMismatch {
                what: "frame images (one per view)".into(),
                expected: self.views.len(),
                got: images.len(),
            });
        }
        for (k, (image, camera)) in images.iter().zip(&self.cameras).enumerate() {
            let (w, h) = (camera.width(), camera.height());
            if (image.width, image.height) != (w, h) {
                return Err(Error::invalid(
                    format!("frame image of view {k}"),
                    format!("{w} x {h} px, the detector's size"),
                    format!("{} x {}", image.width, image.height),
                ));
            }
            if image.data.iter().any(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    format!("frame image of view {k}"),
                    "finite pixel values",
                    "NaN or infinity",
                ));
            }
        }
        Ok(())
    }

    /// The frame's views for a registration: the template's with the frame's images.
    fn frame_views(&self, images: &[Image2<f32>]) -> Vec<View> {
        self.template
            .iter()
            .zip(images)
            .map(|(v, image)| View {
                image: image.clone(),
                ..v.clone()
            })
            .collect()
    }

    /// Register a frame from `start` (the first frame, or a re-acquisition) and make the
    /// tracker's state at the found pose.
    fn register_frame(
        &mut self,
        images: &[Image2<f32>],
        time_s: f64,
        start: &Start,
        status: FrameStatus,
        progress: &mut dyn FnMut(Progress<'_>),
    ) -> Result<TrackedFrame> {
        self.check_images(images)?;
        let views = self.frame_views(images);
        let result = register_from(
            &self.volume,
            &views,
            start,
            &self.options.registration,
            progress,
        )?;
        let targets = self.targets(images)?;
        let (cost, jacobian, _) = self.assess_at(&targets, &result.pose);
        let confidence = result.confidence.clone();
        let lost = confidence.verdict == Verdict::Failed;
        let previous_good = self.state.as_ref().map(|s| s.last_good);
        let mut good_costs = VecDeque::new();
        if !lost {
            good_costs.push_back(cost);
        }
        self.state = Some(TrackState {
            pose: result.pose,
            time_s,
            previous: None,
            jacobian,
            lost,
            last_good: if lost {
                previous_good.unwrap_or(result.pose)
            } else {
                result.pose
            },
            good_costs,
        });
        let drrs_per_view = result.drr_count.div_ceil(self.views.len()) + 15;
        Ok(TrackedFrame {
            frame: 0,
            time_s,
            pose: result.pose,
            predicted: start.pose().copied().unwrap_or(result.pose),
            status,
            lost,
            cost,
            iterations: 0,
            drrs_per_view,
            confidence,
            wall_ms: 0.0,
            registration: Some(result),
        })
    }

    /// Each view's target.
    fn targets(&self, images: &[Image2<f32>]) -> Result<Vec<Target>> {
        self.views
            .iter()
            .zip(images)
            .enumerate()
            .map(|(k, (view, image))| view.target(k, image))
            .collect()
    }

    /// Render every view at each pose of `points`: `[view][pose]`, images of the size each
    /// view is compared at (a sample's zero outside it).
    fn render(&self, points: &[Vec<f64>]) -> Vec<Vec<Vec<f32>>> {
        let poses: Vec<_> = points
            .iter()
            .map(|p| {
                let params: PoseParams = p.as_slice().try_into().expect("six parameters");
                Pose::new(params, self.centre_in_ct).world_from_ct()
            })
            .collect();
        self.views
            .iter()
            .map(|view| view.render(&self.renderer, &poses))
            .collect()
    }

    /// Every view's fit at one pose's DRRs (`drrs[view]`) and the weighted cost.
    fn fits(&self, targets: &[Target], drrs: &[&[f32]]) -> (Vec<Fit>, f64) {
        let fits: Vec<Fit> = (0..self.views.len())
            .map(|k| self.views[k].fit(&targets[k], drrs[k]))
            .collect();
        let cost = self.combine(fits.iter().map(Fit::cost));
        (fits, cost)
    }

    /// The weighted mean of per-view values.
    fn combine(&self, values: impl Iterator<Item = f64>) -> f64 {
        let total: f64 = self.views.iter().map(TrackView::weight).sum();
        values
            .zip(&self.views)
            .map(|(c, v)| v.weight() * c)
            .sum::<f64>()
            / total
    }

    /// The Levenberg-Marquardt step from the fits and the derivatives (see the module
    /// documentation), or `None` when the equations are singular.
    fn step(
        &self,
        targets: &[Target],
        fits: &[Fit],
        prepared: &[Prepared],
        lambda: f64,
    ) -> Option<Vector6<f64>> {
        let mut h = Matrix6::zeros();
        let mut g = Vector6::zeros();
        for (k, view) in self.views.iter().enumerate() {
            view.add_normal_equations(&targets[k], &fits[k], &prepared[k], &mut h, &mut g);
        }
        let damped = h + Matrix6::from_diagonal(&h.diagonal()) * lambda;
        damped.cholesky().map(|c| c.solve(&g))
    }

    /// The assessment at `pose` on the sample: the cost there, the derivatives (central
    /// differences of the stencil) and the confidence.
    fn assess_at(&self, targets: &[Target], pose: &Pose) -> (f64, Vec<Vec<[f64; 6]>>, Confidence) {
        let started = Instant::now();
        let h = self.options.step;
        let points = stencil(&pose.params, &h);
        let drrs = self.render(&points);
        let costs: Vec<f64> = (0..points.len())
            .map(|p| {
                let at: Vec<&[f32]> = drrs.iter().map(|v| v[p].as_slice()).collect();
                self.fits(targets, &at).1
            })
            .collect();
        let jacobian = self
            .views
            .iter()
            .zip(&drrs)
            .map(|(view, d)| view.derivatives(d, &h))
            .collect();
        let render_s = started.elapsed().as_secs_f64();
        let evidence = Evidence {
            views: self
                .views
                .iter()
                .zip(targets)
                .zip(drrs)
                .map(|((view, target), drrs)| view.evidence(target, drrs))
                .collect(),
            costs: costs.clone(),
            step: h,
            at_bound: false,
            drr_count: points.len() * self.views.len(),
            render_s,
        };
        let confidence = assess(&evidence, &ConfidenceThresholds::default());
        (costs[0], jacobian, confidence)
    }

    /// The predicted pose at `time_s`.
    fn predict(&self, state: &TrackState, time_s: f64) -> Pose {
        let p = state.pose.params;
        match (self.options.prediction, state.previous) {
            (Prediction::ConstantVelocity, Some((before, t_before))) if state.time_s > t_before => {
                let f = (time_s - state.time_s) / (state.time_s - t_before);
                Pose::new(
                    std::array::from_fn(|i| p[i] + f * (p[i] - before[i])),
                    self.centre_in_ct,
                )
            }
            _ => state.pose,
        }
    }

    /// Track one frame from the state (see the module documentation).
    fn track_frame(&mut self, images: &[Image2<f32>], time_s: f64) -> Result<TrackedFrame> {
        self.check_images(images)?;
        let targets = self.targets(images)?;
        let state = self.state.as_ref().expect("a started track");
        let predicted = self.predict(state, time_s);
        let search = self.search(&targets, &state.jacobian, predicted);
        let pose = search.pose;
        let (cost, jacobian, mut confidence) = self.assess_at(&targets, &pose);
        if !search.converged {
            confidence.flag(
                Verdict::Doubtful,
                format!(
                    "the tracker's search did not converge in {} iterations",
                    self.options.max_iterations
                ),
            );
        }
        if let Some(reference) = median(&state.good_costs) {
            if cost > self.options.lost_ratio * reference {
                confidence.flag(
                    Verdict::Failed,
                    format!(
                        "lost: the images fit {:.1} x worse than over the track's last good \
                         frames (cost {cost:.4} against {reference:.4}): the anatomy moved \
                         further than the tracker follows",
                        cost / reference
                    ),
                );
            }
        }
        let lost = confidence.verdict == Verdict::Failed;
        let state = self.state.as_mut().expect("a started track");
        if lost {
            state.lost = true;
        } else {
            state.previous = Some((state.pose.params, state.time_s));
            state.pose = pose;
            state.time_s = time_s;
            state.jacobian = jacobian;
            state.last_good = pose;
            if confidence.verdict == Verdict::Ok {
                state.good_costs.push_back(cost);
                if state.good_costs.len() > GOOD_COSTS {
                    state.good_costs.pop_front();
                }
            }
        }
        Ok(TrackedFrame {
            frame: 0,
            time_s,
            pose,
            predicted,
            status: FrameStatus::Tracked,
            lost,
            cost,
            iterations: search.iterations,
            drrs_per_view: search.rendered + 15,
            confidence,
            wall_ms: 0.0,
            registration: None,
        })
    }

    /// The Levenberg-Marquardt search from `predicted` with the derivatives `jacobian` (see
    /// the module documentation).
    fn search(&self, targets: &[Target], jacobian: &[Vec<[f64; 6]>], predicted: Pose) -> Search {
        let prepared: Vec<Prepared> = self
            .views
            .iter()
            .zip(targets)
            .zip(jacobian)
            .map(|((view, target), j)| view.prepare(target, j))
            .collect();
        let mut pose = predicted;
        let drrs = self.render(&[pose.params.to_vec()]);
        let at: Vec<&[f32]> = drrs.iter().map(|v| v[0].as_slice()).collect();
        let (mut fits, mut cost) = self.fits(targets, &at);
        let mut lambda = 1e-3;
        let mut out = Search {
            pose,
            iterations: 0,
            rendered: 1,
            converged: false,
        };
        while out.iterations < self.options.max_iterations {
            out.iterations += 1;
            let Some(dp) = self.step(targets, &fits, &prepared, lambda) else {
                break;
            };
            let trial = pose.offset(&std::array::from_fn(|i| dp[i]));
            // A step below the tolerance is taken unchecked (the linear model holds there)
            // and ends the search; the assessment renders the pose it reaches.
            if dp
                .iter()
                .zip(&self.options.tolerance)
                .all(|(d, t)| d.abs() < *t)
            {
                pose = trial;
                out.converged = true;
                break;
            }
            let drrs = self.render(&[trial.params.to_vec()]);
            out.rendered += 1;
            let at: Vec<&[f32]> = drrs.iter().map(|v| v[0].as_slice()).collect();
            let (trial_fits, trial_cost) = self.fits(targets, &at);
            if trial_cost < cost {
                pose = trial;
                fits = trial_fits;
                cost = trial_cost;
                lambda = (lambda / 10.0).max(1e-7);
            } else {
                lambda *= 10.0;
            }
        }
        out.pose = pose;
        out
    }
}

/// The median of some values (`None` when there are none).
fn median(values: &VecDeque<f64>) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted: Vec<f64> = values.iter().copied().collect();
    sorted.sort_by(f64::total_cmp);
    Some(sorted[sorted.len() / 2])
}

#[cfg(test)]
mod tests;
