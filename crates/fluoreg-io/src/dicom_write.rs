//! Writing an image as a DICOM X-ray (XA or DX) with its geometry and shutter, so that a DRR
//! can stand in for a radiograph in any DICOM tool and in fluoreg's own `case new`.
//!
//! The file is explicit VR little endian, MONOCHROME2, 16 bits unsigned, larger = more
//! attenuation; RescaleSlope / RescaleIntercept map the stored values back to the image's
//! (a DRR's line integrals to 1 part in 65535 of its range). The geometry is the
//! [`Positioner`]'s: DistanceSourceToDetector, DistanceSourceToPatient,
//! EstimatedRadiographicMagnificationFactor, PositionerPrimary/SecondaryAngle,
//! ImagerPixelSpacing and PatientOrientation; a shutter, when given, is written as the display
//! shutter. dicom-rs encodes; the attribute set is ours.

use std::path::Path;

use dicom_core::{DataElement, PrimitiveValue, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{meta::FileMetaTableBuilder, InMemDicomObject};
use fluoreg::IntensityModel;
use fluoreg::Shutter;
use fluoreg::{Image2, Positioner};

use crate::{atomic_write, IoError};

fluoreg::closed_choice! {
    /// Which DICOM X-ray object `fluoreg drr` writes (a closed choice).
    #[derive(Default)]
    pub enum XrayModality as "DICOM modality" {
        /// X-Ray Angiographic Image (a C-arm; modality XA). The default.
        #[default]
        Xa = "xa",
        /// Digital X-Ray Image for presentation (modality DX).
        Dx = "dx",
    }
}

/// A decimal string of at most 16 characters (DICOM DS) holding `x` as exactly as it can:
/// the shortest exact form where it fits, else the most digits that fit.
fn ds(x: f64) -> String {
    let exact = format!("{x}");
    if exact.len() <= 16 {
        return exact;
    }
    let candidates = (0..=12)
        .rev()
        .map(|d| format!("{x:.d$}"))
        .chain((0..=10).rev().map(|d| format!("{x:.d$e}")));
    candidates
        .filter(|s| s.len() <= 16)
        .min_by(|a, b| {
            let err = |s: &String| (s.parse::<f64>().unwrap_or(f64::INFINITY) - x).abs();
            err(a).total_cmp(&err(b))
        })
        .unwrap_or_else(|| format!("{x:.3e}"))
}

/// A unique identifier under the UUID-derived root 2.25 (PS3.5 B.2), from the time, the
/// process and a counter.
fn new_uid() -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let n = u128::from(COUNTER.fetch_add(1, Ordering::Relaxed));
    let value = nanos ^ (u128::from(std::process::id()) << 96) ^ (n << 64);
    format!("2.25.{value}")
}

fn text_element(tag: dicom_core::Tag, vr: VR, value: &str) -> DataElement<InMemDicomObject> {
    DataElement::new(tag, vr, PrimitiveValue::from(value))
}

/// The stored 16-bit values and the rescale (slope, intercept) that gives the image back.
fn quantise(image: &Image2<f32>) -> (Vec<u16>, f64, f64) {
    let (lo, hi) = image
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let (lo, hi) = (f64::from(lo), f64::from(hi));
    let slope = if hi > lo { (hi - lo) / 65535.0 } else { 1.0 };
    let stored = image
        .data
        .iter()
        .map(|&v| ((f64::from(v) - lo) / slope).round().clamp(0.0, 65535.0) as u16)
        .collect();
    (stored, slope, lo)
}

/// The elements that say what the file is: its SOP class and instance, new study and
/// series UIDs, the modality and the placeholder patient.
fn identity_elements(
    modality: XrayModality,
    sop_instance: &str,
) -> Vec<DataElement<InMemDicomObject>> {
    let (sop_class, modality_text) = match modality {
        XrayModality::Xa => (uids::X_RAY_ANGIOGRAPHIC_IMAGE_STORAGE, "XA"),
        XrayModality::Dx => (uids::DIGITAL_X_RAY_IMAGE_STORAGE_FOR_PRESENTATION, "DX"),
    };
    vec![
        text_element(tags::SOP_CLASS_UID, VR::UI, sop_class),
        text_element(tags::SOP_INSTANCE_UID, VR::UI, sop_instance),
        text_element(tags::STUDY_INSTANCE_UID, VR::UI, &new_uid()),
        text_element(tags::SERIES_INSTANCE_UID, VR::UI, &new_uid()),
        text_element(tags::MODALITY, VR::CS, modality_text),
        text_element(tags::IMAGE_TYPE, VR::CS, "DERIVED\\SECONDARY"),
        text_element(tags::PATIENT_NAME, VR::PN, "fluoreg^DRR"),
        text_element(tags::PATIENT_ID, VR::LO, "fluoreg"),
        text_element(tags::MANUFACTURER, VR::LO, "fluoreg"),
    ]
}

