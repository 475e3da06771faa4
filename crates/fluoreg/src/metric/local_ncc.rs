//! Local (patch-wise) normalised cross-correlation with integral images.

use super::{validity, Mask, Metric, PreparedMetric, RELATIVE_VARIANCE_FLOOR};
use crate::error::Result;
use crate::volume::Image2;

/// Local NCC as a cost: `1 - mean_p NCC(f|W(p), m|W(p))`.
///
/// `W(p)` is the square window of `patch x patch` pixels centred on pixel `p`, clipped to the
/// image, restricted to valid pixels; the mean runs over the valid pixels whose fixed window
/// has structure (variance above a tiny fraction of the image's). This is the measure Zikic et
/// al. (SPIE 2010) used for the MRF registration; the sliding-window form is that of ANTs' "CC"
/// (Avants et al., Med. Image Anal. 12(1), 2008) and of DiffDRR's patch NCC. Window sums come
/// from summed-area tables, so the cost per pixel does not grow with the patch size.
///
/// Degenerate cases, all finite: a window where the moving image is constant contributes 0
/// (no correlation); if no fixed window has structure (constant image, empty mask) the cost
/// is 1. Invariant under `m -> a m + b`, `a > 0`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LocalNcc {
    /// Window side in pixels (odd, >= 3).
    pub patch: usize,
}

impl LocalNcc {
    /// A local NCC with windows of `patch` pixels. The side must be odd and at least 3;
    /// [`Metric::prepare`] refuses any other (one policy with [`super::MetricChoice`]'s
    /// parser, no silent rounding).
    pub fn new(patch: usize) -> Self {
        Self { patch }
    }
}

impl Default for LocalNcc {
    fn default() -> Self {
        Self::new(11)
    }
}

/// Summed-area table with one row and column of zeros in front: `s[y (w+1) + x]` is the sum
/// over pixels `[0, x) x [0, y)`.
pub(crate) fn summed_area(width: usize, height: usize, value: impl Fn(usize) -> f64) -> Vec<f64> {
    let w1 = width + 1;
    let mut s = vec![0.0f64; w1 * (height + 1)];
    for y in 0..height {
        let mut row_sum = 0.0;
        for x in 0..width {
            row_sum += value(y * width + x);
            s[(y + 1) * w1 + x + 1] = s[y * w1 + x + 1] + row_sum;
        }
    }
    s
}

/// One clipped window: its corners in the summed-area table and its valid-pixel count.
#[derive(Clone, Copy)]
struct Window {
    a: usize,
    b: usize,
    c: usize,
    d: usize,
    n: f64,
}

impl Window {
    #[inline]
    fn sum(&self, s: &[f64]) -> f64 {
        s[self.d] - s[self.b] - s[self.c] + s[self.a]
    }
}

struct PreparedLocalNcc {
    width: usize,
    height: usize,
    /// Fixed values, 0 at invalid pixels.
    fixed: Vec<f32>,
    valid: Vec<bool>,
    /// Windows with structure in the fixed image, with their fixed mean and variance * n.
    windows: Vec<(Window, f64, f64)>,
}

impl Metric for LocalNcc {
    fn name(&self) -> String {
        format!("local-ncc:{}", self.patch)
    }

    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>> {
        if self.patch < 3 || self.patch.is_multiple_of(2) {
            return Err(crate::Error::invalid(
                "local-ncc patch",
                "an odd window side >= 3 pixels",
                self.patch,
            ));
        }
        let valid = validity(fixed, mask)?;
        let (w, h) = (fixed.width, fixed.height);
        let f: Vec<f32> = fixed
            .data
            .iter()
            .zip(&valid)
            .map(|(&v, &ok)| if ok { v } else { 0.0 })
            .collect();
        let count = summed_area(w, h, |i| valid[i] as u8 as f64);
        let sf = summed_area(w, h, |i| f[i] as f64);
        let sff = summed_area(w, h, |i| (f[i] as f64).powi(2));
        let (_, global_var) = super::mean_variance_masked(&fixed.data, &valid);
        let floor = RELATIVE_VARIANCE_FLOOR * global_var;
        let r = self.patch / 2;
        let w1 = w + 1;
        let mut windows = Vec::with_capacity(w * h);
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for x in 0..w {
                if !valid[y * w + x] {
                    continue;
                }
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let mut win = Window {
                    a: y0 * w1 + x0,
                    b: y0 * w1 + x1,
                    c: y1 * w1 + x0,
                    d: y1 * w1 + x1,
                    n: 0.0,
                };
                win.n = win.sum(&count);
                let mean = win.sum(&sf) / win.n;
                let var_n = win.sum(&sff) - win.n * mean * mean;
                if global_var > 0.0 && var_n > floor * win.n {
                    windows.push((win, mean, var_n));
                }
            }
        }
        Ok(Box::new(PreparedLocalNcc {
            width: w,
            height: h,
            fixed: f,
            valid,
            windows,
        }))
    }
}

