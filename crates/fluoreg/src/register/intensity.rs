//! What a view's pixel values are, and how each kind becomes a registration target.

use crate::metric::Mask;
use crate::volume::Image2;
use crate::xray_mask::find_exclusions;

crate::closed_choice! {
    /// What a target image's values are (a closed choice, per view).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum IntensityModel as "intensity model" {
        /// Line integrals of attenuation, or any increasing affine map of them: a DRR, a
        /// flat-field corrected log image. Used as it is. The default.
        #[default]
        LineIntegral = "line-integral",
        /// Detector counts (linear in the transmitted intensity, bone dark): converted by the
        /// log `ln(flat / max(I, flat 1e-6))` with the flat field estimated as the 99.9th
        /// percentile of the used pixels (the open beam where the image shows some; elsewhere
        /// it shifts the log by a constant, which the correlation measures ignore).
        Raw = "raw",
        /// A display-ready radiograph (bone bright, the log, unsharp masking and a tone curve
        /// already applied): used as it is, but without the pixels that carry no anatomy:
        /// its collimated borders and burned-in marks as its pixels show them
        /// (`fluoreg::xray_mask::find_exclusions`) and its clipped pixels (those at the
        /// image's lowest or highest value among the used pixels, when at least 0.5 % of them
        /// share it: the tone curve's clipping).
        Processed = "processed",
    }
}

/// The flat field's percentile among the used pixels.
const FLAT_PERCENTILE: f64 = 0.999;

/// A processed image's extreme value is clipping when at least this fraction of the used
/// pixels share it.
const CLIPPED_FRACTION: f64 = 0.005;

/// `mask` without the pixels clipped at the used pixels' lowest or highest value (see
/// [`IntensityModel::Processed`]); `None` when nothing is clipped and there was no mask.
fn without_clipped(image: &Image2<f32>, mask: Option<&Mask>) -> Option<Mask> {
    let used = |n: usize| mask.is_none_or(|m| m.data[n]);
    let (mut lo, mut hi, mut count) = (f32::INFINITY, f32::NEG_INFINITY, 0usize);
    for (n, &v) in image.data.iter().enumerate() {
        if used(n) {
            lo = lo.min(v);
            hi = hi.max(v);
            count += 1;
        }
    }
    let share = |level: f32| {
        (0..image.data.len())
            .filter(|&n| used(n) && image.data[n] == level)
            .count()
    };
    let least = (CLIPPED_FRACTION * count as f64).max(1.0) as usize;
    let clipped: Vec<f32> = [lo, hi]
        .into_iter()
        .filter(|&l| l.is_finite() && lo < hi && share(l) >= least)
        .collect();
    if clipped.is_empty() {
        return mask.cloned();
    }
    let mut n = 0;
    Some(image.map(|v| {
        n += 1;
        used(n - 1) && !clipped.contains(&v)
    }))
}

impl IntensityModel {
    /// DICOM's PixelIntensityRelationship (0028,1040) and its sign (0028,1041) for images of
    /// this model: line integrals `LOG` -1, detector counts `LIN` +1, a display image `DISP`
    /// -1 (bone white: higher values where less of the beam arrives).
    pub fn dicom_pixel_intensity_relationship(self) -> (&'static str, i16) {
        match self {
            IntensityModel::LineIntegral => ("LOG", -1),
            IntensityModel::Raw => ("LIN", 1),
            IntensityModel::Processed => ("DISP", -1),
        }
    }

    /// The pixels of `image` to use: `mask`; for a processed image also without what its
    /// pixels show to carry no anatomy: collimated borders and burned-in marks
    /// ([`find_exclusions`]) and the tone curve's clipped pixels.
    pub fn registration_mask(self, image: &Image2<f32>, mask: Option<&Mask>) -> Option<Mask> {
        match self {
            IntensityModel::Processed => {
                let found = find_exclusions(image).mask;
                let both = match mask {
                    Some(m) => m.zip_map(&found, |a, b| a && b),
                    None => found,
                };
                without_clipped(image, Some(&both))
            }
            IntensityModel::LineIntegral | IntensityModel::Raw => mask.cloned(),
        }
    }