/// The geometry elements of `positioner`: orientation, distances, magnification, pixel
/// spacing and the two angles.
fn geometry_elements(positioner: &Positioner) -> Vec<DataElement<InMemDicomObject>> {
    let orientation = positioner.orientation.clone().unwrap_or_else(|| {
        let (u, v) = positioner.default_axes();
        fluoreg::PatientOrientation::of_directions(&u, &v)
    });
    let [su, sv] = positioner.pixel_spacing_mm;
    vec![
        text_element(
            tags::PATIENT_ORIENTATION,
            VR::CS,
            &format!("{}\\{}", orientation.row, orientation.column),
        ),
        text_element(
            tags::DISTANCE_SOURCE_TO_DETECTOR,
            VR::DS,
            &ds(positioner.source_to_detector_mm),
        ),
        text_element(
            tags::DISTANCE_SOURCE_TO_PATIENT,
            VR::DS,
            &ds(positioner.source_to_isocentre_mm),
        ),
        text_element(
            tags::ESTIMATED_RADIOGRAPHIC_MAGNIFICATION_FACTOR,
            VR::DS,
            &ds(positioner.source_to_detector_mm / positioner.source_to_isocentre_mm),
        ),
        text_element(
            tags::IMAGER_PIXEL_SPACING,
            VR::DS,
            &format!("{}\\{}", ds(sv), ds(su)),
        ),
        text_element(tags::POSITIONER_MOTION, VR::CS, "STATIC"),
        text_element(
            tags::POSITIONER_PRIMARY_ANGLE,
            VR::DS,
            &ds(positioner.primary_deg),
        ),
        text_element(
            tags::POSITIONER_SECONDARY_ANGLE,
            VR::DS,
            &ds(positioner.secondary_deg),
        ),
    ]
}

/// The pixel module's elements for `image` stored as 16-bit values with `slope` and
/// `intercept`, and what the values are (PixelIntensityRelationship and its sign).
fn pixel_elements(
    image: &Image2<f32>,
    slope: f64,
    intercept: f64,
    intensity: IntensityModel,
) -> Vec<DataElement<InMemDicomObject>> {
    let (relationship, sign) = intensity.dicom_pixel_intensity_relationship();
    vec![
        DataElement::new(tags::SAMPLES_PER_PIXEL, VR::US, PrimitiveValue::from(1u16)),
        text_element(tags::PHOTOMETRIC_INTERPRETATION, VR::CS, "MONOCHROME2"),
        DataElement::new(
            tags::ROWS,
            VR::US,
            PrimitiveValue::from(image.height as u16),
        ),
        DataElement::new(
            tags::COLUMNS,
            VR::US,
            PrimitiveValue::from(image.width as u16),
        ),
        DataElement::new(tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(16u16)),
        DataElement::new(tags::BITS_STORED, VR::US, PrimitiveValue::from(16u16)),
        DataElement::new(tags::HIGH_BIT, VR::US, PrimitiveValue::from(15u16)),
        DataElement::new(
            tags::PIXEL_REPRESENTATION,
            VR::US,
            PrimitiveValue::from(0u16),
        ),
        text_element(tags::RESCALE_INTERCEPT, VR::DS, &ds(intercept)),
        text_element(tags::RESCALE_SLOPE, VR::DS, &ds(slope)),
        text_element(tags::RESCALE_TYPE, VR::LO, "US"),
        text_element(tags::PIXEL_INTENSITY_RELATIONSHIP, VR::CS, relationship),
        DataElement::new(
            tags::PIXEL_INTENSITY_RELATIONSHIP_SIGN,
            VR::SS,
            PrimitiveValue::from(sign),
        ),
    ]
}

/// A rectangular display shutter's elements (its edges as integers); the writer states no
/// other shape (none).
fn shutter_elements(shutter: &Shutter) -> Vec<DataElement<InMemDicomObject>> {
    let Shutter::Rectangle {
        left,
        right,
        upper,
        lower,
    } = shutter
    else {
        return Vec::new();
    };
    let mut elements = vec![text_element(tags::SHUTTER_SHAPE, VR::CS, "RECTANGULAR")];
    for (tag, value) in [
        (tags::SHUTTER_LEFT_VERTICAL_EDGE, left),
        (tags::SHUTTER_RIGHT_VERTICAL_EDGE, right),
        (tags::SHUTTER_UPPER_HORIZONTAL_EDGE, upper),
        (tags::SHUTTER_LOWER_HORIZONTAL_EDGE, lower),
    ] {
        elements.push(text_element(
            tag,
            VR::IS,
            &format!("{}", value.round() as i64),
        ));
    }
    elements
}

