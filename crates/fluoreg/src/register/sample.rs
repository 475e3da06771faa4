//! Costs on a sample of detector pixels: a fixed, stratified subset of each view's pixels
//! per pyramid level, whose rays alone are rendered.
//!
//! The sample is a mask: the cost is the measure's masked cost on the sampled pixels, so a
//! sample of every pixel is exactly the full cost. What each measure does with it:
//!
//! - pointwise measures (global NCC, MI, NMI, SSD) read a pixel alone: the sample is the
//!   pixels picked, and the cost is the measure over them (a Monte Carlo estimate of the full
//!   one, as in Wells et al.'s stochastic MI, Med. Image Anal. 1(1), 1996);
//! - gradient measures (gradient NCC, gradient difference) read the 3 x 3 Sobel support (and
//!   the blur's `3 sigma`): each picked pixel brings its support, and the measures' own mask
//!   erosion keeps exactly the pixels whose support was rendered;
//! - local measures (local NCC, multiscale NCC's windows, pattern intensity) read a window:
//!   each picked pixel brings its whole window (a patch), so the rendered pixels grow with the
//!   window's area and a sample saves little unless it is sparser than one pick per window.

use crate::metric::{Mask, MetricChoice};
use crate::render::RowSpan;
use crate::volume::Image2;

/// The pixels a measure reads around each pixel it scores (Chebyshev radius).
pub fn support_radius(metric: &MetricChoice) -> usize {
    use crate::metric::grad_ncc::gradient_support;
    match metric {
        MetricChoice::Ncc | MetricChoice::MutualInformation(_) | MetricChoice::Ssd => 0,
        MetricChoice::GradientNcc { sigma_px } => gradient_support(*sigma_px),
        MetricChoice::GradientDifference => 1,
        MetricChoice::LocalNcc { patch } => patch / 2,
        MetricChoice::MultiscaleNcc(m) => {
            m.scales.iter().filter_map(|(w, _)| *w).max().unwrap_or(1) / 2
        }
        MetricChoice::PatternIntensity(p) => p.radius,
    }
}

/// The pixels of one view that are traced and scored at one level: a sample of them
/// ([`PixelSample::stratified`]) or those of its mask ([`PixelSample::within_mask`]); the
/// one pixel-subset type of both, so that masked-out pixels are never traced.
#[derive(Clone, Debug, PartialEq)]
pub struct PixelSample {
    /// The pixels the measure scores: a sample's picks with their supports, within the
    /// view's mask; or the view's mask.
    pub mask: Mask,
    /// The picked pixels (before the support was added).
    pub picks: usize,
    /// Runs of rendered pixels, in row order: the scored pixels and the neighbours the
    /// measure reads around them.
    pub spans: Vec<RowSpan>,
}

/// SplitMix64 (Steele et al., OOPSLA 2014): a fixed hash of a cell index, so that the sample
/// is the same in every run and on every machine.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl PixelSample {
    /// About `rays` pixels of a `width x height` detector, stratified: the detector is cut
    /// into square cells of side `s = floor(sqrt(width height / rays))` and one pixel of each
    /// cell is picked at a fixed pseudo-random place (`s = 1`: every pixel). Each pick brings
    /// its `support`-pixel neighbourhood; pixels outside `mask` are never rendered.
    pub fn stratified(
        width: usize,
        height: usize,
        rays: usize,
        support: usize,
        mask: Option<&Mask>,
    ) -> Self {
        let area = width * height;
        let side = if rays >= area {
            1
        } else {
            ((area as f64 / rays.max(1) as f64).sqrt().floor() as usize).max(1)
        };
        let mut picked = vec![false; area];
        let mut picks = 0;
        for cy in (0..height).step_by(side) {
            for cx in (0..width).step_by(side) {
                let (cw, ch) = (side.min(width - cx), side.min(height - cy));
                let h = splitmix64(((cy / side) * width.div_ceil(side) + cx / side) as u64);
                let (dx, dy) = ((h % cw as u64) as usize, ((h >> 32) % ch as u64) as usize);
                picked[(cy + dy) * width + cx + dx] = true;
                picks += 1;
            }
        }
        let rendered = dilate(&picked, width, height, support);
        let data: Vec<bool> = match mask {
            Some(m) => rendered
                .iter()
                .zip(&m.data)
                .map(|(a, b)| *a && *b)
                .collect(),
            None => rendered,
        };
        let spans = row_spans(&data, width);
        Self {
            mask: Image2 {
                width,
                height,
                data,
            },
            picks,
            spans,
        }
    }

    /// Every pixel of `mask` scored, and traced with the pixels within `support` of it that
    /// the measure reads (so that the cost is exactly the cost on a full DRR); the rest of
    /// the detector is never traced.
    pub fn within_mask(mask: &Mask, support: usize) -> Self {
        let traced = dilate(&mask.data, mask.width, mask.height, support);
        Self {
            mask: mask.clone(),
            picks: mask.data.iter().filter(|&&m| m).count(),
            spans: row_spans(&traced, mask.width),
        }
    }

    /// One sample per view, each of about `rays` picks with `metric`'s support, within the
    /// view's mask.
    pub fn for_views(views: &[super::View], rays: usize, metric: &MetricChoice) -> Vec<Self> {
        let support = support_radius(metric);
        views
            .iter()
            .map(|v| {
                let (w, h) = (v.camera.width(), v.camera.height());
                Self::stratified(w, h, rays, support, v.mask.as_ref())
            })
            .collect()
    }

    /// Pixels rendered per DRR.
    pub fn rendered(&self) -> usize {
        self.spans.iter().map(|s| s.len).sum()
    }
}

