//! What a DICOM X-ray's header says about its geometry and its shutters (XA, RF, DX, CR):
//! each attribute found, missing or implausible, and the [`Positioner`](fluoreg::Positioner)
//! of one frame with the user's values for what the file lacks.
//!
//! Read: DistanceSourceToDetector (0018,1110), DistanceSourceToPatient (0018,1111),
//! EstimatedRadiographicMagnificationFactor (0018,1114), PositionerPrimaryAngle (0018,1510) and
//! PositionerSecondaryAngle (0018,1511) with their per-frame increments (0018,1520/1521) or an
//! enhanced file's per-frame PositionerPositionSequence (0018,9405), ImagerPixelSpacing
//! (0018,1164), PixelSpacing (0028,0030), PatientOrientation (0020,0020), PatientPosition
//! (0018,5100), ViewPosition (0018,5101), the shutters (0018,1600-1620) and the collimator
//! (0018,1700-1720). Where the angles are missing, a radiograph's ViewPosition stands in: PA is
//! 0 / 0, AP 180 / 0, LL +90 / 0, RL -90 / 0 (the detector's side; see `fluoreg::Positioner`).
//!
//! `mod.rs`: the header's values and their reading; `attributes.rs`: one attribute at a time
//! (numbers, spacings, per-frame angles, shutter outlines); `positioner.rs`: the positioner of
//! a frame; `mask.rs`: the mask of its outlines and of what the pixels show.

mod attributes;
mod mask;
mod positioner;
#[cfg(test)]
mod tests;

pub use mask::HeaderMask;

use std::path::{Path, PathBuf};

use dicom_dictionary_std::tags;
use dicom_object::InMemDicomObject;
use fluoreg::PatientOrientation;
use fluoreg::Shutter;

use crate::dicom::{int, open_checked, text};
use crate::IoError;
use attributes::{frame_angles, number_in, outlines, spacing};

/// One header value: found (and plausible), missing, or present but implausible (why).
#[derive(Clone, Debug, PartialEq)]
pub enum Found<T> {
    /// Present and plausible.
    Value(T),
    /// Absent or empty.
    Missing,
    /// Present but unusable: what was written and what was expected.
    Implausible(String),
}

impl<T: Clone> Found<T> {
    /// The value, if found.
    pub fn value(&self) -> Option<T> {
        match self {
            Found::Value(v) => Some(v.clone()),
            _ => None,
        }
    }
}

/// The geometry and shutter attributes of one DICOM X-ray file.
#[derive(Clone, Debug, PartialEq)]
pub struct XrayHeader {
    /// The file.
    pub path: PathBuf,
    /// Modality (CR, DX, XA, RF, ...).
    pub modality: String,
    /// Columns, rows, frames.
    pub columns: usize,
    /// Rows.
    pub rows: usize,
    /// NumberOfFrames (1 when absent).
    pub frames: u32,
    /// FrameTime (0018,1063): the time between a cine's frames, ms.
    pub frame_time_ms: Found<f64>,
    /// DistanceSourceToDetector (0018,1110), mm.
    pub source_to_detector_mm: Found<f64>,
    /// DistanceSourceToPatient (0018,1111), mm.
    pub source_to_patient_mm: Found<f64>,
    /// EstimatedRadiographicMagnificationFactor (0018,1114): SID / SOD.
    pub magnification: Found<f64>,
    /// PositionerPrimaryAngle (0018,1510) of each frame, degrees (LAO positive).
    pub primary_deg: Found<Vec<f64>>,
    /// PositionerSecondaryAngle (0018,1511) of each frame, degrees (cranial positive).
    pub secondary_deg: Found<Vec<f64>>,
    /// ImagerPixelSpacing (0018,1164) `[between columns, between rows]`, mm.
    pub imager_pixel_spacing_mm: Found<[f64; 2]>,
    /// PixelSpacing (0028,0030) `[between columns, between rows]`, mm.
    pub pixel_spacing_mm: Found<[f64; 2]>,
    /// PatientOrientation (0020,0020).
    pub patient_orientation: Found<PatientOrientation>,
    /// PatientPosition (0018,5100), e.g. HFS (informative: the angles are patient-based).
    pub patient_position: Option<String>,
    /// ViewPosition (0018,5101), e.g. PA.
    pub view_position: Option<String>,
    /// The display shutters (0018,1600-1620).
    pub shutters: Vec<Shutter>,
    /// The collimator (0018,1700-1720).
    pub collimator: Vec<Shutter>,
    /// Attributes present but unreadable (a shutter without its edges, ...).
    pub problems: Vec<String>,
    /// Whether a Modality LUT Sequence (0028,3000) is present (it is not applied).
    pub modality_lut_sequence: bool,
    /// Whether a VOI LUT Sequence (0028,3010) or a window is present (neither is applied).
    pub voi_lut: bool,
    /// PresentationIntentType (0008,0068): FOR PRESENTATION or FOR PROCESSING.
    pub presentation_intent: Option<String>,
    /// PixelIntensityRelationship (0028,1040): LIN, LOG or DISP.
    pub pixel_intensity_relationship: Option<String>,
    /// PixelIntensityRelationshipSign (0028,1041): +1 when lower values mean less X-ray
    /// intensity, -1 when they mean more.
    pub pixel_intensity_sign: Option<i32>,
    /// PhotometricInterpretation (0028,0004) is MONOCHROME1 (the reader inverts its pixels).
    pub monochrome1: bool,
}