    /// The image the measures compare DRRs with: `image` itself except for `raw`, whose log
    /// is taken (pixels outside `mask` are converted too but do not set the flat field).
    pub fn registration_target(self, image: &Image2<f32>, mask: Option<&Mask>) -> Image2<f32> {
        match self {
            IntensityModel::LineIntegral | IntensityModel::Processed => image.clone(),
            IntensityModel::Raw => {
                let mut used: Vec<f32> = image
                    .data
                    .iter()
                    .enumerate()
                    .filter(|(n, v)| mask.is_none_or(|m| m.data[*n]) && v.is_finite())
                    .map(|(_, &v)| v)
                    .collect();
                used.sort_by(f32::total_cmp);
                let flat = crate::viz::sorted_quantile(&used, FLAT_PERCENTILE);
                let flat = if flat > 0.0 { flat as f64 } else { 1.0 };
                let floor = flat * 1e-6;
                image.map(|i| (flat / (i as f64).max(floor)).ln() as f32)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_counts_become_line_integrals_up_to_a_constant() {
        // Counts of 1000 exp(-L): the log recovers L exactly when the open beam is in view.
        let l = [0.0f32, 0.5, 1.0, 2.0, 3.0];
        let counts: Vec<f32> = l.iter().map(|&v| 1000.0 * (-v).exp()).collect();
        let image = Image2::new(5, 1, counts).unwrap();
        let back = IntensityModel::Raw.registration_target(&image, None);
        for (a, b) in back.data.iter().zip(l) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        // Zero counts stay finite.
        let zero = Image2::new(2, 1, vec![0.0f32, 10.0]).unwrap();
        let z = IntensityModel::Raw.registration_target(&zero, None);
        assert!(z.data.iter().all(|v| v.is_finite()) && z.data[0] > z.data[1]);
        // The other models leave the image alone.
        assert_eq!(
            IntensityModel::Processed
                .registration_target(&image, None)
                .data,
            image.data
        );
        // A processed image loses its clipped pixels (a plateau of 80 at 65534 and one of
        // 100 at 0, each more than 0.5 % of the image and too large to be a marker) and keeps
        // the rest.
        let (w, h) = (60, 60);
        let mut data: Vec<f32> = (0..w * h)
            .map(|n| 1000.0 + (n % w) as f32 * 300.0 + (n / w) as f32 * 200.0)
            .collect();
        let plateau =
            |x0: usize, y0: usize, n: usize| (0..n).map(move |k| (y0 + k / 10) * w + x0 + k % 10);
        for n in plateau(5, 5, 80) {
            data[n] = 65534.0;
        }
        for n in plateau(40, 40, 100) {
            data[n] = 0.0;
        }
        let processed = Image2::new(w, h, data).unwrap();
        let m = IntensityModel::Processed
            .registration_mask(&processed, None)
            .unwrap();
        let clipped: Vec<usize> = plateau(5, 5, 80).chain(plateau(40, 40, 100)).collect();
        assert!(clipped.iter().all(|&n| !m.data[n]));
        let kept = m.data.iter().filter(|&&v| v).count();
        assert_eq!(kept, w * h - clipped.len(), "nothing else is masked");
        // A white collimated border of 4 px is masked too, with its margin, mask or not.
        let mut bordered = processed.clone();
        for n in 0..w * h {
            let (x, y) = (n % w, n / w);
            if x < 4 || y < 4 || x >= w - 4 || y >= h - 4 {
                bordered.data[n] = 65535.0;
            }
        }
        let all = Image2::filled(w, h, true);
        let m = IntensityModel::Processed
            .registration_mask(&bordered, Some(&all))
            .unwrap();
        assert!((0..w * h).all(|n| !m.data[n] || (6..w - 6).contains(&(n % w))));
        assert!(m.data[30 * w + 30]);
        assert_eq!(
            IntensityModel::Raw.registration_mask(&processed, None),
            None
        );
        assert_eq!("raw".parse::<IntensityModel>(), Ok(IntensityModel::Raw));
    }
}
