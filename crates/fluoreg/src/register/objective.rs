//! The registration cost at one pyramid level.

use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

use super::View;
use crate::error::Result;
use crate::geometry::Camera;
use crate::geometry::{Pose, PoseParams};
use crate::metric::{Metric, PreparedMetric};
use crate::optim::Objective;
use crate::render::{render_batch_into, DrrValue, Renderer};

/// The registration cost at one resolution:
/// `C(p) = sum_k w_k cost_k(DRR_k(p), J_k) / sum_k w_k`, the weighted mean over views of the
/// prepared metric between each target (within its mask) and the DRR of the volume at the pose
/// with parameters `p` (about a fixed rotation centre). With equal weights it is the paper's
/// `(1/n) sum_k`. It counts its evaluations and DRRs (the registration's one count); batches
/// are rendered in chunks of at most 64 MiB of pixels per view.
pub struct RegistrationObjective<R: Renderer> {
    renderer: R,
    views: Vec<(Camera, Box<dyn PreparedMetric>, f64)>,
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

impl<R: Renderer> Objective for RegistrationObjective<R> {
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
