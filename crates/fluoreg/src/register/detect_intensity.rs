//! Which [`IntensityModel`] an image that states none follows (docs/intensity.md).
//!
//! **Polarity**, the one cue that holds at an unknown pose: the image and a DRR at a reference
//! pose (the case's start, or the CT centred at the isocentre for a search), both reduced to
//! at most [`CUE_PX`] pixels a side (a coarse comparison that a patient turned about the
//! table does not upset), on the image's anatomy (without the collimated borders, burned-in
//! marks and clipped pixels it shows), are correlated (Pearson) as they are and after the
//! `raw` model's log, each at the best of the DRR's shifts by up to [`CUE_SHIFT`] of the image
//! (a start centimetres off can put a thin CT's projection beside the image's). Detector
//! counts are dark where the DRR is bright: their log correlates better by at least
//! [`POLARITY_MARGIN`]. Then `raw`, otherwise `processed`.
//!
//! Why not `line-integral` for an image that is bright where the DRR is bright: before the
//! pose is known, nothing in the image tells a line integral from a processed radiograph.
//! Measured on the phantom and both CTs (BENCHMARKS.md "Intensity detection"), the noise, the
//! fine detail against the DRR's and the histogram's departure from the DRR's overlap fully
//! between the two kinds (a simulated processed radiograph of the phantom scores as a DRR on
//! all three). And the two mistakes do not cost alike: a processed radiograph taken for a line
//! integral keeps its borders, markers and clipped pixels and fails the residual test at every
//! pose (the 3/12 successes, 24/24 verdicts `failed`), whereas a line integral taken
//! for `processed` registers as accurately on the same pixels (0.05 against 0.06 mm on the
//! phantom, 0.08 against 0.06 mm on the chest CT) with the radiograph's verdict. At the found
//! pose the difference shows: the assessment's residual (after histogram matching) is near the
//! image's noise for a line integral, 10 to 30 times it for a radiograph, and `register`
//! reports it.

use nalgebra::Isometry3;

use super::intensity::IntensityModel;
use super::View;
use crate::error::Result;
use crate::geometry::Camera;
use crate::pyramid::{downsample_image, downsample_mask};
use crate::render::{render, DrrValue, RendererChoice};
use crate::volume::{Image2, Volume};

/// The polarity cue's images are at most this many pixels a side.
pub const CUE_PX: usize = 64;

/// The polarity cue searches shifts of the DRR of up to this fraction of the image's size.
pub const CUE_SHIFT: f64 = 0.25;

/// The log's correlation must exceed the image's by this much for `raw`.
pub const POLARITY_MARGIN: f64 = 0.1;

/// What [`detect_intensity_model`] measured on one view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntensityCues {
    /// Correlation of the image with the DRR at the reference pose (both at most 64 px a side),
    /// at the DRR's shift (up to a quarter of the image) where its magnitude is largest.
    pub correlation: f64,
    /// The same for the image's log (as the `raw` model takes it), at the same shift.
    pub log_correlation: f64,
}

/// A detected model and why.
#[derive(Clone, Debug, PartialEq)]
pub struct IntensityDetection {
    /// The model the cues choose.
    pub model: IntensityModel,
    /// The cues.
    pub cues: IntensityCues,
    /// The choice in words, with the cues' values.
    pub reason: String,
}

