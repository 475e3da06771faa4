//! Pattern intensity (Weese et al. 1997; Penney et al. 1998).

use super::{mean_variance_masked, validity, Mask, Metric, PreparedMetric};
use crate::error::{Error, Result};
use crate::volume::Image2;

/// Pattern intensity as a cost: `1 - P / pairs`, in `[0, 1)`.
///
/// `P = sum_p sum_(q: 0 < |p - q| <= r) sigma^2 / (sigma^2 + (d_p - d_q)^2)` with the difference
/// image `d = f - s m` (Weese et al., "Voxel-based 2-D/3-D registration of fluoroscopy images
/// and CT scans for image-guided surgery", IEEE TITB 1(4), 1997; Penney et al. 1998, with
/// `r = 3`). A good match leaves `d` smooth, so neighbouring differences are small and `P` is
/// large. The scale `s` is the least-squares fit of `m` to `f` (`cov(f, m) / var(m)`; 0 for a
/// constant `m`); `sigma` is `sigma_fraction` times the fixed image's standard deviation, so the
/// measure does not depend on the image's units. Each unordered pair of valid pixels within the
/// disc counts once. A constant fixed image or no valid pair costs 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatternIntensity {
    /// Neighbourhood radius in pixels (>= 1; Penney et al. use 3).
    pub radius: usize,
    /// `sigma` as a fraction of the fixed image's standard deviation.
    pub sigma_fraction: f64,
}

impl Default for PatternIntensity {
    fn default() -> Self {
        Self {
            radius: 3,
            sigma_fraction: 0.3,
        }
    }
}

struct PreparedPi {
    width: usize,
    height: usize,
    fixed: Vec<f32>,
    valid: Vec<bool>,
    /// Half of the disc's offsets: each unordered pair once.
    offsets: Vec<(isize, isize)>,
    sigma2: f64,
    fixed_mean: f64,
}

impl Metric for PatternIntensity {
    fn name(&self) -> String {
        format!("pattern-intensity:{}:{}", self.radius, self.sigma_fraction)
    }

    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>> {
        if self.radius == 0 || self.radius > 32 {
            return Err(Error::invalid(
                "pattern-intensity radius",
                "1..=32 pixels",
                self.radius,
            ));
        }
        if !(self.sigma_fraction.is_finite() && self.sigma_fraction > 0.0) {
            return Err(Error::invalid(
                "pattern-intensity sigma",
                "a finite fraction > 0",
                self.sigma_fraction,
            ));
        }
        let valid = validity(fixed, mask)?;
        let (fixed_mean, var) = mean_variance_masked(&fixed.data, &valid);
        let r = self.radius as isize;
        let offsets = (-r..=r)
            .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
            .filter(|&(dx, dy)| dx * dx + dy * dy <= r * r && (dy > 0 || (dy == 0 && dx > 0)))
            .collect();
        Ok(Box::new(PreparedPi {
            width: fixed.width,
            height: fixed.height,
            fixed: fixed.data.clone(),
            valid,
            offsets,
            sigma2: self.sigma_fraction.powi(2) * var,
            fixed_mean,
        }))
    }
}

impl PreparedMetric for PreparedPi {
    fn worst(&self) -> f64 {
        // every pair infinitely far: `1 - 0`
        1.0
    }

    fn cost(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.fixed.len(), "moving image size");
        if self.sigma2.is_nan() || self.sigma2 <= 0.0 {
            return 1.0;
        }
        let (m_mean, m_var) = mean_variance_masked(moving, &self.valid);
        let mut cov = 0.0;
        let mut n = 0usize;
        for ((&f, &m), &ok) in self.fixed.iter().zip(moving).zip(&self.valid) {
            if ok {
                cov += (f as f64 - self.fixed_mean) * (m as f64 - m_mean);
                n += 1;
            }
        }
        let s = if m_var > 0.0 && n > 0 {
            cov / n as f64 / m_var
        } else {
            0.0
        };
        let d: Vec<f64> = self
            .fixed
            .iter()
            .zip(moving)
            .map(|(&f, &m)| f as f64 - s * m as f64)
            .collect();
        let (w, h) = (self.width as isize, self.height as isize);
        let (mut total, mut pairs) = (0.0, 0usize);
        for y in 0..h {
            for x in 0..w {
                let p = (y * w + x) as usize;
                if !self.valid[p] {
                    continue;
                }
                for &(dx, dy) in &self.offsets {
                    let (qx, qy) = (x + dx, y + dy);
                    if qx < 0 || qx >= w || qy >= h {
                        continue;
                    }
                    let q = (qy * w + qx) as usize;
                    if self.valid[q] {
                        let diff = d[p] - d[q];
                        total += self.sigma2 / (self.sigma2 + diff * diff);
                        pairs += 1;
                    }
                }
            }
        }
        if pairs == 0 {
            return 1.0;
        }
        let cost = 1.0 - total / pairs as f64;
        super::finite_or(cost, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::testing::{check_common_properties, random_image};

    #[test]
    fn a_perfect_match_up_to_scale_costs_zero() {
        let f = random_image(31, 30, 30);
        let p = PatternIntensity::default().prepare(&f, None).unwrap();
        assert!(p.cost(&f.data).abs() < 1e-9);
        let scaled: Vec<f32> = f.data.iter().map(|v| 0.5 * v + 3.0).collect();
        assert!(p.cost(&scaled).abs() < 1e-6);
    }

    #[test]
    fn matches_a_hand_computed_case() {
        // f = [0, 1, 0], m constant: s = 0, d = f. var(f) = 2/9, so sigma^2 = 2/9 with
        // sigma_fraction 1. Pairs (0,1) and (1,2) both differ by 1: each scores
        // (2/9) / (2/9 + 1) = 2/11, so P / pairs = 2/11 and the cost is 9/11.
        let p = PatternIntensity {
            radius: 1,
            sigma_fraction: 1.0,
        };
        let f = Image2::new(3, 1, vec![0.0, 1.0, 0.0]).unwrap();
        let cost = p.prepare(&f, None).unwrap().cost(&[5.0, 5.0, 5.0]);
        assert!((cost - 9.0 / 11.0).abs() < 1e-12, "{cost}");
    }

    #[test]
    fn common_properties() {
        check_common_properties(&PatternIntensity::default());
    }
}
