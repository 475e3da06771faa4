//! Image similarity measures, all expressed as costs (lower is better).
//!
//! A [`Metric`] prepares the fixed (target) image once per pyramid level, giving a
//! [`PreparedMetric`] that then scores many moving images (DRRs) of the same size. Every
//! measure accepts a [`Mask`]: pixels where it is `false` (collimator edges, burnt-in labels,
//! dead pixels) are ignored, exactly: the cost does not change whatever values they hold in
//! either image. Measures built on neighbourhoods (gradients, windows, pattern intensity) use
//! only neighbours inside the mask. Every cost is finite for any finite input; each measure's
//! documentation says what it returns for constant images and empty masks.
//!
//! | measure | cost | perfect match | no information | worst |
//! | --- | --- | --- | --- | --- |
//! | [`Ncc`] | `1 - NCC` | 0 | 1 | 2 |
//! | [`LocalNcc`] | `1 - mean local NCC` | 0 | 1 | 2 |
//! | [`MultiscaleNcc`] | weighted mean of NCC costs | 0 | 1 | 2 |
//! | [`GradientNcc`] | `1 - (NCC(fx, mx) + NCC(fy, my)) / 2` | 0 | 1 | 2 |
//! | [`GradientDifference`] | `1 - GD / 2N` | 0 | < 1 | 1 |
//! | [`MutualInformation`] | `-MI` (nats), or `2 - NMI` | `-H(fixed)`, 0 | 0, 1 | 0, 1 |
//! | [`Ssd`] | mean squared difference | 0 | 0 (empty mask) | 1e150 |
//! | [`PatternIntensity`] | `1 - P / pairs` | 0 | < 1 | 1 |
//!
//! "No information" (a constant DRR, a CT that projects beside the detector) is a neutral
//! value that a real but poor match can lose to; the registration's objective therefore
//! charges [`PreparedMetric::worst`] to a pose whose DRR shows too little of the CT.

pub mod choice;
pub mod grad_diff;
pub mod grad_ncc;
pub mod local_ncc;
pub mod mi;
pub mod multiscale_ncc;
pub mod ncc;
pub mod pattern_intensity;
#[cfg(test)]
mod properties;
pub mod ssd;

pub use choice::MetricChoice;
pub use grad_diff::GradientDifference;
pub use grad_ncc::GradientNcc;
pub(crate) use local_ncc::summed_area;
pub use local_ncc::LocalNcc;
pub use mi::{bins_for_pixels, Binning, MutualInformation};
pub use multiscale_ncc::MultiscaleNcc;
pub use ncc::Ncc;
pub use pattern_intensity::PatternIntensity;
pub use ssd::Ssd;

use crate::error::{Error, Result};
use crate::volume::Image2;

/// Which pixels count: `true` = use the pixel. Same size as the images it masks.
pub type Mask = Image2<bool>;

/// A similarity measure between a fixed image and moving images, as a cost.
pub trait Metric: Send + Sync + std::fmt::Debug {
    /// A short name for logs and result files, e.g. `ncc` or `local-ncc:11`; it parses back
    /// into the same measure with [`MetricChoice`]'s `FromStr`.
    fn name(&self) -> String;

    /// Precompute what depends on the fixed image (and mask) alone. Fails when the mask's
    /// size differs from the image's.
    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>>;
}

/// A metric bound to one fixed image.
pub trait PreparedMetric: Send + Sync {
    /// The cost of a moving image of the fixed image's size (row-major pixels). Always finite.
    /// Panics when the size differs (a programming error: the caller renders at that size).
    fn cost(&self, moving: &[f32]) -> f64;

    /// The highest cost the measure can give (the table above): what a pose that shows the
    /// target nothing of the CT costs, so that no pose away from the anatomy can beat a real
    /// but poor match (`RegistrationObjective`'s coverage rule).
    fn worst(&self) -> f64;
}

/// Variances below this fraction of the image's global variance count as "constant": a patch
/// or image without structure carries no information, and dividing by it would give NaN.
pub(crate) const RELATIVE_VARIANCE_FLOOR: f64 = 1e-10;

/// `value` when it is finite, else the measure's "no information" value: the one guard that
/// keeps every cost finite whatever the input.
pub(crate) fn finite_or(value: f64, no_information: f64) -> f64 {
    if value.is_finite() {
        value
    } else {
        no_information
    }
}