/// Every pixel within Chebyshev distance `r` of a `true` one.
fn dilate(set: &[bool], width: usize, height: usize, r: usize) -> Vec<bool> {
    if r == 0 {
        return set.to_vec();
    }
    let rows: Vec<bool> = (0..set.len())
        .map(|n| {
            let (x, y) = (n % width, n / width);
            (x.saturating_sub(r)..=(x + r).min(width - 1)).any(|u| set[y * width + u])
        })
        .collect();
    (0..set.len())
        .map(|n| {
            let (x, y) = (n % width, n / width);
            (y.saturating_sub(r)..=(y + r).min(height - 1)).any(|v| rows[v * width + x])
        })
        .collect()
}

/// The runs of `true` pixels, row by row.
pub(crate) fn row_spans(set: &[bool], width: usize) -> Vec<RowSpan> {
    let mut spans = Vec::new();
    for (v, row) in set.chunks(width).enumerate() {
        let mut u = 0;
        while u < width {
            if row[u] {
                let start = u;
                while u < width && row[u] {
                    u += 1;
                }
                spans.push(RowSpan {
                    row: v,
                    first_column: start,
                    len: u - start,
                });
            } else {
                u += 1;
            }
        }
    }
    spans
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sample_is_stratified_fixed_and_every_pixel_when_asked_for_as_many() {
        let s = PixelSample::stratified(100, 60, 600, 0, None);
        // Cells of floor(sqrt(10)) = 3 pixels: 34 x 20 cells, one pick each.
        assert_eq!(s.picks, 34 * 20);
        assert_eq!(s.rendered(), s.picks);
        assert_eq!(s, PixelSample::stratified(100, 60, 600, 0, None));
        // One pick in every 3 x 3 cell.
        for cy in (0..60).step_by(3) {
            for cx in (0..100).step_by(3) {
                let n = (cy..(cy + 3).min(60))
                    .flat_map(|y| (cx..(cx + 3).min(100)).map(move |x| (x, y)))
                    .filter(|&(x, y)| s.mask.data[y * 100 + x])
                    .count();
                assert_eq!(n, 1, "cell ({cx}, {cy})");
            }
        }
        let all = PixelSample::stratified(100, 60, 6000, 2, None);
        assert!(all.mask.data.iter().all(|&b| b));
        assert_eq!(
            all.spans,
            (0..60)
                .map(|row| RowSpan {
                    row,
                    first_column: 0,
                    len: 100
                })
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn each_pick_brings_its_support_and_the_view_mask_is_kept() {
        let s = PixelSample::stratified(40, 40, 16, 1, None);
        // Cells of 10 pixels: 16 picks, each with its 3 x 3 block (clipped at the border).
        assert_eq!(s.picks, 16);
        assert!(s.rendered() <= 16 * 9 && s.rendered() >= 16 * 4);
        let mut half = Image2::filled(40, 40, true);
        for v in half.data[..800].iter_mut() {
            *v = false;
        }
        let masked = PixelSample::stratified(40, 40, 1600, 0, Some(&half));
        assert_eq!(masked.mask, half);
        assert_eq!(masked.spans.len(), 20);
    }

    #[test]
    fn support_radii_follow_the_measures() {
        let parse = |t: &str| support_radius(&t.parse::<MetricChoice>().unwrap());
        assert_eq!(parse("ncc"), 0);
        assert_eq!(parse("mi"), 0);
        assert_eq!(parse("grad-ncc"), 1);
        assert_eq!(parse("grad-ncc:1"), 4);
        assert_eq!(parse("local-ncc:11"), 5);
        assert_eq!(parse("pattern-intensity:3"), 3);
    }
}
