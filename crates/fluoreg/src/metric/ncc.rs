//! Normalised cross-correlation over the whole image.

use super::{mean_variance, Metric, PreparedMetric};
use crate::volume::Image2;

/// Global normalised cross-correlation as a cost: `1 - NCC`, in `[0, 2]`.
///
/// `NCC(f, m) = sum((f - mean f)(m - mean m)) / sqrt(sum((f - mean f)^2) sum((m - mean m)^2))`
/// (e.g. Penney et al., IEEE TMI 17(4), 1998, where it is called "cross correlation").
/// Invariant under `m -> a m + b` for `a > 0`. When either image is constant (variance 0) the
/// correlation is undefined; it is taken as 0, so the cost is 1: no evidence either way.
#[derive(Clone, Copy, Debug, Default)]
pub struct Ncc;

struct PreparedNcc {
    /// `(f - mean f) / ||f - mean f||`, or zeros for a constant fixed image.
    fixed_unit: Vec<f64>,
}

impl Metric for Ncc {
    fn name(&self) -> String {
        "ncc".into()
    }

    fn prepare(&self, fixed: &Image2<f32>) -> Box<dyn PreparedMetric> {
        let (mean, var) = mean_variance(&fixed.data);
        let norm = (var * fixed.data.len() as f64).sqrt();
        let fixed_unit = if var > 0.0 && norm.is_finite() {
            fixed
                .data
                .iter()
                .map(|&f| (f as f64 - mean) / norm)
                .collect()
        } else {
            vec![0.0; fixed.data.len()]
        };
        Box::new(PreparedNcc { fixed_unit })
    }
}

impl PreparedMetric for PreparedNcc {
    fn cost(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.fixed_unit.len(), "moving image size");
        let (mean, var) = mean_variance(moving);
        let norm = (var * moving.len() as f64).sqrt();
        if !(var > 0.0 && norm.is_finite()) {
            return 1.0;
        }
        // sum(f_unit) = 0, so the moving mean need not be subtracted from the dot product;
        // it is anyway, which keeps rounding small for large offsets b.
        let dot: f64 = self
            .fixed_unit
            .iter()
            .zip(moving)
            .map(|(f, &m)| f * (m as f64 - mean))
            .sum();
        let ncc = (dot / norm).clamp(-1.0, 1.0);
        if ncc.is_finite() {
            1.0 - ncc
        } else {
            1.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn image(data: Vec<f32>) -> Image2<f32> {
        let n = data.len();
        Image2::new(n, 1, data).unwrap()
    }

    #[test]
    fn identical_images_cost_zero_and_inverted_cost_two() {
        let f = image(vec![1.0, 3.0, 2.0, 7.0, 5.0]);
        let p = Ncc.prepare(&f);
        assert!(p.cost(&f.data).abs() < 1e-12);
        let inv: Vec<f32> = f.data.iter().map(|v| -v).collect();
        assert!((p.cost(&inv) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn constant_images_give_cost_one_not_nan() {
        let f = image(vec![1.0, 3.0, 2.0]);
        assert_eq!(Ncc.prepare(&f).cost(&[4.0, 4.0, 4.0]), 1.0);
        let c = image(vec![2.0; 3]);
        assert_eq!(Ncc.prepare(&c).cost(&[1.0, 3.0, 2.0]), 1.0);
        assert_eq!(Ncc.prepare(&c).cost(&[0.0; 3]), 1.0);
    }

    proptest! {
        #[test]
        fn invariant_under_positive_affine_maps(
            data in prop::collection::vec(-100.0f32..100.0, 16),
            other in prop::collection::vec(-100.0f32..100.0, 16),
            a in 0.01f32..100.0, b in -1000.0f32..1000.0,
        ) {
            let p = Ncc.prepare(&image(data));
            let mapped: Vec<f32> = other.iter().map(|v| a * v + b).collect();
            let (c0, c1) = (p.cost(&other), p.cost(&mapped));
            prop_assert!((c0 - c1).abs() < 1e-3, "{} vs {}", c0, c1);
        }
    }
}