/// The per-pixel validity of a mask for an image, checked for size; all `true` without one.
pub(crate) fn validity(image: &Image2<f32>, mask: Option<&Mask>) -> Result<Vec<bool>> {
    match mask {
        None => Ok(vec![true; image.data.len()]),
        Some(m) if (m.width, m.height) == (image.width, image.height) => Ok(m.data.clone()),
        Some(m) => Err(Error::invalid(
            "mask size",
            format!("the image size {} x {}", image.width, image.height),
            (m.width, m.height),
        )),
    }
}

/// Mean and variance (population) over the valid pixels, in f64; `(0, 0)` when none is valid.
pub(crate) fn mean_variance_masked(x: &[f32], valid: &[bool]) -> (f64, f64) {
    let (mut n, mut sum) = (0usize, 0.0f64);
    for (&v, &ok) in x.iter().zip(valid) {
        if ok {
            n += 1;
            sum += v as f64;
        }
    }
    if n == 0 {
        return (0.0, 0.0);
    }
    let mean = sum / n as f64;
    let var = x
        .iter()
        .zip(valid)
        .filter(|(_, &ok)| ok)
        .map(|(&v, _)| (v as f64 - mean).powi(2))
        .sum::<f64>()
        / n as f64;
    (mean, var)
}

/// The pixels whose whole `(2r+1)^2` neighbourhood (edge-clamped, as the filters clamp) is
/// valid: where a filter of radius `r` reads only valid pixels.
pub(crate) fn erode(valid: &[bool], width: usize, height: usize, r: usize) -> Vec<bool> {
    if r == 0 || valid.iter().all(|&v| v) {
        return valid.to_vec();
    }
    let (w, h, r) = (width as isize, height as isize, r as isize);
    let at = |x: isize, y: isize| valid[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
    // Separable: a row pass then a column pass of "all valid within r".
    let rows: Vec<bool> = (0..w * h)
        .map(|n| {
            let (x, y) = (n % w, n / w);
            (-r..=r).all(|d| at(x + d, y))
        })
        .collect();
    (0..w * h)
        .map(|n| {
            let (x, y) = (n % w, n / w);
            (-r..=r).all(|d| rows[(((y + d).clamp(0, h - 1)) * w + x) as usize])
        })
        .collect()
}

/// Sobel derivatives `(d/du, d/dv)` of a row-major image, edges clamped (not normalised: the
/// measures built on them are invariant to the gradient scale).
pub(crate) fn sobel(data: &[f32], width: usize, height: usize) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (width as isize, height as isize);
    let at = |x: isize, y: isize| data[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
    let mut gx = vec![0.0f32; data.len()];
    let mut gy = vec![0.0f32; data.len()];
    for y in 0..h {
        for x in 0..w {
            let n = (y * w + x) as usize;
            gx[n] = at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1)
                - at(x - 1, y - 1)
                - 2.0 * at(x - 1, y)
                - at(x - 1, y + 1);
            gy[n] = at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1)
                - at(x - 1, y - 1)
                - 2.0 * at(x, y - 1)
                - at(x + 1, y - 1);
        }
    }
    (gx, gy)
}

/// NCC over the valid pixels of two equal-length slices, with the fixed side prepared.
#[derive(Clone, Debug)]
pub(crate) struct MaskedNcc {
    /// `(f - mean f) / ||f - mean f||` at valid pixels, 0 elsewhere; all 0 if `f` is constant.
    fixed_unit: Vec<f64>,
    valid: Vec<bool>,
    /// Number of valid pixels.
    count: usize,
    informative: bool,
}

impl MaskedNcc {
    pub(crate) fn new(fixed: &[f32], valid: Vec<bool>) -> Self {
        let (mean, var) = mean_variance_masked(fixed, &valid);
        let count = valid.iter().filter(|&&v| v).count();
        let norm = (var * count as f64).sqrt();
        let informative = var > 0.0 && norm.is_finite() && norm > 0.0;
        let fixed_unit = fixed
            .iter()
            .zip(&valid)
            .map(|(&f, &ok)| {
                if ok && informative {
                    (f as f64 - mean) / norm
                } else {
                    0.0
                }
            })
            .collect();
        Self {
            fixed_unit,
            valid,
            count,
            informative,
        }
    }

