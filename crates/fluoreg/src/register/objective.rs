//! The registration cost at one pyramid level.

use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

use super::{PixelSample, View};
use crate::error::Result;
use crate::geometry::Camera;
use crate::geometry::{Pose, PoseParams};
use crate::global::SearchRegion;
use crate::metric::{Metric, PreparedMetric};
use crate::optim::Objective;
use crate::render::{render_batch_into, render_spans_into, DrrValue, Renderer, RowSpan};

/// The registration cost at one resolution:
/// `C(p) = sum_k w_k cost_k(DRR_k(p), J_k) / sum_k w_k`, the weighted mean over views of the
/// prepared metric between each target (within its mask) and the DRR of the volume at the pose
/// with parameters `p` (about a fixed rotation centre). With equal weights it is the paper's
/// `(1/n) sum_k`. It counts its evaluations and DRRs (the registration's one count); batches
/// are rendered in chunks of at most 64 MiB of pixels per view. With pixel samples
/// ([`RegistrationObjective::sampled`]) each view renders and scores its sample alone.
///
/// With a [`SearchGuard`] ([`RegistrationObjective::guarded`]) two rules keep the search on
/// the anatomy: a pose outside the search bound around the start costs every view's worst
/// value ([`PreparedMetric::worst`]) without being rendered, and a view whose DRR shows the CT
/// on too few of its used pixels costs that view's worst value.
pub struct RegistrationObjective<R: Renderer> {
    renderer: R,
    views: Vec<PreparedView>,
    guard: Option<Guard>,
    centre_in_ct: Point3<f64>,
    value: DrrValue,
    evaluations: AtomicUsize,
    drrs: AtomicUsize,
}

/// One view made ready for scoring: its camera, its target prepared by the measure, its weight
/// in the mean, and which of its pixels are scored and rendered.
struct PreparedView {
    camera: Camera,
    metric: Box<dyn PreparedMetric>,
    weight: f64,
    /// The pixels that count (mask or sample); `None`: every pixel.
    used: Option<Vec<bool>>,
    /// The row spans to render; `None`: every pixel.
    spans: Option<Vec<RowSpan>>,
}

/// Upper bound on the pixels rendered in one batch (all poses of a chunk): 4 MiB of f32, and
/// about a tenth of a second of rendering on two cores, the longest a cancelled registration
/// renders on (`crate::Cancel`; checked before each chunk).
const BATCH_PIXELS: usize = 1 << 20;

/// The rules that keep a search on the anatomy (see [`RegistrationObjective`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchGuard {
    /// Half-widths of the search region around the start, per parameter (mm, degrees).
    pub bound: PoseParams,
    /// A view's DRR must show the CT on at least this fraction of the used pixels it shows
    /// it on at the start (0: no rule).
    pub min_coverage: f64,
}

/// A pixel shows the CT when its attenuation is above this fraction of the start DRR's
/// largest (a ray through the CT's air only, or beside the CT, stays below it).
const SHOWS_CT_FRACTION: f32 = 0.01;

/// A guard made ready at a start pose.
struct Guard {
    start: Vec<f64>,
    bound: PoseParams,
    /// Per view: the attenuation above which a pixel shows the CT, and the fewest pixels
    /// that must.
    coverage: Vec<(f32, usize)>,
    /// The global search's region, which replaces the bound about the start.
    region: Option<SearchRegion>,
    outside_bound: AtomicUsize,
    without_ct: AtomicUsize,
}

/// How often the guard's rules applied.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GuardCounts {
    /// Poses outside the search bound (charged the worst cost, not rendered).
    pub outside_bound: usize,
    /// View DRRs that showed too little of the CT (charged the view's worst cost).
    pub without_ct: usize,
}

