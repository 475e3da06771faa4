//! The tracker's comparison of a processed radiograph with DRRs: local normalised
//! cross-correlation over every pixel of a coarser pyramid level, in the least-squares form
//! that Gauss-Newton minimises.
//!
//! A sparse sample does not do for a processed radiograph: its tone curve and unsharp masking
//! leave a local measure as the only one whose minimum stays at the true pose, and a local
//! measure on a few dozen sampled windows has false minima millimetres away (measured on the
//! realistic phantom: 67 windows of 11 px, 3 mm off). So a processed view is compared at the
//! pyramid level whose detector has at most [`DENSE_SIDE`] pixels a side, over every pixel.
//!
//! With `y^_w`, `d^_w` the target and the DRR centred and normalised over the window `w` of
//! `P x P` pixels about each used pixel (`P` the registration's local-NCC window, 11 by
//! default), the cost `1 - mean_w NCC_w` is half the mean of `|y^_w - d^_w|^2`; the residual
//! `y^_w - d^_w(p)` has the Jacobian `-(I - d^ d^^T) J~ / |d~|` (`J~`, `d~` the DRR's
//! derivatives and values centred over the window), whose normal-equation terms
//! `(J~^T J~ - J~^T d~ d~^T J~ / |d~|^2) / |d~|^2` and `(J~^T y~ / |y~| - J~^T d~ NCC / |d~|) /
//! |d~|` come from window sums, each product one summed-area table: 33 of them once per frame
//! (those of the derivatives and the target), 9 at each pose.

use nalgebra::{Matrix6, Vector6};

use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::metric::{summed_area, Mask};
use crate::pyramid::{downsample_image, downsample_mask};
use crate::register::{IntensityModel, View};
use crate::volume::Image2;

/// A processed view is compared at the first pyramid level whose detector is at most this
/// many pixels a side.
pub const DENSE_SIDE: usize = 128;

/// One processed view, compared densely at a coarser level.
pub(super) struct DenseView {
    /// The level's camera.
    pub camera: Camera,
    /// The user's mask at full resolution.
    mask: Option<Mask>,
    pub weight: f64,
    pub intensity: IntensityModel,
    /// Pyramid levels below the input (each halves the detector).
    levels: usize,
    /// Window side, pixels (odd).
    window: usize,
}

/// A frame's target at a dense view's level.
pub(super) struct DenseTarget {
    /// The level's target.
    pub image: Image2<f32>,
    /// The level's used pixels (`None`: all).
    pub mask: Option<Mask>,
    /// Per window centre (used pixels with enough used neighbours and structure): its corner
    /// indices in the summed-area tables, its count, its target mean and `|y~|`.
    windows: Vec<DenseWindow>,
    /// 1 at used pixels, 0 elsewhere.
    weight: Vec<f64>,
    /// The number of used pixels.
    used: f64,
    /// The target, 0 outside the used pixels.
    y: Vec<f64>,
}

#[derive(Clone, Copy)]
struct DenseWindow {
    corners: [usize; 4],
    n: f64,
    mean_y: f64,
    norm_y: f64,
}

impl DenseWindow {
    fn sum(&self, s: &[f64]) -> f64 {
        let [a, b, c, d] = self.corners;
        s[d] - s[b] - s[c] + s[a]
    }
}

/// One dense view's fit at one pose: the DRR's window sums, kept for the normal equations.
pub(super) struct DenseFit {
    drr: Vec<f64>,
    /// A window's DRR variance (times its count) below this is flat: it correlates 0.
    flat: f64,
    sum_d: Vec<f64>,
    sum_dd: Vec<f64>,
    sum_yd: Vec<f64>,
    pub cost: f64,
}

/// A frame's derivatives made ready for the normal equations ([`DenseView::prepare`]).
pub(super) struct DensePrepared {
    /// The derivatives, zero outside the used pixels.
    masked: Vec<[f64; 6]>,
    /// Per window (as `DenseTarget::windows`).
    terms: Vec<WindowTerms>,
}

/// One window's pose-independent normal-equation terms.
struct WindowTerms {
    mean_j: Vector6<f64>,
    jj: Matrix6<f64>,
    jy: Vector6<f64>,
}

