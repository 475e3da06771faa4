//! Sum of squared differences.

use super::{validity, Mask, Metric, PreparedMetric};
use crate::error::Result;
use crate::volume::Image2;

/// Mean squared difference as a cost: `(1/N) sum_p (f_p - m_p)^2` over the valid pixels.
///
/// The simplest measure (xreg's SSD; Penney et al. 1998 compare it too): right only when the
/// DRR and the X-ray share one intensity scale, e.g. DRR-to-DRR tests. Not invariant to any
/// intensity change. An empty mask costs 0 (no residual to measure).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Ssd;

struct PreparedSsd {
    fixed: Vec<f32>,
    valid: Vec<bool>,
}

impl Metric for Ssd {
    fn name(&self) -> String {
        "ssd".into()
    }

    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>> {
        Ok(Box::new(PreparedSsd {
            fixed: fixed.data.clone(),
            valid: validity(fixed, mask)?,
        }))
    }
}

/// SSD's worst value: finite (so that sums of costs stay finite) and far beyond the mean
/// squared difference of any images a registration meets.
const WORST_SSD: f64 = 1e150;

impl PreparedMetric for PreparedSsd {
    fn worst(&self) -> f64 {
        // no bound: a value far beyond any real mean squared difference
        WORST_SSD
    }

    fn cost(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.fixed.len(), "moving image size");
        let (mut n, mut sum) = (0usize, 0.0f64);
        for ((&f, &m), &ok) in self.fixed.iter().zip(moving).zip(&self.valid) {
            if ok {
                n += 1;
                sum += (f as f64 - m as f64).powi(2);
            }
        }
        if n == 0 {
            0.0
        } else {
            sum / n as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::testing::check_common_properties;

    #[test]
    fn is_the_mean_squared_difference() {
        let f = Image2::new(3, 1, vec![1.0, 2.0, 3.0]).unwrap();
        assert!((Ssd.prepare(&f, None).unwrap().cost(&[1.0, 4.0, 0.0]) - 13.0 / 3.0).abs() < 1e-12);
        let mask = Image2::new(3, 1, vec![true, false, true]).unwrap();
        assert!((Ssd.prepare(&f, Some(&mask)).unwrap().cost(&[1.0, 4.0, 0.0]) - 4.5).abs() < 1e-12);
    }

    #[test]
    fn common_properties() {
        check_common_properties(&Ssd);
    }
}
