//! The simulator's image stages after the primary beam: scatter, detection, the log, the
//! vendor's processing, collimation and the marker (see the module above for the models).

use rand::Rng;

use super::DisplayLut;
use crate::metric::Mask;
use crate::pyramid::blur_image;
use crate::viz::sorted_quantile;
use crate::volume::Image2;

/// Pixels whose primary is below this fraction of the open beam show the patient (for the
/// scatter-to-primary ratio).
const PATIENT_PRIMARY: f32 = 0.95;

/// `P + S` with `S = k (G_sigma * P)`, `k` such that `sum S / sum P = spr` over the patient's
/// pixels (exposed, primary below 95 % of the open beam; all exposed pixels when none is
/// attenuated).
pub(super) fn add_scatter(primary: &Image2<f32>, spr: f64, sigma_px: f64) -> Image2<f32> {
    if spr == 0.0 {
        return primary.clone();
    }
    let spread = blur_image(primary, sigma_px.max(0.5));
    let patient = |p: f32| p > 0.0 && p < PATIENT_PRIMARY;
    let any_patient = primary.data.iter().any(|&p| patient(p));
    let (mut sp, mut ss) = (0.0f64, 0.0f64);
    for (&p, &s) in primary.data.iter().zip(&spread.data) {
        if patient(p) || (!any_patient && p > 0.0) {
            sp += p as f64;
            ss += s as f64;
        }
    }
    let k = if ss > 0.0 { spr * sp / ss } else { 0.0 };
    primary.zip_map(&spread, |p, s| p + (k * s as f64) as f32)
}

/// The collimated field and what of it shows the patient.
pub(super) struct Field {
    /// `true` inside the collimation.
    pub collimated: Mask,
    /// `true` inside the collimation and off the marker.
    pub patient: Mask,
}

/// A border of `collimation` of each side outside the field; with `marker`, an "L" of two
/// bars (each 1/12 of the field's height long, 1/48 wide) near the field's top-left corner.
pub(super) fn field_mask(width: usize, height: usize, collimation: f64, marker: bool) -> Field {
    let (bx, by) = (
        (collimation * width as f64).round() as usize,
        (collimation * height as f64).round() as usize,
    );
    let inside = |x: usize, y: usize| x >= bx && x + bx < width && y >= by && y + by < height;
    let collimated = Image2 {
        width,
        height,
        data: (0..width * height)
            .map(|n| inside(n % width, n / width))
            .collect(),
    };
    let mut patient = collimated.clone();
    if marker {
        let len = (height.saturating_sub(2 * by) / 12).max(2);
        let bar = (len / 4).max(1);
        let (x0, y0) = (bx + len / 2, by + len / 2);
        for y in y0..(y0 + len).min(height) {
            for x in x0..(x0 + len).min(width) {
                let on_l = x < x0 + bar || y + bar >= y0 + len;
                if on_l && inside(x, y) {
                    patient.data[y * width + x] = false;
                }
            }
        }
    }
    Field {
        collimated,
        patient,
    }
}

/// Detector counts: `N ~ Poisson(n0 total)` inside the collimation (0 outside: the blades
/// stop the beam), then a Gaussian blur of `blur_sigma_px`.
pub(super) fn detect(
    total: &Image2<f32>,
    collimated: &Mask,
    n0: f64,
    blur_sigma_px: f64,
    rng: &mut impl Rng,
) -> Image2<f32> {
    let counts = total.zip_map(collimated, |t, inside| {
        match (inside, rand_distr::Poisson::new(n0 * t as f64)) {
            (true, Ok(p)) => rng.sample(p) as f32,
            _ => 0.0,
        }
    });
    if blur_sigma_px > 0.0 {
        // The blades' shadow is sharp: the blur acts within the field only.
        blur_image(&counts, blur_sigma_px).zip_map(
            collimated,
            |v, inside| {
                if inside {
                    v
                } else {
                    0.0
                }
            },
        )
    } else {
        counts
    }
}

/// The log transform `ln(n0 / max(N, 0.5))`: the line integral the counts imply.
pub(super) fn log_image(counts: &Image2<f32>, n0: f64) -> Image2<f32> {
    counts.map(|n| (n0 / (n as f64).max(0.5)).ln() as f32)
}

/// A Gaussian blur of `image` within `mask` (normalised convolution `G * (x m) / G * m`): the
/// vendor's processing, like the scatter, knows only the exposed field.
fn blur_within(image: &Image2<f32>, mask: &Mask, sigma_px: f64) -> Image2<f32> {
    let masked = image.zip_map(mask, |v, m| if m { v } else { 0.0 });
    let weight = mask.map(|m| f32::from(u8::from(m)));
    let (num, den) = (blur_image(&masked, sigma_px), blur_image(&weight, sigma_px));
    let ratio = num.zip_map(&den, |n, d| if d > 1e-6 { n / d } else { f32::NAN });
    ratio.zip_map(image, |r, v| if r.is_nan() { v } else { r })
}

/// The display image: unsharp masking, the LUT over the field's 1st..99th percentiles, 16-bit
/// values `0..=65534`; the collimated border and the marker at 65535 (white, saturated).
pub(super) fn display(
    log: &Image2<f32>,
    field: &Field,
    strength: f64,
    sigma_px: f64,
    lut: DisplayLut,
) -> Image2<f32> {
    let smooth = blur_within(log, &field.collimated, sigma_px.max(0.5));
    let sharpened = log.zip_map(&smooth, |x, s| x + (strength * (x - s) as f64) as f32);
    let mut inside: Vec<f32> = sharpened
        .data
        .iter()
        .zip(&field.collimated.data)
        .filter(|(_, &c)| c)
        .map(|(&v, _)| v)
        .collect();
    inside.sort_by(f32::total_cmp);
    let (lo, hi) = (
        sorted_quantile(&inside, 0.01),
        sorted_quantile(&inside, 0.99),
    );
    let span = (hi - lo).max(f32::MIN_POSITIVE) as f64;
    let sig = |t: f64| 1.0 / (1.0 + (-8.0 * (t - 0.5)).exp());
    let tone = |x: f32| -> f64 {
        let t = ((x - lo) as f64 / span).clamp(0.0, 1.0);
        match lut {
            DisplayLut::Linear => t,
            DisplayLut::Sigmoid => (sig(t) - sig(0.0)) / (sig(1.0) - sig(0.0)),
            DisplayLut::Gamma => t.sqrt(),
        }
    };
    sharpened.zip_map(&field.patient, |x, shows| {
        if shows {
            (tone(x) * 65534.0).round() as f32
        } else {
            65535.0
        }
    })
}