impl DenseView {
    /// `view` compared at its first level with at most [`DENSE_SIDE`] pixels a side, with
    /// windows of `window` pixels.
    pub fn new(view: &View, window: usize) -> Result<Self> {
        let mut camera = view.camera.clone();
        let mut levels = 0;
        while camera.width().max(camera.height()) > DENSE_SIDE
            && camera.width().min(camera.height()) >= 32
        {
            camera = camera.downsampled()?;
            levels += 1;
        }
        Ok(Self {
            camera,
            mask: view.mask.clone(),
            weight: view.weight,
            intensity: view.intensity,
            levels,
            window,
        })
    }

    /// The frame's target for view `k` at the level: the registration target and mask
    /// downsampled, and its windows.
    pub fn target(&self, k: usize, image: &Image2<f32>) -> Result<DenseTarget> {
        let mut target = self
            .intensity
            .registration_target(image, self.mask.as_ref());
        let mut mask = self.intensity.registration_mask(image, self.mask.as_ref());
        for _ in 0..self.levels {
            target = downsample_image(&target);
            mask = mask.as_ref().map(downsample_mask);
        }
        let (w, h) = (target.width, target.height);
        let used = |n: usize| mask.as_ref().is_none_or(|m| m.data[n]);
        let weight: Vec<f64> = (0..w * h).map(|n| f64::from(u8::from(used(n)))).collect();
        // Centred on the used pixels' mean, so that the window sums keep their precision.
        let total: f64 = weight.iter().sum();
        let offset = (0..w * h)
            .map(|n| weight[n] * f64::from(target.data[n]))
            .sum::<f64>()
            / total.max(1.0);
        let y: Vec<f64> = (0..w * h)
            .map(|n| weight[n] * (f64::from(target.data[n]) - offset))
            .collect();
        let count = summed_area(w, h, |n| weight[n]);
        let sy = summed_area(w, h, |n| y[n]);
        let syy = summed_area(w, h, |n| y[n] * y[n]);
        let var_all = y.iter().map(|v| v * v).sum::<f64>() / total.max(1.0);
        let r = self.window / 2;
        let w1 = w + 1;
        let mut windows = Vec::new();
        for v in 0..h {
            let (y0, y1) = (v.saturating_sub(r), (v + r + 1).min(h));
            for u in 0..w {
                if !used(v * w + u) {
                    continue;
                }
                let (x0, x1) = (u.saturating_sub(r), (u + r + 1).min(w));
                let mut win = DenseWindow {
                    corners: [y0 * w1 + x0, y0 * w1 + x1, y1 * w1 + x0, y1 * w1 + x1],
                    n: 0.0,
                    mean_y: 0.0,
                    norm_y: 0.0,
                };
                win.n = win.sum(&count);
                if win.n < 4.0 {
                    continue;
                }
                win.mean_y = win.sum(&sy) / win.n;
                let var_n = win.sum(&syy) - win.n * win.mean_y * win.mean_y;
                // Windows without structure (below 1e-6 of the image's variance) say nothing.
                if var_n > 1e-6 * var_all * win.n {
                    win.norm_y = var_n.sqrt();
                    windows.push(win);
                }
            }
        }
        if windows.len() < 16 {
            return Err(Error::invalid(
                format!("frame image of view {k}"),
                "at least 16 used pixels with structure about them",
                windows.len(),
            ));
        }
        Ok(DenseTarget {
            image: target,
            mask,
            windows,
            weight,
            used: total,
            y,
        })
    }

    /// The fit of `target` by the level's DRR `drr`.
    pub fn fit(&self, target: &DenseTarget, drr: &[f32]) -> DenseFit {
        let (w, h) = (target.image.width, target.image.height);
        let mean = drr
            .iter()
            .zip(&target.weight)
            .map(|(&v, m)| m * f64::from(v))
            .sum::<f64>()
            / target.used.max(1.0);
        let d: Vec<f64> = drr
            .iter()
            .zip(&target.weight)
            .map(|(&v, m)| m * (f64::from(v) - mean))
            .collect();
        let var_all = d.iter().map(|v| v * v).sum::<f64>() / target.used.max(1.0);
        // A window whose DRR varies by less than 1 % of the image's standard deviation is
        // flat: its correlation is noise, and its derivatives would be divided by nothing.
        let flat = 1e-4 * var_all;
        let sum_d = summed_area(w, h, |n| d[n]);
        let sum_dd = summed_area(w, h, |n| d[n] * d[n]);
        let sum_yd = summed_area(w, h, |n| d[n] * target.y[n]);
        let mut correlation = 0.0;
        for win in &target.windows {
            let (n, md) = (win.n, win.sum(&sum_d) / win.n);
            let var_d = win.sum(&sum_dd) - n * md * md;
            if var_d > flat * n && var_d > 0.0 {
                let cov = win.sum(&sum_yd) - n * win.mean_y * md;
                correlation += cov / (win.norm_y * var_d.sqrt());
            }
        }
        DenseFit {
            drr: d,
            flat,
            sum_d,
            sum_dd,
            sum_yd,
            cost: 1.0 - correlation / target.windows.len() as f64,
        }
    }