impl PreparedMetric for PreparedLocalNcc {
    fn worst(&self) -> f64 {
        // every window anti-correlated
        2.0
    }

    fn cost(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.width * self.height, "moving image size");
        if self.windows.is_empty() {
            return 1.0;
        }
        let (w, h) = (self.width, self.height);
        let m = |i: usize| if self.valid[i] { moving[i] as f64 } else { 0.0 };
        let sm = summed_area(w, h, m);
        let smm = summed_area(w, h, |i| m(i).powi(2));
        let sfm = summed_area(w, h, |i| self.fixed[i] as f64 * m(i));
        let (_, global_var) = super::mean_variance_masked(moving, &self.valid);
        let floor = RELATIVE_VARIANCE_FLOOR * global_var;
        let mut total = 0.0;
        for (win, f_mean, f_var_n) in &self.windows {
            let m_sum = win.sum(&sm);
            let m_mean = m_sum / win.n;
            let m_var_n = win.sum(&smm) - m_sum * m_mean;
            if !(global_var > 0.0 && m_var_n > floor * win.n) {
                continue;
            }
            let cov_n = win.sum(&sfm) - f_mean * m_sum;
            let ncc = cov_n / (f_var_n * m_var_n).sqrt();
            if ncc.is_finite() {
                total += ncc.clamp(-1.0, 1.0);
            }
        }
        1.0 - total / self.windows.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::testing::{check_common_properties, random_image, random_mask};

    /// The definition, computed window by window over valid pixels.
    fn naive(f: &Image2<f32>, m: &Image2<f32>, valid: &[bool], patch: usize) -> f64 {
        let r = patch as isize / 2;
        let (w, h) = (f.width as isize, f.height as isize);
        let (mut total, mut count) = (0.0, 0usize);
        for y in 0..h {
            for x in 0..w {
                if !valid[(y * w + x) as usize] {
                    continue;
                }
                let (mut fv, mut mv) = (vec![], vec![]);
                for yy in (y - r).max(0)..(y + r + 1).min(h) {
                    for xx in (x - r).max(0)..(x + r + 1).min(w) {
                        if valid[(yy * w + xx) as usize] {
                            fv.push(f.get(xx as usize, yy as usize) as f64);
                            mv.push(m.get(xx as usize, yy as usize) as f64);
                        }
                    }
                }
                let n = fv.len() as f64;
                let (fm, mm) = (fv.iter().sum::<f64>() / n, mv.iter().sum::<f64>() / n);
                let cov: f64 = fv.iter().zip(&mv).map(|(a, b)| (a - fm) * (b - mm)).sum();
                let vf: f64 = fv.iter().map(|a| (a - fm).powi(2)).sum();
                let vm: f64 = mv.iter().map(|b| (b - mm).powi(2)).sum();
                if vf > 1e-9 {
                    count += 1;
                    if vm > 1e-9 {
                        total += cov / (vf * vm).sqrt();
                    }
                }
            }
        }
        1.0 - total / count as f64
    }

    #[test]
    fn matches_the_naive_definition_on_random_images_with_and_without_masks() {
        for (seed, patch) in [(1, 3), (2, 5), (3, 11)] {
            let f = random_image(seed, 23, 17);
            let m = random_image(seed + 100, 23, 17);
            let mask = random_mask(seed + 7, 23, 17);
            for mask in [None, Some(&mask)] {
                let valid = super::super::validity(&f, mask).unwrap();
                let fast = LocalNcc::new(patch)
                    .prepare(&f, mask)
                    .unwrap()
                    .cost(&m.data);
                let slow = naive(&f, &m, &valid, patch);
                assert!(
                    (fast - slow).abs() < 1e-9,
                    "patch {patch}: {fast} vs {slow}"
                );
            }
        }
    }

    #[test]
    fn identical_is_zero_affine_invariant_and_constant_is_finite() {
        let f = random_image(7, 20, 20);
        let p = LocalNcc::new(7).prepare(&f, None).unwrap();
        assert!(p.cost(&f.data).abs() < 1e-9);
        let mapped: Vec<f32> = f.data.iter().map(|v| 3.0 * v + 50.0).collect();
        assert!(p.cost(&mapped).abs() < 1e-6);
        assert_eq!(p.cost(&[2.0; 400]), 1.0);
        let constant = Image2::filled(20, 20, 1.0f32);
        assert_eq!(
            LocalNcc::new(7)
                .prepare(&constant, None)
                .unwrap()
                .cost(&f.data),
            1.0
        );
    }

    #[test]
    fn common_properties() {
        check_common_properties(&LocalNcc::new(5));
    }

    #[test]
    fn an_even_or_tiny_patch_is_refused_not_rounded() {
        let f = random_image(4, 9, 9);
        for patch in [0, 1, 4] {
            let Err(e) = LocalNcc::new(patch).prepare(&f, None) else {
                panic!("patch {patch} was accepted");
            };
            assert!(e.to_string().contains("odd window side"), "{e}");
        }
    }
}
