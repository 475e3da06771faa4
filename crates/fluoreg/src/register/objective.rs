//! The registration cost at one pyramid level.

use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

use super::{PixelSample, View};
use crate::error::Result;
use crate::geometry::Camera;
use crate::geometry::{Pose, PoseParams};
use crate::metric::{Metric, PreparedMetric};
use crate::optim::Objective;
use crate::render::{render_batch_into, render_spans_into, DrrValue, Renderer};

/// The registration cost at one resolution:
/// `C(p) = sum_k w_k cost_k(DRR_k(p), J_k) / sum_k w_k`, the weighted mean over views of the
/// prepared metric between each target (within its mask) and the DRR of the volume at the pose
/// with parameters `p` (about a fixed rotation centre). With equal weights it is the paper's
/// `(1/n) sum_k`. It counts its evaluations and DRRs (the registration's one count); batches
/// are rendered in chunks of at most 64 MiB of pixels per view. With pixel samples
/// ([`RegistrationObjective::sampled`]) each view renders and scores its sample alone.
pub struct RegistrationObjective<R: Renderer> {
    renderer: R,
    views: Vec<(Camera, Box<dyn PreparedMetric>, f64)>,
    /// Per view, the row spans to render; `None`: every pixel.
    spans: Vec<Option<Vec<(usize, usize, usize)>>>,
    centre_in_ct: Point3<f64>,
    value: DrrValue,
    evaluations: AtomicUsize,
    drrs: AtomicUsize,
}

/// Upper bound on the pixels rendered in one batch (all poses of a chunk): 64 MiB of f32.
const BATCH_PIXELS: usize = 16 << 20;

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
        let views = views
            .iter()
            .map(|v| {
                let prepared = metric.prepare(&v.image, v.mask.as_ref())?;
                Ok((v.camera.clone(), prepared, v.weight))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            renderer,
            spans: vec![None; views.len()],
            views,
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
        objective.spans = samples.iter().map(|s| Some(s.spans.clone())).collect();
        Ok(objective)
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
        self.views.iter().map(|(camera, _, _)| camera)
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
        let camera = &self.views[k].0;
        let pixels = camera.width() * camera.height();
        match &self.spans[k] {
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
        for (k, (camera, metric, _)) in self.views.iter().enumerate() {
            let pixels = camera.width() * camera.height();
            self.render_view(k, &poses, &mut buffer);
            costs.push(
                buffer
                    .par_chunks(pixels)
                    .map(|img| metric.cost(img))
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
        let total_weight: f64 = self.views.iter().map(|(_, _, w)| w).sum();
        let n = view_costs.first().map_or(0, Vec::len);
        (0..n)
            .map(|i| {
                self.views
                    .iter()
                    .zip(view_costs)
                    .map(|((_, _, w), c)| w * c[i])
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
        let poses = self.world_from_ct(points);
        let mut total = vec![0.0f64; poses.len()];
        let mut buffer = Vec::new();
        for (k, (camera, metric, weight)) in self.views.iter().enumerate() {
            let pixels = camera.width() * camera.height();
            let chunk = (BATCH_PIXELS / pixels).max(1);
            for (c, poses_chunk) in poses.chunks(chunk).enumerate() {
                // Outside a sample the pixels stay zero, so that no measure ever sees a
                // previous pose's values.
                self.render_view(k, poses_chunk, &mut buffer);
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
