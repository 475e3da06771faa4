//! Normalised cross-correlation over the whole image.

use super::{validity, Mask, MaskedNcc, Metric, PreparedMetric};
use crate::error::Result;
use crate::volume::Image2;

/// Global normalised cross-correlation as a cost: `1 - NCC`, in `[0, 2]`.
///
/// `NCC(f, m) = sum((f - mean f)(m - mean m)) / sqrt(sum((f - mean f)^2) sum((m - mean m)^2))`
/// over the valid pixels (Penney et al., "A comparison of similarity measures for use in 2-D-3-D
/// medical image registration", IEEE TMI 17(4), 1998, where it is "cross correlation").
/// Invariant under `m -> a m + b` for `a > 0`. When either image is constant over the valid
/// pixels, or no pixel is valid, the correlation is undefined; it is taken as 0, so the cost
/// is 1: no evidence either way.
#[derive(Clone, Copy, Debug, Default)]
pub struct Ncc;

impl Metric for Ncc {
    fn name(&self) -> String {
        "ncc".into()
    }

    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>> {
        Ok(Box::new(PreparedNcc(MaskedNcc::new(
            &fixed.data,
            validity(fixed, mask)?,
        ))))
    }
}

struct PreparedNcc(MaskedNcc);

impl PreparedMetric for PreparedNcc {
    fn worst(&self) -> f64 {
        // anti-correlated: NCC -1
        2.0
    }

    fn cost(&self, moving: &[f32]) -> f64 {
        1.0 - self.0.ncc(moving)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::testing::check_common_properties;
    use proptest::prelude::*;

    fn image(data: Vec<f32>) -> Image2<f32> {
        let n = data.len();
        Image2::new(n, 1, data).unwrap()
    }

    #[test]
    fn identical_images_cost_zero_and_inverted_cost_two() {
        let f = image(vec![1.0, 3.0, 2.0, 7.0, 5.0]);
        let p = Ncc.prepare(&f, None).unwrap();
        assert!(p.cost(&f.data).abs() < 1e-12);
        let inv: Vec<f32> = f.data.iter().map(|v| -v).collect();
        assert!((p.cost(&inv) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn constant_images_give_cost_one_not_nan() {
        let f = image(vec![1.0, 3.0, 2.0]);
        assert_eq!(Ncc.prepare(&f, None).unwrap().cost(&[4.0, 4.0, 4.0]), 1.0);
        let c = image(vec![2.0; 3]);
        assert_eq!(Ncc.prepare(&c, None).unwrap().cost(&[1.0, 3.0, 2.0]), 1.0);
        assert_eq!(Ncc.prepare(&c, None).unwrap().cost(&[0.0; 3]), 1.0);
    }

    #[test]
    fn common_properties() {
        check_common_properties(&Ncc);
    }

    proptest! {
        #[test]
        fn invariant_under_positive_affine_maps(
            data in prop::collection::vec(-100.0f32..100.0, 16),
            other in prop::collection::vec(-100.0f32..100.0, 16),
            a in 0.01f32..100.0, b in -1000.0f32..1000.0,
        ) {
            let p = Ncc.prepare(&image(data), None).unwrap();
            let mapped: Vec<f32> = other.iter().map(|v| a * v + b).collect();
            let (c0, c1) = (p.cost(&other), p.cost(&mapped));
            prop_assert!((c0 - c1).abs() < 1e-3, "{} vs {}", c0, c1);
        }
    }
}