/// Pearson correlation of `a` and `b` over the pixels `used` (0 where either is flat).
fn correlation(a: &[f32], b: &[f32], used: &dyn Fn(usize) -> bool) -> f64 {
    let (mut n, mut sa, mut sb) = (0.0f64, 0.0f64, 0.0f64);
    for i in (0..a.len()).filter(|&i| used(i)) {
        n += 1.0;
        sa += f64::from(a[i]);
        sb += f64::from(b[i]);
    }
    if n < 2.0 {
        return 0.0;
    }
    let (ma, mb) = (sa / n, sb / n);
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for i in (0..a.len()).filter(|&i| used(i)) {
        let (x, y) = (f64::from(a[i]) - ma, f64::from(b[i]) - mb);
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa <= 0.0 || bb <= 0.0 {
        return 0.0;
    }
    ab / (aa * bb).sqrt()
}

/// The correlations of `image` and of `log` (the image's log) with `drr` at the shift of the
/// DRR (up to [`CUE_SHIFT`] of the image's size along each axis) where the image's correlation
/// is largest in magnitude, whatever its sign: the best alignment, found alike for both
/// polarities, so that a start a few centimetres off, which can leave a thin CT's projection
/// beside the image's, does not decide the polarity. Over the pixels `used` that the shifted
/// DRR covers (at least half of them).
fn aligned_correlations(
    image: &Image2<f32>,
    log: &Image2<f32>,
    drr: &Image2<f32>,
    used: &Image2<bool>,
) -> (f64, f64) {
    let (w, h) = (image.width as i64, image.height as i64);
    let reach = |n: i64| (CUE_SHIFT * n as f64).round() as i64;
    let total = used.data.iter().filter(|&&u| u).count();
    let mut best = (0.0f64, 0.0f64);
    for dv in -reach(h)..=reach(h) {
        for du in -reach(w)..=reach(w) {
            let (mut pi, mut pl, mut pd) = (Vec::new(), Vec::new(), Vec::new());
            for v in (0..h).filter(|v| (0..h).contains(&(v - dv))) {
                for u in (0..w).filter(|u| (0..w).contains(&(u - du))) {
                    let i = (v * w + u) as usize;
                    if used.data[i] {
                        pi.push(image.data[i]);
                        pl.push(log.data[i]);
                        pd.push(drr.data[((v - dv) * w + u - du) as usize]);
                    }
                }
            }
            if 2 * pi.len() < total || pi.len() < 16 {
                continue;
            }
            let c = correlation(&pi, &pd, &|_| true);
            if c.abs() > best.0.abs() {
                best = (c, correlation(&pl, &pd, &|_| true));
            }
        }
    }
    best
}

/// The model the cues choose, and why (the rule of the module documentation).
pub fn choose_intensity_model(cues: IntensityCues) -> IntensityDetection {
    let measured = format!(
        "its correlation with a DRR at the reference pose {:+.2}, of its log {:+.2}",
        cues.correlation, cues.log_correlation
    );
    let (model, why) = if cues.log_correlation > cues.correlation + POLARITY_MARGIN {
        (
            IntensityModel::Raw,
            "dark where the DRR is bright: detector counts",
        )
    } else {
        (
            IntensityModel::Processed,
            "bright where the DRR is bright: a radiograph or a line integral, registered alike \
             as `processed` (set intensity = \"line-integral\" for the residual test of a DRR)",
        )
    };
    IntensityDetection {
        model,
        cues,
        reason: format!("detected from the image ({measured}): {why}"),
    }
}

/// Detect the intensity model of `view`, whose file states none, against a DRR of `volume`
/// (attenuation, 1/mm) at `world_from_ct` (the reference pose). One DRR of at most
/// 64 pixels a side.
pub fn detect_intensity_model(
    volume: &Volume<f32>,
    view: &View,
    world_from_ct: &Isometry3<f64>,
) -> Result<IntensityDetection> {
    let anatomy = IntensityModel::Processed
        .registration_mask(&view.image, view.mask.as_ref())
        .unwrap_or_else(|| view.image.map(|_| true));
    let (mut camera, mut image, mut mask): (Camera, Image2<f32>, Image2<bool>) =
        (view.camera.clone(), view.image.clone(), anatomy);
    while camera.width().max(camera.height()) > CUE_PX && camera.width().min(camera.height()) >= 4 {
        camera = camera.downsampled()?;
        image = downsample_image(&image);
        mask = downsample_mask(&mask);
    }
    let renderer = RendererChoice::Trilinear.build(volume, Some(2.0))?;
    let drr = render(
        renderer.as_ref(),
        &camera,
        world_from_ct,
        DrrValue::LineIntegral,
    );
    let log = IntensityModel::Raw.registration_target(&image, Some(&mask));
    let (correlation, log_correlation) = aligned_correlations(&image, &log, &drr, &mask);
    Ok(choose_intensity_model(IntensityCues {
        correlation,
        log_correlation,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_polarity_chooses_raw_and_nothing_else_does() {
        let cues = |correlation, log_correlation| IntensityCues {
            correlation,
            log_correlation,
        };
        assert_eq!(
            choose_intensity_model(cues(-0.9, 0.9)).model,
            IntensityModel::Raw
        );
        assert_eq!(
            choose_intensity_model(cues(0.9, -0.9)).model,
            IntensityModel::Processed
        );
        // Within the margin: not inverted enough to take the log.
        assert_eq!(
            choose_intensity_model(cues(0.0, 0.05)).model,
            IntensityModel::Processed
        );
        assert!(choose_intensity_model(cues(-0.9, 0.9))
            .reason
            .contains("-0.90, of its log +0.90"));
    }
}