/// A user's values for the geometry, each replacing the file's (or standing in for it).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GeometryOverrides {
    /// DistanceSourceToPatient, mm.
    pub source_to_patient_mm: Option<f64>,
    /// DistanceSourceToDetector, mm.
    pub source_to_detector_mm: Option<f64>,
    /// PositionerPrimaryAngle, degrees (LAO positive).
    pub primary_deg: Option<f64>,
    /// PositionerSecondaryAngle, degrees (cranial positive).
    pub secondary_deg: Option<f64>,
    /// Pixel spacing at the detector `[between columns, between rows]`, mm.
    pub pixel_spacing_mm: Option<[f64; 2]>,
    /// The image's row and column directions.
    pub patient_orientation: Option<PatientOrientation>,
}

/// The header's shutters and collimator outlines; what cannot be read goes to `problems`.
fn shutters_and_collimator(
    obj: &InMemDicomObject,
    problems: &mut Vec<String>,
) -> (Vec<Shutter>, Vec<Shutter>) {
    let shutters = outlines(
        obj,
        tags::SHUTTER_SHAPE,
        [
            tags::SHUTTER_LEFT_VERTICAL_EDGE,
            tags::SHUTTER_RIGHT_VERTICAL_EDGE,
            tags::SHUTTER_UPPER_HORIZONTAL_EDGE,
            tags::SHUTTER_LOWER_HORIZONTAL_EDGE,
        ],
        [
            tags::CENTER_OF_CIRCULAR_SHUTTER,
            tags::RADIUS_OF_CIRCULAR_SHUTTER,
        ],
        tags::VERTICES_OF_THE_POLYGONAL_SHUTTER,
        "ShutterShape (0018,1600)",
        problems,
    );
    let collimator = outlines(
        obj,
        tags::COLLIMATOR_SHAPE,
        [
            tags::COLLIMATOR_LEFT_VERTICAL_EDGE,
            tags::COLLIMATOR_RIGHT_VERTICAL_EDGE,
            tags::COLLIMATOR_UPPER_HORIZONTAL_EDGE,
            tags::COLLIMATOR_LOWER_HORIZONTAL_EDGE,
        ],
        [
            tags::CENTER_OF_CIRCULAR_COLLIMATOR,
            tags::RADIUS_OF_CIRCULAR_COLLIMATOR,
        ],
        tags::VERTICES_OF_THE_POLYGONAL_COLLIMATOR,
        "CollimatorShape (0018,1700)",
        problems,
    );
    (shutters, collimator)
}

