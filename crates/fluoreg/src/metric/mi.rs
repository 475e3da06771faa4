//! Mutual information and normalised mutual information from a joint histogram.

use super::{validity, Mask, Metric, PreparedMetric};
use crate::error::{Error, Result};
use crate::volume::Image2;

/// How a pixel's value is spread over histogram bins.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Binning {
    /// Linear interpolation between the two nearest bins (partial-volume binning; Maes et al.,
    /// IEEE TMI 16(2), 1997).
    Linear,
    /// A cubic B-spline Parzen window over four bins (Mattes et al., IEEE TMI 22(1), 2003):
    /// a smoother cost in the pose.
    Parzen,
}

/// Mutual information as a cost: `-MI` in nats, or normalised MI as `2 - NMI`.
///
/// `MI = sum p(f, m) ln(p(f, m) / (p(f) p(m)))` and `NMI = (H(f) + H(m)) / H(f, m)` (Studholme
/// et al., Pattern Recognition 32(1), 1999) over a joint histogram of `bins x bins` bins. Each
/// image's valid pixels are mapped linearly from their own `[min, max]` to bin positions
/// `[0, bins - 1]`, then spread by the [`Binning`]. MI needs no linear relation between DRR and
/// X-ray, only a consistent one: it is invariant under strictly monotone remaps of either image
/// as long as distinct intensities stay a few bins apart. `-MI` is minimal (`-H(f)`) at
/// `m = f`; `2 - NMI` is 0 there.
///
/// Degenerate cases: a constant image or an empty mask carries no information: `-MI = 0` and
/// `2 - NMI = 1`.
///
/// The bins are capped by the pixels: an image of `n` used pixels gets at most
/// `max(4, floor(4 sqrt(n)))` bins per axis ([`bins_for_pixels`]), so that the joint histogram
/// has at most 16 cells per pixel (`mi:4096` on a 24 x 24 pyramid level would fill and scan
/// 16.8 M cells per evaluation for 576 pixels). The default 64 bins are not capped down to
/// 16 x 16 pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MutualInformation {
    /// Bins per image axis (>= 4).
    pub bins: usize,
    /// Bin spreading.
    pub binning: Binning,
    /// `true`: normalised MI (`2 - NMI`); `false`: `-MI`.
    pub normalized: bool,
}

impl Default for MutualInformation {
    /// 64 bins, Parzen windowing, plain MI.
    fn default() -> Self {
        Self {
            bins: 64,
            binning: Binning::Parzen,
            normalized: false,
        }
    }
}

/// The bins per axis an image of `pixels` used pixels gets when `bins` are asked for: at most
/// `max(4, floor(4 sqrt(pixels)))` (see [`MutualInformation`]).
pub fn bins_for_pixels(bins: usize, pixels: usize) -> usize {
    let cap = ((4.0 * (pixels as f64).sqrt()).floor() as usize).max(4);
    bins.min(cap)
}

/// Bins a histogram is padded with on each side, so that a Parzen window never falls off.
const PAD: usize = 2;

/// The cubic B-spline, support (-2, 2).
fn bspline3(u: f64) -> f64 {
    let a = u.abs();
    if a < 1.0 {
        2.0 / 3.0 - a * a + 0.5 * a * a * a
    } else if a < 2.0 {
        (2.0 - a).powi(3) / 6.0
    } else {
        0.0
    }
}

/// First padded bin and the weights of up to four consecutive bins for bin position `x`.
fn spread(x: f64, bins: usize, binning: Binning) -> (usize, [f64; 4]) {
    let x = x.clamp(0.0, (bins - 1) as f64);
    let i = (x.floor() as usize).min(bins - 2);
    let t = x - i as f64;
    match binning {
        Binning::Linear => (i + PAD, [1.0 - t, t, 0.0, 0.0]),
        Binning::Parzen => (
            i + PAD - 1,
            [
                bspline3(t + 1.0),
                bspline3(t),
                bspline3(1.0 - t),
                bspline3(2.0 - t),
            ],
        ),
    }
}

/// Each valid pixel's `(first bin, weights)`, values mapped from their own range.
fn bin_all(data: &[f32], valid: &[bool], bins: usize, binning: Binning) -> Vec<(usize, [f64; 4])> {
    let (lo, hi) = data
        .iter()
        .zip(valid)
        .filter(|(_, &ok)| ok)
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), (&v, _)| {
            (a.min(v), b.max(v))
        });
    let scale = if hi > lo {
        (bins - 1) as f64 / (hi as f64 - lo as f64)
    } else {
        0.0
    };
    data.iter()
        .zip(valid)
        .filter(|(_, &ok)| ok)
        .map(|(&v, _)| spread((v as f64 - lo as f64) * scale, bins, binning))
        .collect()
}