    /// NCC in [-1, 1]; 0 when either side is constant over the valid pixels or none is valid.
    pub(crate) fn ncc(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.fixed_unit.len(), "moving image size");
        if !self.informative {
            return 0.0;
        }
        let (mean, var) = mean_variance_masked(moving, &self.valid);
        let norm = (var * self.count as f64).sqrt();
        if !(var > 0.0 && norm.is_finite() && norm > 0.0) {
            return 0.0;
        }
        let dot: f64 = self
            .fixed_unit
            .iter()
            .zip(moving)
            .zip(&self.valid)
            .filter(|(_, &ok)| ok)
            .map(|((f, &m), _)| f * (m as f64 - mean))
            .sum();
        finite_or(dot / norm, 0.0).clamp(-1.0, 1.0)
    }
}

#[cfg(test)]
pub(crate) mod testing {
    //! Shared helpers for the measures' tests.
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A seeded random image with smooth structure plus noise, values in about [0, 10].
    pub fn random_image(seed: u64, w: usize, h: usize) -> Image2<f32> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let (a, b, c) = (
            rng.gen_range(0.05..0.4),
            rng.gen_range(0.05..0.4),
            rng.gen_range(0.0..6.0),
        );
        let data = (0..w * h)
            .map(|n| {
                let (x, y) = ((n % w) as f32, (n / w) as f32);
                5.0 + 3.0 * (a * x + c).sin() * (b * y).cos() + rng.gen_range(-1.0..1.0)
            })
            .collect();
        Image2::new(w, h, data).expect("valid size")
    }

    /// A seeded mask like a real one: three excluded rectangles (collimator, labels) and a
    /// few dead pixels.
    pub fn random_mask(seed: u64, w: usize, h: usize) -> Mask {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut m = Image2::filled(w, h, true);
        for _ in 0..3 {
            let (x0, y0) = (rng.gen_range(0..w), rng.gen_range(0..h));
            let (x1, y1) = (
                (x0 + rng.gen_range(2..w / 3)).min(w),
                (y0 + rng.gen_range(2..h / 3)).min(h),
            );
            for y in y0..y1 {
                for x in x0..x1 {
                    m.data[y * w + x] = false;
                }
            }
        }
        for _ in 0..3 {
            m.data[rng.gen_range(0..w * h)] = false;
        }
        m
    }

    /// Checks every measure must pass: minimal at moving = fixed, finite on degenerate input,
    /// masked-out pixels ignored, and the mask size checked.
    pub fn check_common_properties(metric: &dyn Metric) {
        let (w, h) = (40, 30);
        let fixed = random_image(1, w, h);
        let other = random_image(2, w, h);
        let p = metric.prepare(&fixed, None).unwrap();
        let at_fixed = p.cost(&fixed.data);
        let at_other = p.cost(&other.data);
        assert!(at_fixed.is_finite() && at_other.is_finite());
        assert!(
            at_fixed < at_other,
            "{}: {at_fixed} vs {at_other}",
            metric.name()
        );
        // Degenerate inputs stay finite.
        let zero = vec![0.0f32; w * h];
        let constant = Image2::filled(w, h, 3.0f32);
        assert!(p.cost(&zero).is_finite(), "{}", metric.name());
        let pc = metric.prepare(&constant, None).unwrap();
        assert!(pc.cost(&fixed.data).is_finite() && pc.cost(&zero).is_finite());
        let empty = Image2::filled(w, h, false);
        let pe = metric.prepare(&fixed, Some(&empty)).unwrap();
        assert!(pe.cost(&fixed.data).is_finite() && pe.cost(&zero).is_finite());
        // Pixels outside the mask change nothing, in either image.
        let mask = random_mask(3, w, h);
        let pm = metric.prepare(&fixed, Some(&mask)).unwrap();
        let before = pm.cost(&other.data);
        let (mut fixed2, mut other2) = (fixed.clone(), other.clone());
        for (n, &ok) in mask.data.iter().enumerate() {
            if !ok {
                fixed2.data[n] = 1000.0 + n as f32;
                other2.data[n] = -50.0 * n as f32;
            }
        }
        let after = metric
            .prepare(&fixed2, Some(&mask))
            .unwrap()
            .cost(&other2.data);
        assert!(
            (before - after).abs() < 1e-9,
            "{}: {before} vs {after}",
            metric.name()
        );
        // A wrong-sized mask is an error, not a panic.
        let small = Image2::filled(3, 3, true);
        assert!(metric.prepare(&fixed, Some(&small)).is_err());
    }
}
