//! Gradient difference (Penney et al. 1998), with its intensity scale fitted.

use super::{erode, mean_variance_masked, sobel, validity, Mask, Metric, PreparedMetric};
use crate::error::Result;
use crate::volume::Image2;

/// Gradient difference as a cost: `1 - GD(s*) / (2 N)`, in `[0, 1)`.
///
/// Penney et al., "A comparison of similarity measures for use in 2-D-3-D medical image
/// registration", IEEE TMI 17(4), 1998:
/// `GD(s) = sum_p A_u / (A_u + (f_u - s m_u)^2) + A_v / (A_v + (f_v - s m_v)^2)`, where `f_u,
/// f_v, m_u, m_v` are the Sobel derivatives of the fixed and moving images, `A_u, A_v` the
/// variances of the fixed derivatives, and `s` an intensity scale. The scale is fitted for
/// each moving image: `s* = argmax GD(s)` by golden-section search over `s0 * [1/10, 10]`,
/// where `s0 = sign(<grad f, grad m>) * rms(grad f) / rms(grad m)` (so inverted contrast is
/// fitted with a negative scale). `N` counts the valid pixels whose 3 x 3 Sobel support lies in
/// the mask. A direction without fixed gradient variance is left out; a constant fixed image or
/// an empty mask costs 1 (no information); a constant moving image gives `s = 0`, a finite
/// cost below 1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GradientDifference;

struct PreparedGd {
    width: usize,
    height: usize,
    valid: Vec<bool>,
    fu: Vec<f32>,
    fv: Vec<f32>,
    /// `A_u, A_v`.
    a: [f64; 2],
}

impl Metric for GradientDifference {
    fn name(&self) -> String {
        "grad-diff".into()
    }

    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>> {
        let (w, h) = (fixed.width, fixed.height);
        let valid = erode(&validity(fixed, mask)?, w, h, 1);
        let (fu, fv) = sobel(&fixed.data, w, h);
        let a = [
            mean_variance_masked(&fu, &valid).1,
            mean_variance_masked(&fv, &valid).1,
        ];
        Ok(Box::new(PreparedGd {
            width: w,
            height: h,
            valid,
            fu,
            fv,
            a,
        }))
    }
}

impl PreparedGd {
    /// `GD(s)` and the number of terms it sums.
    fn gd(&self, mu: &[f32], mv: &[f32], s: f64) -> (f64, usize) {
        let (mut total, mut terms) = (0.0, 0usize);
        for (dir, (f, m)) in [(&self.fu, mu), (&self.fv, mv)].into_iter().enumerate() {
            let a = self.a[dir];
            if a.is_nan() || a <= 0.0 {
                continue;
            }
            for ((&fp, &mp), &ok) in f.iter().zip(m).zip(&self.valid) {
                if ok {
                    let d = fp as f64 - s * mp as f64;
                    total += a / (a + d * d);
                    terms += 1;
                }
            }
        }
        (total, terms)
    }
}

impl PreparedMetric for PreparedGd {
    fn worst(&self) -> f64 {
        // every gradient difference infinite: `1 - 0`
        1.0
    }

    fn cost(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.width * self.height, "moving image size");
        let (mu, mv) = sobel(moving, self.width, self.height);
        let (mut dot, mut ff, mut mm) = (0.0f64, 0.0f64, 0.0f64);
        for n in (0..moving.len()).filter(|&n| self.valid[n]) {
            let (a, b, c, d) = (
                self.fu[n] as f64,
                self.fv[n] as f64,
                mu[n] as f64,
                mv[n] as f64,
            );
            dot += a * c + b * d;
            ff += a * a + b * b;
            mm += c * c + d * d;
        }
        let s0 = if mm > 0.0 && ff > 0.0 {
            (ff / mm).sqrt() * if dot < 0.0 { -1.0 } else { 1.0 }
        } else {
            0.0
        };
        let gd_at = |t: f64| self.gd(&mu, &mv, s0 * t.exp());
        let (mut best, terms) = gd_at(0.0);
        if terms == 0 {
            return 1.0;
        }
        if s0 != 0.0 {
            // Golden-section search for the maximum over t = ln(s / s0) in [-ln 10, ln 10].
            let phi = 0.5 * (5f64.sqrt() - 1.0);
            let (mut lo, mut hi) = (-(10f64.ln()), 10f64.ln());
            let (mut x1, mut x2) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
            let (mut g1, mut g2) = (gd_at(x1).0, gd_at(x2).0);
            for _ in 0..20 {
                if g1 > g2 {
                    hi = x2;
                    (x2, g2) = (x1, g1);
                    x1 = hi - phi * (hi - lo);
                    g1 = gd_at(x1).0;
                } else {
                    lo = x1;
                    (x1, g1) = (x2, g2);
                    x2 = lo + phi * (hi - lo);
                    g2 = gd_at(x2).0;
                }
            }
            best = best.max(g1).max(g2);
        }
        let cost = 1.0 - best / terms as f64;
        super::finite_or(cost, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::testing::{check_common_properties, random_image};

    #[test]
    fn fits_the_scale_so_contrast_and_offset_do_not_matter() {
        let f = random_image(21, 32, 32);
        let p = GradientDifference.prepare(&f, None).unwrap();
        let c0 = p.cost(&f.data);
        assert!(c0 < 1e-6, "{c0}");
        for (a, b) in [(3.0f32, 10.0f32), (0.4, -2.0), (-1.0, 0.0)] {
            let mapped: Vec<f32> = f.data.iter().map(|v| a * v + b).collect();
            assert!(p.cost(&mapped) < 1e-5, "a = {a}: {}", p.cost(&mapped));
        }
        let other = random_image(22, 32, 32);
        assert!(p.cost(&other.data) > 0.1);
    }

    #[test]
    fn common_properties() {
        check_common_properties(&GradientDifference);
    }
}