struct PreparedMi {
    options: MutualInformation,
    valid: Vec<bool>,
    fixed_bins: Vec<(usize, [f64; 4])>,
}

impl Metric for MutualInformation {
    fn name(&self) -> String {
        let kind = if self.normalized { "nmi" } else { "mi" };
        let binning = match self.binning {
            Binning::Linear => "linear",
            Binning::Parzen => "parzen",
        };
        format!("{kind}:{}:{binning}", self.bins)
    }

    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>> {
        if self.bins < 4 || self.bins > 4096 {
            return Err(Error::invalid("bins", "a bin count in 4..=4096", self.bins));
        }
        let valid = validity(fixed, mask)?;
        let used = valid.iter().filter(|&&v| v).count();
        let options = MutualInformation {
            bins: bins_for_pixels(self.bins, used),
            ..*self
        };
        let fixed_bins = bin_all(&fixed.data, &valid, options.bins, options.binning);
        Ok(Box::new(PreparedMi {
            options,
            valid,
            fixed_bins,
        }))
    }
}

/// `-sum p ln p` of the positive entries.
fn entropy(p: impl Iterator<Item = f64>) -> f64 {
    -p.filter(|&v| v > 0.0).map(|v| v * v.ln()).sum::<f64>()
}

impl PreparedMetric for PreparedMi {
    fn worst(&self) -> f64 {
        // independent images: MI 0, NMI 1
        if self.options.normalized {
            1.0
        } else {
            0.0
        }
    }

