//! Image similarity measures, all expressed as costs (lower is better).
//!
//! A [`Metric`] prepares the fixed (target) image once per pyramid level, giving a
//! [`PreparedMetric`] that then scores many moving images (DRRs) of the same size.

pub mod local_ncc;
pub mod ncc;

pub use local_ncc::LocalNcc;
pub use ncc::Ncc;

use crate::volume::Image2;

/// A similarity measure between a fixed image and moving images, as a cost.
pub trait Metric: Send + Sync + std::fmt::Debug {
    /// A short name for logs and result files, e.g. `ncc` or `local-ncc(11)`.
    fn name(&self) -> String;

    /// Precompute what depends on the fixed image alone.
    fn prepare(&self, fixed: &Image2<f32>) -> Box<dyn PreparedMetric>;
}

/// A metric bound to one fixed image.
pub trait PreparedMetric: Send + Sync {
    /// The cost of a moving image of the fixed image's size (row-major pixels). Always finite.
    /// Panics when the size differs (a programming error: the caller renders at that size).
    fn cost(&self, moving: &[f32]) -> f64;
}

/// Variances below this fraction of the image's global variance count as "constant": a patch
/// or image without structure carries no information, and dividing by it would give NaN.
pub(crate) const RELATIVE_VARIANCE_FLOOR: f64 = 1e-10;

/// Mean and variance (population) of a slice, in f64.
pub(crate) fn mean_variance(x: &[f32]) -> (f64, f64) {
    let n = x.len().max(1) as f64;
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    (mean, var)
}