/// PatientOrientation (0020,0020): two values ROW\\COLUMN, each checked.
fn patient_orientation(obj: &InMemDicomObject) -> Found<PatientOrientation> {
    match text(obj, tags::PATIENT_ORIENTATION).filter(|s| !s.is_empty()) {
        None => Found::Missing,
        Some(s) => match s.split_once('\\') {
            Some((r, c)) => PatientOrientation::new(r, c)
                .map(Found::Value)
                .unwrap_or_else(|e| Found::Implausible(format!("{s:?}: {e}"))),
            None => Found::Implausible(format!("{s:?}, expected two values ROW\\COLUMN")),
        },
    }
}

/// Read the geometry and shutter attributes of a DICOM X-ray. Errors only for a file that is
/// not a readable DICOM image; every attribute's absence or implausibility is in the result.
pub fn read_xray_header(path: &Path) -> Result<XrayHeader, IoError> {
    crate::limits::regular_file(path)?;
    let file = open_checked(path)?
        .map_err(|e| IoError::format(path, format!("not a readable DICOM file: {e}")))?;
    let obj: &InMemDicomObject = &file;
    let columns = int(obj, tags::COLUMNS, "Columns", path)?;
    let rows = int(obj, tags::ROWS, "Rows", path)?;
    let frames = obj
        .element_opt(tags::NUMBER_OF_FRAMES)
        .ok()
        .flatten()
        .and_then(|e| e.to_int::<u32>().ok())
        .unwrap_or(1)
        .max(1);
    // Every per-frame attribute is read into a vector of this length: a NumberOfFrames no
    // image of this size could have (the pixel limit, as the pixel reader checks it) is
    // refused before anything is allocated for it.
    crate::limits::image_size(
        path,
        "Rows x Columns x NumberOfFrames",
        &[columns, rows, frames as usize],
        2,
    )?;
    let distance = |tag| number_in(obj, tag, 10.0..=10_000.0, "mm");
    let mut problems = Vec::new();
    let (shutters, collimator) = shutters_and_collimator(obj, &mut problems);
    let orientation = patient_orientation(obj);
    let present = |tag| obj.element_opt(tag).ok().flatten().is_some();
    Ok(XrayHeader {
        path: path.to_path_buf(),
        modality: text(obj, tags::MODALITY).unwrap_or_default(),
        columns,
        rows,
        frames,
        frame_time_ms: number_in(obj, tags::FRAME_TIME, 1.0..=10_000.0, "ms"),
        source_to_detector_mm: distance(tags::DISTANCE_SOURCE_TO_DETECTOR),
        source_to_patient_mm: distance(tags::DISTANCE_SOURCE_TO_PATIENT),
        magnification: number_in(
            obj,
            tags::ESTIMATED_RADIOGRAPHIC_MAGNIFICATION_FACTOR,
            1.0..=20.0,
            "",
        ),
        primary_deg: frame_angles(
            obj,
            tags::POSITIONER_PRIMARY_ANGLE,
            tags::POSITIONER_PRIMARY_ANGLE_INCREMENT,
            frames as usize,
            -180.0..=180.0,
        ),
        secondary_deg: frame_angles(
            obj,
            tags::POSITIONER_SECONDARY_ANGLE,
            tags::POSITIONER_SECONDARY_ANGLE_INCREMENT,
            frames as usize,
            -90.0..=90.0,
        ),
        imager_pixel_spacing_mm: spacing(obj, tags::IMAGER_PIXEL_SPACING),
        pixel_spacing_mm: spacing(obj, tags::PIXEL_SPACING),
        patient_orientation: orientation,
        patient_position: text(obj, tags::PATIENT_POSITION).filter(|s| !s.is_empty()),
        view_position: text(obj, tags::VIEW_POSITION).filter(|s| !s.is_empty()),
        shutters,
        collimator,
        problems,
        modality_lut_sequence: present(tags::MODALITY_LUT_SEQUENCE),
        voi_lut: present(tags::VOILUT_SEQUENCE) || present(tags::WINDOW_CENTER),
        presentation_intent: text(obj, tags::PRESENTATION_INTENT_TYPE).filter(|s| !s.is_empty()),
        pixel_intensity_relationship: text(obj, tags::PIXEL_INTENSITY_RELATIONSHIP)
            .filter(|s| !s.is_empty()),
        pixel_intensity_sign: text(obj, tags::PIXEL_INTENSITY_RELATIONSHIP_SIGN)
            .and_then(|s| s.trim().parse().ok()),
        monochrome1: text(obj, tags::PHOTOMETRIC_INTERPRETATION)
            .is_some_and(|p| p.trim() == "MONOCHROME1"),
    })
}

