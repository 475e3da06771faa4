//! Local (patch-wise) normalised cross-correlation with integral images.

use super::{mean_variance, Metric, PreparedMetric, RELATIVE_VARIANCE_FLOOR};
use crate::volume::Image2;

/// Local NCC as a cost: `1 - mean_p NCC(f|W(p), m|W(p))`.
///
/// `W(p)` is the square window of `patch x patch` pixels centred on pixel `p`, clipped to the
/// image; the mean runs over the pixels whose fixed window has structure (variance above a
/// tiny fraction of the image's). This is the measure Zikic et al. (SPIE 2010) used for the
/// MRF registration; the sliding-window form is that of Avants et al.'s ANTs "CC" and of
/// DiffDRR's local NCC. Window sums come from summed-area tables, so the cost per pixel does
/// not grow with the patch size.
///
/// Degenerate cases, all finite: a window where the moving image is constant contributes 0
/// (no correlation); if no fixed window has structure the cost is 1.
#[derive(Clone, Copy, Debug)]
pub struct LocalNcc {
    /// Window side in pixels (odd, >= 3).
    pub patch: usize,
}

impl LocalNcc {
    /// A local NCC with the given window side, rounded up to the next odd number >= 3.
    pub fn new(patch: usize) -> Self {
        Self {
            patch: (patch.max(3)) | 1,
        }
    }
}

impl Default for LocalNcc {
    fn default() -> Self {
        Self::new(11)
    }
}

/// Summed-area table with one row and column of zeros in front: `s[(y)(w+1) + x]` is the sum
/// over pixels `[0, x) x [0, y)`.
fn summed_area(width: usize, height: usize, value: impl Fn(usize) -> f64) -> Vec<f64> {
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

/// One clipped window: its corners in the summed-area table and its pixel count.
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
    fixed: Vec<f32>,
    /// Windows with structure in the fixed image, with their fixed mean and variance * n.
    windows: Vec<(Window, f64, f64)>,
}

impl Metric for LocalNcc {
    fn name(&self) -> String {
        format!("local-ncc({})", self.patch)
    }

    fn prepare(&self, fixed: &Image2<f32>) -> Box<dyn PreparedMetric> {
        let (w, h) = (fixed.width, fixed.height);
        let f = &fixed.data;
        let sf = summed_area(w, h, |i| f[i] as f64);
        let sff = summed_area(w, h, |i| (f[i] as f64).powi(2));
        let (_, global_var) = mean_variance(f);
        let floor = RELATIVE_VARIANCE_FLOOR * global_var;
        let r = self.patch / 2;
        let w1 = w + 1;
        let mut windows = Vec::with_capacity(w * h);
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let win = Window {
                    a: y0 * w1 + x0,
                    b: y0 * w1 + x1,
                    c: y1 * w1 + x0,
                    d: y1 * w1 + x1,
                    n: ((x1 - x0) * (y1 - y0)) as f64,
                };
                let mean = win.sum(&sf) / win.n;
                let var_n = win.sum(&sff) - win.n * mean * mean;
                if global_var > 0.0 && var_n > floor * win.n {
                    windows.push((win, mean, var_n));
                }
            }
        }
        Box::new(PreparedLocalNcc {
            width: w,
            height: h,
            fixed: fixed.data.clone(),
            windows,
        })
    }
}

impl PreparedMetric for PreparedLocalNcc {
    fn cost(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.width * self.height, "moving image size");
        if self.windows.is_empty() {
            return 1.0;
        }
        let (w, h) = (self.width, self.height);
        let sm = summed_area(w, h, |i| moving[i] as f64);
        let smm = summed_area(w, h, |i| (moving[i] as f64).powi(2));
        let sfm = summed_area(w, h, |i| self.fixed[i] as f64 * moving[i] as f64);
        let (_, global_var) = mean_variance(moving);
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
    use rand::{Rng, SeedableRng};

    fn random_image(seed: u64, w: usize, h: usize) -> Image2<f32> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Image2::new(w, h, (0..w * h).map(|_| rng.gen_range(0.0..10.0)).collect()).unwrap()
    }

    /// The definition, computed window by window.
    fn naive(f: &Image2<f32>, m: &Image2<f32>, patch: usize) -> f64 {
        let r = patch as isize / 2;
        let (w, h) = (f.width as isize, f.height as isize);
        let (mut total, mut count) = (0.0, 0usize);
        for y in 0..h {
            for x in 0..w {
                let (mut fv, mut mv) = (vec![], vec![]);
                for yy in (y - r).max(0)..(y + r + 1).min(h) {
                    for xx in (x - r).max(0)..(x + r + 1).min(w) {
                        fv.push(f.get(xx as usize, yy as usize) as f64);
                        mv.push(m.get(xx as usize, yy as usize) as f64);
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
    fn matches_the_naive_definition_on_random_images() {
        for (seed, patch) in [(1, 3), (2, 5), (3, 11)] {
            let f = random_image(seed, 23, 17);
            let m = random_image(seed + 100, 23, 17);
            let fast = LocalNcc::new(patch).prepare(&f).cost(&m.data);
            let slow = naive(&f, &m, patch);
            assert!(
                (fast - slow).abs() < 1e-9,
                "patch {patch}: {fast} vs {slow}"
            );
        }
    }

    #[test]
    fn identical_is_zero_affine_invariant_and_constant_is_finite() {
        let f = random_image(7, 20, 20);
        let p = LocalNcc::new(7).prepare(&f);
        assert!(p.cost(&f.data).abs() < 1e-9);
        let mapped: Vec<f32> = f.data.iter().map(|v| 3.0 * v + 50.0).collect();
        assert!(p.cost(&mapped).abs() < 1e-6);
        assert_eq!(p.cost(&vec![2.0; 400]), 1.0);
        let constant = Image2::filled(20, 20, 1.0f32);
        assert_eq!(LocalNcc::new(7).prepare(&constant).cost(&f.data), 1.0);
    }
}