    fn cost(&self, moving: &[f32]) -> f64 {
        assert_eq!(moving.len(), self.valid.len(), "moving image size");
        let no_information = if self.options.normalized { 1.0 } else { 0.0 };
        let n = self.fixed_bins.len();
        if n == 0 {
            return no_information;
        }
        let o = &self.options;
        let side = o.bins + 2 * PAD;
        let taps = match o.binning {
            Binning::Linear => 2,
            Binning::Parzen => 4,
        };
        let moving_bins = bin_all(moving, &self.valid, o.bins, o.binning);
        let mut joint = vec![0.0f64; side * side];
        for ((bf, wf), (bm, wm)) in self.fixed_bins.iter().zip(&moving_bins) {
            for (a, &fa) in wf.iter().take(taps).enumerate() {
                let row = &mut joint[(bf + a) * side + bm..(bf + a) * side + bm + taps];
                for (cell, &mb) in row.iter_mut().zip(wm) {
                    *cell += fa * mb;
                }
            }
        }
        let total: f64 = joint.iter().sum();
        if total.is_nan() || total <= 0.0 {
            return no_information;
        }
        joint.iter_mut().for_each(|v| *v /= total);
        let pf: Vec<f64> = (0..side)
            .map(|i| joint[i * side..(i + 1) * side].iter().sum())
            .collect();
        let pm: Vec<f64> = (0..side)
            .map(|j| (0..side).map(|i| joint[i * side + j]).sum())
            .collect();
        let (hf, hm, hfm) = (
            entropy(pf.into_iter()),
            entropy(pm.into_iter()),
            entropy(joint.iter().copied()),
        );
        let cost = if o.normalized {
            if hfm > 0.0 {
                2.0 - (hf + hm) / hfm
            } else {
                no_information
            }
        } else {
            -(hf + hm - hfm)
        };
        super::finite_or(cost, no_information)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::testing::{check_common_properties, random_image};
    use proptest::prelude::*;

    /// MI the plain way: a joint histogram with nearest-bin counting on exact bin positions.
    fn naive_mi(f: &[f32], m: &[f32], bins: usize) -> f64 {
        let norm = |x: &[f32]| {
            let (lo, hi) = x
                .iter()
                .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
            x.iter()
                .map(|&v| (((v - lo) / (hi - lo)) * (bins - 1) as f32).round() as usize)
                .collect::<Vec<_>>()
        };
        let (a, b) = (norm(f), norm(m));
        let mut joint = vec![0.0; bins * bins];
        for (&i, &j) in a.iter().zip(&b) {
            joint[i * bins + j] += 1.0 / f.len() as f64;
        }
        let pf: Vec<f64> = (0..bins)
            .map(|i| (0..bins).map(|j| joint[i * bins + j]).sum())
            .collect();
        let pm: Vec<f64> = (0..bins)
            .map(|j| (0..bins).map(|i| joint[i * bins + j]).sum())
            .collect();
        let mut mi = 0.0;
        for i in 0..bins {
            for j in 0..bins {
                let p = joint[i * bins + j];
                if p > 0.0 {
                    mi += p * (p / (pf[i] * pm[j])).ln();
                }
            }
        }
        mi
    }

    /// An image of `levels` distinct values, each an exact bin position for `bins` bins.
    fn levels_image(seed: u64, n: usize, levels: usize) -> Vec<f32> {
        let img = random_image(seed, n, 1);
        img.data
            .iter()
            .map(|v| ((v * 7.3).abs() as usize % levels) as f32)
            .collect()
    }

    #[test]
    fn linear_binning_on_bin_centres_matches_the_naive_definition() {
        // With values on exact bin positions, linear binning is plain counting.
        let bins = 13;
        let f = levels_image(1, 500, bins);
        let m = levels_image(2, 500, bins);
        let mi = MutualInformation {
            bins,
            binning: Binning::Linear,
            normalized: false,
        };
        let fixed = Image2::new(500, 1, f.clone()).unwrap();
        let got = -mi.prepare(&fixed, None).unwrap().cost(&m);
        let expected = naive_mi(&f, &m, bins);
        assert!((got - expected).abs() < 1e-9, "{got} vs {expected}");
    }

    #[test]
    fn degenerate_inputs_mean_no_information() {
        let f = random_image(3, 20, 20);
        for normalized in [false, true] {
            let mi = MutualInformation {
                normalized,
                ..Default::default()
            };
            let expected = if normalized { 1.0 } else { 0.0 };
            let p = mi.prepare(&f, None).unwrap();
            assert!((p.cost(&[5.0; 400]) - expected).abs() < 1e-12);
            let empty = Image2::filled(20, 20, false);
            assert_eq!(
                mi.prepare(&f, Some(&empty)).unwrap().cost(&f.data),
                expected
            );
        }
    }

    #[test]
    fn common_properties() {
        for binning in [Binning::Linear, Binning::Parzen] {
            for normalized in [false, true] {
                check_common_properties(&MutualInformation {
                    bins: 32,
                    binning,
                    normalized,
                });
            }
        }
    }

    proptest! {
        #[test]
        fn mi_is_invariant_under_a_monotone_remap(
            seed in 0u64..1000, power in 0.5f32..2.0, scale in 0.1f32..50.0, offset in -100f32..100.0,
        ) {
            // Five levels far apart in 64 bins; powers in [0.5, 2] keep every pair of remapped
            // levels more than 4 bins apart, the reach of the Parzen window.
            let f = levels_image(seed, 400, 5);
            let m = levels_image(seed + 1, 400, 5);
            let remapped: Vec<f32> = m.iter().map(|&v| scale * (1.0 + v).powf(power) + offset).collect();
            for binning in [Binning::Linear, Binning::Parzen] {
                let mi = MutualInformation { bins: 64, binning, normalized: false };
                let p = mi.prepare(&Image2::new(400, 1, f.clone()).unwrap(), None).unwrap();
                let (a, b) = (p.cost(&m), p.cost(&remapped));
                prop_assert!((a - b).abs() < 1e-9, "{:?}: {} vs {}", binning, a, b);
            }
        }
    }

    #[test]
    fn bins_are_capped_by_the_pixels_and_left_alone_where_the_cap_does_not_bind() {
        assert_eq!(bins_for_pixels(4096, 24 * 24), 96);
        assert_eq!(bins_for_pixels(64, 16 * 16), 64);
        assert_eq!(bins_for_pixels(64, 15 * 15), 60);
        assert_eq!(bins_for_pixels(8, 0), 4);
        // On a 24 x 24 image, 4096 bins score exactly as the 96 they are capped to.
        let f = Image2::new(24, 24, (0..576).map(|i| ((i * 37) % 101) as f32).collect()).unwrap();
        let m: Vec<f32> = f.data.iter().map(|v| (v * 0.5 + 3.0).sqrt()).collect();
        let asked = MutualInformation {
            bins: 4096,
            ..MutualInformation::default()
        };
        let capped = MutualInformation { bins: 96, ..asked };
        let a = asked.prepare(&f, None).unwrap().cost(&m);
        let b = capped.prepare(&f, None).unwrap().cost(&m);
        assert_eq!(a.to_bits(), b.to_bits(), "{a} vs {b}");
        assert!(a < -1.0, "a monotone remap shares much information: {a}");
    }
}