impl<R: Renderer> RegistrationObjective<R> {
    /// An objective over `renderer`'s volume for the views, each target prepared once with
    /// `metric` (within its mask), with poses about `centre_in_ct`. Fails when a mask does not
    /// fit its image or the metric's settings are invalid.
    pub fn new(
        renderer: R,
        views: &[View],
        metric: &dyn Metric,
        centre_in_ct: Point3<f64>,
        value: DrrValue,
    ) -> Result<Self> {
        let prepared = views
            .iter()
            .map(|v| {
                Ok(PreparedView {
                    camera: v.camera.clone(),
                    metric: metric.prepare(&v.image, v.mask.as_ref())?,
                    weight: v.weight,
                    used: v.mask.as_ref().map(|m| m.data.clone()),
                    spans: None,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            renderer,
            guard: None,
            views: prepared,
            centre_in_ct,
            value,
            evaluations: AtomicUsize::new(0),
            drrs: AtomicUsize::new(0),
        })
    }

    /// The objective on a sample of each view's pixels: `samples[k]` (one per view, of its
    /// detector's size) replaces view `k`'s mask, and only its pixels are rendered. A sample
    /// of every pixel gives exactly the full cost. Fails as [`RegistrationObjective::new`],
    /// or when there is not one sample of the right size per view.
    pub fn sampled(
        renderer: R,
        views: &[View],
        samples: &[PixelSample],
        metric: &dyn Metric,
        centre_in_ct: Point3<f64>,
        value: DrrValue,
    ) -> Result<Self> {
        if samples.len() != views.len() {
            return Err(crate::Error::SizeMismatch {
                what: "pixel samples (one per view)".into(),
                expected: views.len(),
                got: samples.len(),
            });
        }
        let sampled_views: Vec<View> = views
            .iter()
            .zip(samples)
            .map(|(v, s)| v.clone().with_mask(s.mask.clone()))
            .collect();
        let mut objective = Self::new(renderer, &sampled_views, metric, centre_in_ct, value)?;
        for (view, sample) in objective.views.iter_mut().zip(samples) {
            view.spans = Some(sample.spans.clone());
        }
        Ok(objective)
    }

    /// The objective with `guard`'s rules about the start `start` (six parameters): the
    /// start's DRRs are rendered once (and counted) to find, per view, what shows the CT and
    /// on how many used pixels.
    pub fn guarded(mut self, start: &[f64], guard: SearchGuard) -> Self {
        let poses = self.world_from_ct(&[start.to_vec()]);
        let mut buffer = Vec::new();
        let coverage = (0..self.views.len())
            .map(|k| {
                self.render_view(k, &poses, &mut buffer);
                let used = |n: usize| self.views[k].used.as_ref().is_none_or(|u| u[n]);
                let largest = buffer
                    .iter()
                    .enumerate()
                    .filter(|(n, _)| used(*n))
                    .map(|(_, &v)| self.attenuation(v))
                    .fold(0.0f32, f32::max);
                let level = SHOWS_CT_FRACTION * largest;
                let shown = self.pixels_showing_ct(k, &buffer, level);
                (level, (guard.min_coverage * shown as f64).ceil() as usize)
            })
            .collect();
        self.drrs.fetch_add(self.views.len(), Ordering::Relaxed);
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        self.guard = Some(Guard {
            start: start.to_vec(),
            bound: guard.bound,
            coverage,
            region: None,
            outside_bound: AtomicUsize::new(0),
            without_ct: AtomicUsize::new(0),
        });
        self
    }

    /// The guarded objective with the global search's region in place of the bound about the
    /// start: a pose outside `region` (for these views' cameras) costs every view's worst
    /// value. Without a guard, nothing changes.
    pub(crate) fn within_region(mut self, region: &SearchRegion) -> Self {
        if let Some(g) = &mut self.guard {
            g.region = Some(region.clone());
        }
        self
    }

    /// How often the guard's rules applied so far (zeros without a guard).
    pub fn guard_counts(&self) -> GuardCounts {
        self.guard
            .as_ref()
            .map_or_else(GuardCounts::default, |g| GuardCounts {
                outside_bound: g.outside_bound.load(Ordering::Relaxed),
                without_ct: g.without_ct.load(Ordering::Relaxed),
            })
    }

    /// A DRR value as attenuation (0 where nothing attenuates).
    fn attenuation(&self, v: f32) -> f32 {
        match self.value {
            DrrValue::LineIntegral => v,
            DrrValue::Intensity { i0 } => i0 - v,
        }
    }

    /// Used pixels of view `k`'s DRR `image` whose attenuation is above `level`.
    fn pixels_showing_ct(&self, k: usize, image: &[f32], level: f32) -> usize {
        let shows = |v: f32| self.attenuation(v) > level;
        match &self.views[k].used {
            None => image.iter().filter(|&&v| shows(v)).count(),
            Some(used) => image
                .iter()
                .zip(used)
                .filter(|(&v, &u)| u && shows(v))
                .count(),
        }
    }

    /// View `k`'s cost of its DRR `image`: the measure's, or its worst when the guard finds
    /// too little of the CT in it.
    fn view_cost(&self, k: usize, image: &[f32]) -> f64 {
        let metric = &self.views[k].metric;
        if let Some(g) = &self.guard {
            let (level, fewest) = g.coverage[k];
            if fewest > 0 && self.pixels_showing_ct(k, image, level) < fewest {
                g.without_ct.fetch_add(1, Ordering::Relaxed);
                return metric.worst();
            }
        }
        metric.cost(image)
    }

    /// Whether `point` lies inside the guard's bound (always without a guard).
    fn within_bound(&self, point: &[f64]) -> bool {
        self.guard.as_ref().is_none_or(|g| match &g.region {
            Some(region) => {
                let params: PoseParams = point.try_into().expect("six pose parameters");
                region.contains(&Pose::new(params, self.centre_in_ct), self.cameras())
            }
            None => point
                .iter()
                .zip(&g.start)
                .zip(&g.bound)
                .all(|((p, s), b)| (p - s).abs() <= *b),
        })
    }

    /// The cost of a pose at which every view costs its measure's worst value (the weighted
    /// mean of the views' worst values).
    pub fn worst_cost(&self) -> f64 {
        let total: f64 = self.views.iter().map(|v| v.weight).sum();
        self.views
            .iter()
            .map(|v| v.weight * v.metric.worst())
            .sum::<f64>()
            / total
    }

    /// Poses evaluated so far (one evaluation = one pose, all views).
    pub fn evaluations(&self) -> usize {
        self.evaluations.load(Ordering::Relaxed)
    }

    /// DRRs rendered so far.
    pub fn drr_count(&self) -> usize {
        self.drrs.load(Ordering::Relaxed)
    }

    /// The views' cameras, in order.
    pub fn cameras(&self) -> impl Iterator<Item = &Camera> {
        self.views.iter().map(|v| &v.camera)
    }

    fn world_from_ct(&self, points: &[Vec<f64>]) -> Vec<Isometry3<f64>> {
        points
            .iter()
            .map(|p| {
                let params: PoseParams = p.as_slice().try_into().expect("six pose parameters");
                Pose::new(params, self.centre_in_ct).world_from_ct()
            })
            .collect()
    }

    /// Render view `k` at every pose of `poses` into `buffer` (pose after pose, each the
    /// detector's size): every pixel, or only the view's sample, the rest zero.
    fn render_view(&self, k: usize, poses: &[Isometry3<f64>], buffer: &mut Vec<f32>) {
        let camera = &self.views[k].camera;
        let pixels = camera.width() * camera.height();
        match &self.views[k].spans {
            // Every pixel is written: no need to clear.
            None => {
                buffer.resize(poses.len() * pixels, 0.0f32);
                render_batch_into(&self.renderer, camera, poses, self.value, buffer)
            }
            Some(spans) => {
                buffer.clear();
                buffer.resize(poses.len() * pixels, 0.0f32);
                render_spans_into(&self.renderer, camera, poses, self.value, spans, buffer)
            }
        }
    }

    /// Each view's DRRs at `points` (`[view][pose]`, each the detector's size, zero outside a
    /// sample) and each view's cost of them (`[view][pose]`), counted as evaluations and DRRs
    /// like [`Objective::cost_batch`]. For the confidence assessment, which needs the images
    /// as well as the costs.
    pub fn view_drrs_and_costs(&self, points: &[Vec<f64>]) -> (Vec<Vec<Vec<f32>>>, Vec<Vec<f64>>) {
        let poses = self.world_from_ct(points);
        let mut drrs = Vec::with_capacity(self.views.len());
        let mut costs = Vec::with_capacity(self.views.len());
        let mut buffer = Vec::new();
        for (k, view) in self.views.iter().enumerate() {
            let pixels = view.camera.width() * view.camera.height();
            self.render_view(k, &poses, &mut buffer);
            costs.push(
                buffer
                    .par_chunks(pixels)
                    .map(|img| self.view_cost(k, img))
                    .collect(),
            );
            drrs.push(buffer.chunks(pixels).map(<[f32]>::to_vec).collect());
        }
        self.evaluations.fetch_add(poses.len(), Ordering::Relaxed);
        self.drrs
            .fetch_add(poses.len() * self.views.len(), Ordering::Relaxed);
        (drrs, costs)
    }

    /// The weighted mean over views of per-view costs (`[view][pose]`), per pose.
    pub fn combine(&self, view_costs: &[Vec<f64>]) -> Vec<f64> {
        let total_weight: f64 = self.views.iter().map(|v| v.weight).sum();
        let n = view_costs.first().map_or(0, Vec::len);
        (0..n)
            .map(|i| {
                self.views
                    .iter()
                    .zip(view_costs)
                    .map(|(v, c)| v.weight * c[i])
                    .sum::<f64>()
                    / total_weight
            })
            .collect()
    }
}

impl<R: Renderer> Objective for RegistrationObjective<R> {
    fn dim(&self) -> usize {
        6
    }

    fn cost_batch(&self, points: &[Vec<f64>]) -> Vec<f64> {
        let total_weight: f64 = self.views.iter().map(|v| v.weight).sum();
        // Poses outside the bound are charged every view's worst cost and not rendered.
        let inside: Vec<usize> = (0..points.len())
            .filter(|&i| self.within_bound(&points[i]))
            .collect();
        let worst: f64 = self
            .views
            .iter()
            .map(|v| v.weight * v.metric.worst())
            .sum::<f64>()
            / total_weight;
        if let Some(g) = &self.guard {
            g.outside_bound
                .fetch_add(points.len() - inside.len(), Ordering::Relaxed);
        }
        let rendered: Vec<Vec<f64>> = inside.iter().map(|&i| points[i].clone()).collect();
        let poses = self.world_from_ct(&rendered);
        let mut total = vec![0.0f64; poses.len()];
        let mut buffer = Vec::new();
        for (k, view) in self.views.iter().enumerate() {
            let pixels = view.camera.width() * view.camera.height();
            let chunk = (BATCH_PIXELS / pixels).max(1);
            for (c, poses_chunk) in poses.chunks(chunk).enumerate() {
                // Cancelled (`crate::Cancel`): nothing more is rendered, every pose costs the
                // worst value, and the pipeline returns `Error::Cancelled` at its next check.
                if crate::cancel::cancelled() {
                    return vec![worst; points.len()];
                }
                // Outside a sample the pixels stay zero, so that no measure ever sees a
                // previous pose's values.
                self.render_view(k, poses_chunk, &mut buffer);
                let costs: Vec<f64> = buffer
                    .par_chunks(pixels)
                    .map(|img| self.view_cost(k, img))
                    .collect();
                for (t, cost) in total[c * chunk..].iter_mut().zip(costs) {
                    *t += view.weight * cost;
                }
            }
        }
        self.evaluations.fetch_add(points.len(), Ordering::Relaxed);
        self.drrs
            .fetch_add(poses.len() * self.views.len(), Ordering::Relaxed);
        let mut costs = vec![worst; points.len()];
        for (&i, t) in inside.iter().zip(total) {
            costs[i] = t / total_weight;
        }
        costs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::CArm;
    use crate::metric::MetricChoice;
    use crate::phantom::{head_phantom, PhantomOptions};
    use crate::render::{render, RayMarcher};

    fn objective() -> RegistrationObjective<RayMarcher> {
        let volume = head_phantom(&PhantomOptions {
            seed: 1,
            dims: [24; 3],
            voxel_mm: 8.0,
        })
        .unwrap();
        let centre = volume.grid.centre_in_ct();
        let renderer = RayMarcher::new(&volume, None).unwrap();
        let camera = CArm::reference(32, 32, 8.0).camera().unwrap();
        let target = render(
            &renderer,
            &camera,
            &Pose::new([0.0; 6], centre).world_from_ct(),
            DrrValue::LineIntegral,
        );
        let metric = MetricChoice::Ncc.build();
        let views = [View::new("ap", camera, target)];
        RegistrationObjective::new(
            renderer,
            &views,
            metric.as_ref(),
            centre,
            DrrValue::LineIntegral,
        )
        .unwrap()
    }

    #[test]
    fn poses_off_the_anatomy_or_beyond_the_bound_cost_the_worst_value() {
        // 400 mm to the side the CT misses the 256 mm detector: the DRR is blank, NCC's "no
        // information" value 1 would beat any real match worse than uncorrelated.
        let off = vec![400.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let near = vec![2.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let plain = objective();
        let c = plain.cost_batch(&[off.clone(), near.clone()]);
        assert!((c[0] - 1.0).abs() < 1e-12, "{c:?}");
        let wide = SearchGuard {
            bound: [1000.0, 1000.0, 1000.0, 180.0, 180.0, 180.0],
            min_coverage: 0.5,
        };
        let guarded = objective().guarded(&[0.0; 6], wide);
        let g = guarded.cost_batch(&[off.clone(), near.clone()]);
        assert_eq!(g[0], 2.0, "NCC's worst value");
        assert!(
            (g[1] - c[1]).abs() < 1e-12,
            "a pose on the anatomy is unchanged"
        );
        assert_eq!(guarded.guard_counts().without_ct, 1);

        // Beyond the bound: the worst value, nothing rendered.
        let tight = SearchGuard {
            bound: [100.0, 100.0, 100.0, 60.0, 60.0, 60.0],
            min_coverage: 0.0,
        };
        let bounded = objective().guarded(&[0.0; 6], tight);
        let drrs = bounded.drr_count();
        let b = bounded.cost_batch(&[off, vec![0.0, 0.0, 0.0, 0.0, 70.0, 0.0]]);
        assert_eq!(b, vec![2.0, 2.0]);
        assert_eq!(
            bounded.drr_count(),
            drrs,
            "no DRR for poses beyond the bound"
        );
        assert_eq!(bounded.guard_counts().outside_bound, 2);
        assert_eq!(bounded.evaluations(), 3, "the start and the two poses");
    }

    #[test]
    fn a_registration_stopped_by_its_bound_says_so_and_is_not_trusted() {
        let volume = head_phantom(&PhantomOptions {
            seed: 1,
            dims: [32; 3],
            voxel_mm: 6.0,
        })
        .unwrap();
        let centre = volume.grid.centre_in_ct();
        let renderer = RayMarcher::new(&volume, None).unwrap();
        let truth = Pose::new([12.0, 0.0, 8.0, 0.0, 0.0, 0.0], centre);
        let views: Vec<View> = [0.0, 90.0]
            .iter()
            .map(|&a| {
                let camera = CArm::reference(48, 48, 5.0)
                    .with_angles(a, 0.0)
                    .camera()
                    .unwrap();
                let image = render(
                    &renderer,
                    &camera,
                    &truth.world_from_ct(),
                    DrrValue::LineIntegral,
                );
                View::new(format!("v{a}"), camera, image)
            })
            .collect();
        let options = crate::RegistrationOptions {
            levels: 2,
            search_bound: [4.0, 4.0, 4.0, 60.0, 60.0, 60.0],
            ..crate::RegistrationOptions::default()
        }
        .with_optimizer(crate::OptimizerChoice::Simplex);
        let start = Pose::new([0.0; 6], centre);
        let r = crate::register(&volume, &views, &start, &options, &mut |_| {}).unwrap();
        assert!(
            r.search.at_bound && r.search.poses_outside_bound > 0,
            "{:?}",
            r.search
        );
        assert!(r.pose.params[0].abs() <= 4.0 && r.pose.params[2].abs() <= 4.0);
        assert_eq!(r.confidence.verdict, crate::confidence::Verdict::Failed);
        // With the default bound the same case registers.
        let free = options.clone();
        let free = crate::RegistrationOptions {
            search_bound: crate::RegistrationOptions::default().search_bound,
            ..free
        };
        let r = crate::register(&volume, &views, &start, &free, &mut |_| {}).unwrap();
        assert!(!r.search.at_bound);
        assert!((r.pose.params[0] - 12.0).abs() < 0.5, "{:?}", r.pose.params);
    }
}