    /// The level's derivative images from the stencil's DRRs (`drrs[1 + 2i]` at `+h_i`,
    /// `drrs[2 + 2i]` at `-h_i`).
    pub fn derivatives(drrs: &[Vec<f32>], h: &[f64; 6]) -> Vec<[f64; 6]> {
        (0..drrs[0].len())
            .map(|n| super::fit::central_differences(drrs, h, n))
            .collect()
    }

    /// What the normal equations need of a frame's derivatives that does not change with
    /// the pose: per window the derivatives' mean, `J~^T J~` and `J~^T y~`, and the masked
    /// derivatives (for `J~^T d~` at each pose). 33 summed-area tables, once per frame.
    pub fn prepare(&self, target: &DenseTarget, jacobian: &[[f64; 6]]) -> DensePrepared {
        let (w, h) = (target.image.width, target.image.height);
        let masked: Vec<[f64; 6]> = jacobian
            .iter()
            .zip(&target.weight)
            .map(|(j, m)| j.map(|v| v * m))
            .collect();
        let sj: Vec<Vec<f64>> = (0..6)
            .map(|i| summed_area(w, h, |n| masked[n][i]))
            .collect();
        let sjy: Vec<Vec<f64>> = (0..6)
            .map(|i| summed_area(w, h, |n| masked[n][i] * target.y[n]))
            .collect();
        let mut sjj = vec![Vec::new(); 36];
        for a in 0..6 {
            for b in a..6 {
                sjj[a * 6 + b] = summed_area(w, h, |n| masked[n][a] * masked[n][b]);
            }
        }
        let terms = target
            .windows
            .iter()
            .map(|win| {
                let n = win.n;
                let mean_j = Vector6::from_fn(|i, _| win.sum(&sj[i]) / n);
                WindowTerms {
                    jy: Vector6::from_fn(|i, _| win.sum(&sjy[i]) - n * mean_j[i] * win.mean_y),
                    jj: Matrix6::from_fn(|a, b| {
                        let (a, b) = (a.min(b), a.max(b));
                        win.sum(&sjj[a * 6 + b]) - n * mean_j[a] * mean_j[b]
                    }),
                    mean_j,
                }
            })
            .collect();
        DensePrepared { masked, terms }
    }

    /// Add this view's Gauss-Newton terms (module documentation) to `hess` and `grad`,
    /// each window weighted `w / windows`.
    pub fn add_normal_equations(
        &self,
        target: &DenseTarget,
        fit: &DenseFit,
        prepared: &DensePrepared,
        hess: &mut Matrix6<f64>,
        grad: &mut Vector6<f64>,
    ) {
        let (w, h) = (target.image.width, target.image.height);
        let sjd: Vec<Vec<f64>> = (0..6)
            .map(|i| summed_area(w, h, |n| prepared.masked[n][i] * fit.drr[n]))
            .collect();
        let scale = self.weight / target.windows.len() as f64;
        for (win, terms) in target.windows.iter().zip(&prepared.terms) {
            let n = win.n;
            let md = win.sum(&fit.sum_d) / n;
            let var_d = win.sum(&fit.sum_dd) - n * md * md;
            if var_d <= fit.flat * n || var_d <= 0.0 {
                continue;
            }
            let norm_d = var_d.sqrt();
            let ncc = (win.sum(&fit.sum_yd) - n * win.mean_y * md) / (win.norm_y * norm_d);
            let jd = Vector6::from_fn(|i, _| win.sum(&sjd[i]) - n * terms.mean_j[i] * md);
            *hess += (terms.jj - jd * jd.transpose() / var_d) * (scale / var_d);
            *grad += (terms.jy / win.norm_y - jd * (ncc / norm_d)) * (scale / norm_d);
        }
    }
}
