//! The tracker's comparison of a line-integral (or raw) view with DRRs on a fixed sparse
//! sample of its pixels, at full resolution: normalised cross-correlation in the
//! least-squares form that Gauss-Newton minimises.
//!
//! With `y^`, `d^` the target and the DRR centred and normalised over the used sample pixels,
//! the cost `1 - NCC` is half of `|y^ - d^|^2`; the residual `y^ - d^(p)` has the Jacobian
//! `-(I - d^ d^^T) J~ / |d~|` (`J~`, `d~` the DRR's derivatives and values centred over the
//! sample). A DRR explains a line-integral image up to an affine map and noise, so the one
//! global correlation has its minimum at the true pose (a processed radiograph does not:
//! `dense.rs`).

use nalgebra::{Matrix6, Vector6};

use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::metric::Mask;
use crate::register::{row_spans, IntensityModel, PixelSample, View};
use crate::render::RowSpan;
use crate::volume::Image2;

/// One view's sample: the pixels traced, and what a frame's target needs (mask, intensity
/// model).
pub(super) struct ViewSample {
    pub camera: Camera,
    pub mask: Option<Mask>,
    pub weight: f64,
    pub intensity: IntensityModel,
    /// Sampled pixels (row-major detector indices).
    pixels: Vec<usize>,
    /// The same as row spans, for rendering.
    pub spans: Vec<RowSpan>,
}

/// A frame's target at a view's sample.
pub(super) struct FrameTarget {
    /// The registration target (full image), for the assessment.
    pub image: Image2<f32>,
    /// The used sample pixels, as a mask of the detector, for the assessment.
    pub mask: Mask,
    /// The used pixels, as positions into the sample's `pixels`.
    positions: Vec<usize>,
    /// `y^` at the used pixels.
    normalised: Vec<f64>,
}

/// One view's fit at one pose.
pub(super) struct ViewFit {
    /// `d^` at the used pixels (empty where the DRR is constant there).
    normalised: Vec<f64>,
    /// `|d~|`.
    norm: f64,
    /// `y^ - d^`.
    residual: Vec<f64>,
    /// `1 - NCC`.
    pub cost: f64,
}

impl ViewSample {
    /// About `rays` stratified pixels of `view` within its mask
    /// ([`PixelSample::stratified`]).
    pub fn new(view: &View, rays: usize) -> Self {
        let (w, h) = (view.camera.width(), view.camera.height());
        let sample = PixelSample::stratified(w, h, rays, 0, view.mask.as_ref());
        Self {
            camera: view.camera.clone(),
            mask: view.mask.clone(),
            weight: view.weight,
            intensity: view.intensity,
            pixels: (0..w * h).filter(|&n| sample.mask.data[n]).collect(),
            spans: row_spans(&sample.mask.data, w),
        }
    }

    /// The frame's target for view `k`: the registration target (raw images logged) at the
    /// sample pixels its mask keeps.
    pub fn target(&self, k: usize, image: &Image2<f32>) -> Result<FrameTarget> {
        let target = self
            .intensity
            .registration_target(image, self.mask.as_ref());
        let mask = self.intensity.registration_mask(image, self.mask.as_ref());
        let positions: Vec<usize> = (0..self.pixels.len())
            .filter(|&i| mask.as_ref().is_none_or(|m| m.data[self.pixels[i]]))
            .collect();
        let y: Vec<f64> = positions
            .iter()
            .map(|&i| f64::from(target.data[self.pixels[i]]))
            .collect();
        let (normalised, _) = centred_normalised(&y);
        if positions.len() < 16 || normalised.is_empty() {
            return Err(Error::invalid(
                format!("frame image of view {k}"),
                "at least 16 usable, not all equal pixels in the tracker's sample",
                positions.len(),
            ));
        }
        let mut used = Image2::filled(image.width, image.height, false);
        for &i in &positions {
            used.data[self.pixels[i]] = true;
        }
        Ok(FrameTarget {
            image: target,
            mask: used,
            positions,
            normalised,
        })
    }

    /// The fit of `target` by the DRR `drr` (a detector-sized image, valid at the sample).
    pub fn fit(&self, target: &FrameTarget, drr: &[f32]) -> ViewFit {
        let d: Vec<f64> = target
            .positions
            .iter()
            .map(|&i| f64::from(drr[self.pixels[i]]))
            .collect();
        let (normalised, norm) = centred_normalised(&d);
        let y = &target.normalised;
        let ncc: f64 = y.iter().zip(&normalised).map(|(a, b)| a * b).sum();
        let residual = if normalised.is_empty() {
            y.clone()
        } else {
            y.iter().zip(&normalised).map(|(a, b)| a - b).collect()
        };
        ViewFit {
            normalised,
            norm,
            residual,
            cost: 1.0 - ncc,
        }
    }

    /// Per sampled pixel, the DRR's derivatives from the stencil's DRRs (`drrs[1 + 2i]` at
    /// `+h_i`, `drrs[2 + 2i]` at `-h_i`).
    pub fn derivatives(&self, drrs: &[Vec<f32>], h: &[f64; 6]) -> Vec<[f64; 6]> {
        self.pixels
            .iter()
            .map(|&p| central_differences(drrs, h, p))
            .collect()
    }

    /// The frame's derivatives at the used pixels, centred over them: what the normal
    /// equations need that does not change with the pose.
    pub fn prepare(&self, target: &FrameTarget, jacobian: &[[f64; 6]]) -> Vec<Vector6<f64>> {
        let rows: Vec<Vector6<f64>> = target
            .positions
            .iter()
            .map(|&i| Vector6::from(jacobian[i]))
            .collect();
        let mean = rows.iter().sum::<Vector6<f64>>() / rows.len().max(1) as f64;
        rows.into_iter().map(|r| r - mean).collect()
    }

    /// Add this view's Gauss-Newton terms `w Jr^T Jr` and `w Jr^T r` (module documentation)
    /// to `h` and `g`, from the centred derivatives `rows` ([`ViewSample::prepare`]).
    pub fn add_normal_equations(
        &self,
        fit: &ViewFit,
        rows: &[Vector6<f64>],
        h: &mut Matrix6<f64>,
        g: &mut Vector6<f64>,
    ) {
        if fit.normalised.is_empty() {
            return;
        }
        let along: Vector6<f64> = rows.iter().zip(&fit.normalised).map(|(r, d)| r * *d).sum();
        for ((row, d), r) in rows.iter().zip(&fit.normalised).zip(&fit.residual) {
            let j = (row - along * *d) / fit.norm;
            *h += j * j.transpose() * self.weight;
            *g += j * (*r * self.weight);
        }
    }
}

/// Pixel `p`'s derivatives by central differences of the stencil's DRRs (`drrs[1 + 2i]` at
/// `+h_i`, `drrs[2 + 2i]` at `-h_i`).
pub(super) fn central_differences(drrs: &[Vec<f32>], h: &[f64; 6], p: usize) -> [f64; 6] {
    std::array::from_fn(|i| {
        (f64::from(drrs[1 + 2 * i][p]) - f64::from(drrs[2 + 2 * i][p])) / (2.0 * h[i])
    })
}

/// `(v - mean v) / |v - mean v|` and `|v - mean v|`; empty when `v` is constant.
fn centred_normalised(v: &[f64]) -> (Vec<f64>, f64) {
    let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
    let norm = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>().sqrt();
    if norm > 1e-12 * mean.abs().max(1e-30) {
        (v.iter().map(|x| (x - mean) / norm).collect(), norm)
    } else {
        (Vec::new(), norm)
    }
}
