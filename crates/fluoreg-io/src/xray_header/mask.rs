//! The mask of a header's outlines and of what the image's pixels show.

use fluoreg::Shutter;

use super::XrayHeader;
use crate::IoError;

impl XrayHeader {
    /// The shutters and the collimator together (a pixel is visible inside all of them).
    pub fn outlines(&self) -> Vec<Shutter> {
        self.shutters
            .iter()
            .chain(&self.collimator)
            .cloned()
            .collect()
    }

    /// The pixels of `image` (this file's) to register: inside every shutter and collimator
    /// outline (an outline past the image is clipped, with a warning), and, with `find`,
    /// without the collimated borders and burned-in markers found in the pixels
    /// ([`fluoreg::find_exclusions`]). An outline that leaves nothing is an error.
    pub fn mask(&self, image: &fluoreg::Image2<f32>, find: bool) -> Result<HeaderMask, IoError> {
        let (w, h) = (image.width, image.height);
        let outlines = self.outlines();
        let warnings = outlines
            .iter()
            .filter(|o| o.exceeds(w, h))
            .map(|o| format!("{o:?} reaches outside the {w} x {h} image: clipped to it"))
            .collect();
        let mut mask = fluoreg::shutter_mask(&outlines, w, h)
            .map_err(|e| IoError::format(&self.path, e.to_string()))?;
        let outside_shutters = mask.data.iter().filter(|v| !**v).count();
        let mut warnings: Vec<String> = warnings;
        let visible = 1.0 - outside_shutters as f64 / (w * h) as f64;
        if visible < 0.25 {
            warnings.push(format!(
                "the shutters and the collimator leave only {:.1} % of the image visible \
                 (check them; a mask of your own overrides them)",
                100.0 * visible
            ));
        }
        let exclusions = find.then(|| fluoreg::find_exclusions(image));
        if let Some(e) = &exclusions {
            for (m, keep) in mask.data.iter_mut().zip(&e.mask.data) {
                *m &= *keep;
            }
        }
        if !mask.data.iter().any(|v| *v) {
            return Err(IoError::format(
                &self.path,
                "mask: the shutters, borders and markers leave no pixel to register",
            ));
        }
        Ok(HeaderMask {
            mask,
            outside_shutters,
            exclusions,
            warnings,
        })
    }
}

/// What [`XrayHeader::mask`] masks, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct HeaderMask {
    /// `true` where a pixel is used.
    pub mask: fluoreg::Image2<bool>,
    /// Pixels outside the shutters and the collimator.
    pub outside_shutters: usize,
    /// The borders and markers found in the pixels, when looked for.
    pub exclusions: Option<fluoreg::Exclusions>,
    /// Outlines clipped to the image.
    pub warnings: Vec<String>,
}

impl HeaderMask {
    /// Pixels masked in all.
    pub fn masked(&self) -> usize {
        self.mask.data.iter().filter(|v| !**v).count()
    }
}