/// Write `image` as a DICOM X-ray of `modality` with `positioner`'s geometry and, when given,
/// a display shutter, atomically. The image must have the positioner's size. `intensity` says
/// what its values are, as PixelIntensityRelationship (0028,1040) and its sign (0028,1041):
/// line integrals `LOG` -1, detector counts `LIN` +1, a display image `DISP` -1 (bone white:
/// higher values where less of the beam arrives), which `XrayHeader::intensity_model` reads
/// back.
pub fn write_xray_dicom(
    path: &Path,
    image: &Image2<f32>,
    positioner: &Positioner,
    modality: XrayModality,
    shutter: Option<&Shutter>,
    intensity: IntensityModel,
) -> Result<(), IoError> {
    write_xray_cine(
        path,
        std::slice::from_ref(image),
        None,
        positioner,
        modality,
        shutter,
        intensity,
    )
}

/// Write `frames` as one multi-frame (cine) DICOM X-ray, as [`write_xray_dicom`] writes one
/// image: one rescale for every frame, NumberOfFrames (0028,0008), and with `frame_time_ms`
/// the FrameTime (0018,1063) between frames that `fluoreg_io::sequence` reads as the frames'
/// acquisition times.
pub fn write_xray_cine(
    path: &Path,
    frames: &[Image2<f32>],
    frame_time_ms: Option<f64>,
    positioner: &Positioner,
    modality: XrayModality,
    shutter: Option<&Shutter>,
    intensity: IntensityModel,
) -> Result<(), IoError> {
    let Some(first) = frames.first() else {
        return Err(IoError::format(
            path,
            "frames: expected at least one to write",
        ));
    };
    for image in frames {
        if (image.width, image.height) != (positioner.width, positioner.height) {
            return Err(IoError::format(
                path,
                format!(
                    "image size {} x {}: expected the geometry's {} x {}",
                    image.width, image.height, positioner.width, positioner.height
                ),
            ));
        }
        if let Some(i) = image.data.iter().position(|v| !v.is_finite()) {
            return Err(IoError::format(
                path,
                format!("pixel {i}: expected finite values to write"),
            ));
        }
    }
    if let Some(ms) = frame_time_ms {
        if !(ms.is_finite() && ms > 0.0) {
            return Err(IoError::format(
                path,
                format!("FrameTime: expected a time > 0 ms, got {ms}"),
            ));
        }
    }
    let all = Image2 {
        width: first.width,
        height: first.height * frames.len(),
        data: frames.iter().flat_map(|f| f.data.iter().copied()).collect(),
    };
    let (stored, slope, intercept) = quantise(&all);
    let sop_instance = new_uid();
    let mut elements = identity_elements(modality, &sop_instance);
    elements.extend(geometry_elements(positioner));
    elements.extend(pixel_elements(first, slope, intercept, intensity));
    if frames.len() > 1 || frame_time_ms.is_some() {
        elements.push(text_element(
            tags::NUMBER_OF_FRAMES,
            VR::IS,
            &frames.len().to_string(),
        ));
    }
    if let Some(ms) = frame_time_ms {
        elements.push(text_element(tags::FRAME_TIME, VR::DS, &ds(ms)));
        elements.push(DataElement::new(
            tags::FRAME_INCREMENT_POINTER,
            VR::AT,
            PrimitiveValue::Tags(vec![tags::FRAME_TIME].into()),
        ));
    }
    if let Some(shutter) = shutter {
        elements.extend(shutter_elements(shutter));
    }
    elements.push(DataElement::new(
        tags::PIXEL_DATA,
        VR::OW,
        PrimitiveValue::U16(stored.into()),
    ));
    let file = InMemDicomObject::from_element_iter(elements)
        .with_meta(
            FileMetaTableBuilder::new()
                .transfer_syntax(uids::EXPLICIT_VR_LITTLE_ENDIAN)
                .implementation_class_uid("2.25.1234567890"),
        )
        .map_err(|e| IoError::format(path, format!("DICOM header: {e}")))?;
    let mut bytes = Vec::new();
    file.write_all(&mut bytes)
        .map_err(|e| IoError::format(path, format!("DICOM encoding: {e}")))?;
    atomic_write(path, |w| std::io::Write::write_all(w, &bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimal_strings_fit_16_characters_and_keep_the_value() {
        for x in [
            0.0,
            1200.0,
            -179.123456789,
            1.0 / 3.0,
            1.2345e-7,
            65535.0 / 7.0,
            -1e9 / 3.0,
        ] {
            let s = ds(x);
            assert!(s.len() <= 16, "{s}");
            let back: f64 = s.parse().unwrap();
            assert!((back - x).abs() <= 1e-9 * x.abs().max(1e-3), "{x} -> {s}");
        }
        assert_eq!(ds(850.0), "850");
    }
}
