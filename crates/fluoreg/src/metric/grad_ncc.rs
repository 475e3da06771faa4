//! Gradient correlation: NCC of the Sobel derivatives.

use super::{erode, sobel, validity, Mask, MaskedNcc, Metric, PreparedMetric};
use crate::error::{Error, Result};
use crate::pyramid::blur_image;
use crate::volume::Image2;

/// Gradient NCC (gradient correlation) as a cost: `1 - (NCC(f_u, m_u) + NCC(f_v, m_v)) / 2`.
///
/// `f_u, f_v` are the Sobel derivatives along columns and rows, after an optional Gaussian
/// pre-smoothing of both images with `sigma_px` (0: none). Source: Penney et al., IEEE TMI
/// 17(4), 1998 ("gradient correlation"); xreg's and DiffDRR's "gradient NCC". It compares edges,
/// so it ignores slowly varying intensity differences between DRR and X-ray (scatter, heel
/// effect). Only pixels whose whole filter support (Sobel 3 x 3, plus `3 sigma` of smoothing)
/// lies inside the mask count. Invariant under `m -> a m + b`, `a > 0`. A direction in which
/// either image has no gradient contributes 0 (no evidence), so constant images and empty
/// masks cost 1.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GradientNcc {
    /// Gaussian pre-smoothing in pixels (0: none).
    pub sigma_px: f64,
}

/// The filter radius (pixels) of Sobel after a blur of `sigma_px`.
pub(crate) fn gradient_support(sigma_px: f64) -> usize {
    1 + if sigma_px > 0.0 {
        (3.0 * sigma_px).ceil() as usize
    } else {
        0
    }
}

/// Sobel derivatives after the optional blur.
pub(crate) fn smoothed_gradients(
    data: &[f32],
    width: usize,
    height: usize,
    sigma_px: f64,
) -> (Vec<f32>, Vec<f32>) {
    if sigma_px > 0.0 {
        let img = Image2 {
            width,
            height,
            data: data.to_vec(),
        };
        sobel(&blur_image(&img, sigma_px).data, width, height)
    } else {
        sobel(data, width, height)
    }
}

struct PreparedGradientNcc {
    width: usize,
    height: usize,
    sigma_px: f64,
    u: MaskedNcc,
    v: MaskedNcc,
}

impl Metric for GradientNcc {
    fn name(&self) -> String {
        format!("grad-ncc:{}", self.sigma_px)
    }

    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>> {
        if !(self.sigma_px.is_finite() && self.sigma_px >= 0.0) {
            return Err(Error::invalid(
                "grad-ncc sigma",
                "a finite smoothing >= 0 pixels",
                self.sigma_px,
            ));
        }
        let (w, h) = (fixed.width, fixed.height);
        let valid = erode(
            &validity(fixed, mask)?,
            w,
            h,
            gradient_support(self.sigma_px),
        );
        let (gu, gv) = smoothed_gradients(&fixed.data, w, h, self.sigma_px);
        Ok(Box::new(PreparedGradientNcc {
            width: w,
            height: h,
            sigma_px: self.sigma_px,
            u: MaskedNcc::new(&gu, valid.clone()),
            v: MaskedNcc::new(&gv, valid),
        }))
    }
}

impl PreparedMetric for PreparedGradientNcc {
    fn worst(&self) -> f64 {
        // both gradient correlations -1
        2.0
    }

    fn cost(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.width * self.height, "moving image size");
        let (mu, mv) = smoothed_gradients(moving, self.width, self.height, self.sigma_px);
        1.0 - 0.5 * (self.u.ncc(&mu) + self.v.ncc(&mv))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::testing::{check_common_properties, random_image};

    #[test]
    fn is_affine_invariant_and_blind_to_a_smooth_offset_ramp() {
        let f = random_image(11, 32, 24);
        for sigma in [0.0, 1.0] {
            let p = GradientNcc { sigma_px: sigma }.prepare(&f, None).unwrap();
            assert!(p.cost(&f.data).abs() < 1e-9);
            let mapped: Vec<f32> = f.data.iter().map(|v| 2.5 * v + 7.0).collect();
            assert!(p.cost(&mapped).abs() < 1e-6);
        }
    }

    #[test]
    fn common_properties() {
        check_common_properties(&GradientNcc { sigma_px: 0.0 });
        check_common_properties(&GradientNcc { sigma_px: 0.8 });
    }
}