impl XrayHeader {
    /// The intensity model the header implies for the pixels as read (a MONOCHROME1 image
    /// inverted), and why (`fluoreg case new` writes it): PixelIntensityRelationship
    /// (0028,1040) `LIN` of a MONOCHROME2 image is `raw` (values linear in the detected
    /// intensity); `LOG` whose values, as read, grow with attenuation
    /// (PixelIntensityRelationshipSign (0028,1041) -1, or +1 inverted from MONOCHROME1) is
    /// `line-integral`; everything else (`DISP`, or no such attribute: a clinical image is
    /// display-ready) is `processed`. PresentationIntentType is reported, not used: "FOR
    /// PROCESSING" images may be linear or logarithmic.
    pub fn intensity_model(&self) -> (fluoreg::IntensityModel, String) {
        match self.stated_intensity() {
            Some(s) => (s.model, s.statement),
            None => (
                fluoreg::IntensityModel::Processed,
                format!(
                    "no PixelIntensityRelationship{}: taken as a display-ready image",
                    self.presentation_intent
                        .as_ref()
                        .map(|p| format!(" (PresentationIntentType {p})"))
                        .unwrap_or_default()
                ),
            ),
        }
    }

    /// The model PixelIntensityRelationship (0028,1040) and its sign (0028,1041) state:
    /// `LIN` raw counts, `LOG` with sign -1 (as read) line integrals, any other value a
    /// display-ready image; `None` when the file has no PixelIntensityRelationship.
    pub fn stated_intensity(&self) -> Option<crate::StatedIntensity> {
        use fluoreg::IntensityModel;
        let relationship = self
            .pixel_intensity_relationship
            .as_deref()
            .map(str::trim)?;
        // The sign of the pixels as read: the reader inverts MONOCHROME1.
        let sign = self
            .pixel_intensity_sign
            .map(|s| if self.monochrome1 { -s } else { s });
        let (model, statement) = match (relationship, sign) {
            ("LIN", _) if !self.monochrome1 => (
                IntensityModel::Raw,
                "PixelIntensityRelationship LIN: values linear in the detected intensity".into(),
            ),
            ("LOG", Some(-1)) => (
                IntensityModel::LineIntegral,
                "PixelIntensityRelationship LOG: values (as read) grow with attenuation".into(),
            ),
            (r, sign) => (
                IntensityModel::Processed,
                format!(
                    "PixelIntensityRelationship {r}{}: taken as a display-ready image",
                    sign.map(|s| format!(", sign {s:+}")).unwrap_or_default()
                ),
            ),
        };
        Some(crate::StatedIntensity { model, statement })
    }
}

/// A header value as a report shows it.
pub trait Shown {
    /// The value in words: numbers as written (`1996`), lists with `\\` as DICOM writes them.
    fn shown(&self) -> String;
}

impl Shown for f64 {
    fn shown(&self) -> String {
        format!("{self}")
    }
}

impl Shown for Vec<f64> {
    fn shown(&self) -> String {
        match self.split_first() {
            Some((first, rest)) if rest.iter().all(|v| v == first) => format!("{first}"),
            _ => format!("{self:?} (per frame)"),
        }
    }
}

impl Shown for [f64; 2] {
    fn shown(&self) -> String {
        format!("{} \\ {} (columns, rows)", self[0], self[1])
    }
}

impl Shown for PatientOrientation {
    fn shown(&self) -> String {
        format!("{}\\{}", self.row, self.column)
    }
}

/// How one header value reads in a report: the value, "missing", or why it is implausible.
pub fn describe<T: Shown>(found: &Found<T>) -> String {
    match found {
        Found::Value(v) => v.shown(),
        Found::Missing => "missing".to_string(),
        Found::Implausible(why) => format!("implausible: {why}"),
    }
}
