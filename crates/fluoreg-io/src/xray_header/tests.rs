//! Tests of the header reading, the positioner and the per-frame angles.

use super::*;
use crate::{read_dicom_image, write_xray_dicom, XrayModality};
use fluoreg::Image2;
use fluoreg::Positioner;

fn positioner(a: f64, b: f64, orientation: Option<(&str, &str)>) -> Positioner {
    Positioner {
        source_to_isocentre_mm: 785.5,
        source_to_detector_mm: 1195.25,
        primary_deg: a,
        secondary_deg: b,
        width: 40,
        height: 30,
        pixel_spacing_mm: [0.6, 0.75],
        orientation: orientation.map(|(r, c)| PatientOrientation::new(r, c).unwrap()),
    }
}

fn image() -> Image2<f32> {
    Image2::new(
        40,
        30,
        (0..1200)
            .map(|i| (i as f32 * 0.013).sin() * 3.0 + 4.0)
            .collect(),
    )
    .unwrap()
}

#[test]
fn written_geometry_reads_back_as_the_same_camera() {
    let dir = tempfile::tempdir().unwrap();
    for (k, (a, b, o)) in [
        (30.0, 20.0, None),
        (-60.0, 0.0, Some(("F", "R"))),
        (0.0, 0.0, Some(("R", "F"))),
    ]
    .into_iter()
    .enumerate()
    {
        let p = positioner(a, b, o);
        let path = dir.path().join(format!("v{k}.dcm"));
        let shutter = Shutter::Rectangle {
            left: 3.0,
            right: 38.0,
            upper: 2.0,
            lower: 29.0,
        };
        let modality = [XrayModality::Xa, XrayModality::Dx][k % 2];
        write_xray_dicom(
            &path,
            &image(),
            &p,
            modality,
            Some(&shutter),
            fluoreg::IntensityModel::LineIntegral,
        )
        .unwrap();
        let header = read_xray_header(&path).unwrap();
        // A DRR is written as LOG, sign -1: read back as line integrals.
        assert_eq!(
            header.intensity_model().0,
            fluoreg::IntensityModel::LineIntegral
        );
        assert_eq!(header.shutters, vec![shutter]);
        assert!(header.problems.is_empty(), "{:?}", header.problems);
        let (back, _) = header.positioner(0, &GeometryOverrides::default()).unwrap();
        let (c1, c2) = (p.camera().unwrap(), back.camera().unwrap());
        let x = nalgebra::Point3::new(20.0, -35.0, 12.0);
        let (p1, p2) = (c1.project(&x).unwrap(), c2.project(&x).unwrap());
        assert!((p1 - p2).norm() < 1e-6, "{k}: {p1} vs {p2}");
        let read = read_dicom_image(&path, 0).unwrap();
        let worst = read
            .image
            .data
            .iter()
            .zip(&image().data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst <= 6.0 / 65535.0, "{worst}");
        assert_eq!(read.modality, ["XA", "DX"][k % 2]);
    }
}

#[test]
fn frame_angles_follow_the_increments_and_the_per_frame_groups() {
    use dicom_core::{DataElement, PrimitiveValue, VR};
    // Values split as a file's parser splits them.
    let element = |tag, v: &str| {
        let values: Vec<String> = v.split('\\').map(String::from).collect();
        DataElement::new(tag, VR::DS, PrimitiveValue::Strs(values.into()))
    };
    let angle = tags::POSITIONER_PRIMARY_ANGLE;
    let inc = tags::POSITIONER_PRIMARY_ANGLE_INCREMENT;
    let r = -180.0..=180.0;
    let obj = |elements: Vec<DataElement<InMemDicomObject>>| {
        InMemDicomObject::from_element_iter(elements)
    };
    // One increment: a constant step per frame.
    let o = obj(vec![element(angle, "10"), element(inc, "2.5")]);
    assert_eq!(
        frame_angles(&o, angle, inc, 3, r.clone()),
        Found::Value(vec![10.0, 12.5, 15.0])
    );
    // One per frame: offsets from the first frame's angle (PS3.3 C.8.7.5.1.3).
    let o = obj(vec![element(angle, "10"), element(inc, "0\\-1\\4")]);
    assert_eq!(
        frame_angles(&o, angle, inc, 3, r.clone()),
        Found::Value(vec![10.0, 9.0, 14.0])
    );
    let o = obj(vec![element(angle, "10"), element(inc, "0\\-1")]);
    assert!(matches!(
        frame_angles(&o, angle, inc, 3, r.clone()),
        Found::Implausible(_)
    ));
    let o = obj(vec![element(angle, "200")]);
    assert!(matches!(
        frame_angles(&o, angle, inc, 1, r.clone()),
        Found::Implausible(_)
    ));
    // Enhanced: one PositionerPositionSequence per frame.
    let group = |a: &str| {
        let position = obj(vec![element(angle, a)]);
        obj(vec![DataElement::new(
            tags::POSITIONER_POSITION_SEQUENCE,
            VR::SQ,
            dicom_core::value::DataSetSequence::from(vec![position]),
        )])
    };
    let o = obj(vec![DataElement::new(
        tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE,
        VR::SQ,
        dicom_core::value::DataSetSequence::from(vec![group("-30"), group("-29.5")]),
    )]);
    assert_eq!(
        frame_angles(&o, angle, inc, 2, r.clone()),
        Found::Value(vec![-30.0, -29.5])
    );
    assert!(matches!(
        frame_angles(&o, angle, inc, 3, r),
        Found::Implausible(_)
    ));
}

/// The header of a DX file of detector counts written by `write_xray_dicom` (AP, no shutter).
fn counts_header() -> XrayHeader {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.dcm");
    write_ap(&path, XrayModality::Dx, fluoreg::IntensityModel::Raw);
    read_xray_header(&path).unwrap()
}

/// `image()` written as an AP DICOM X-ray without a shutter at `path`.
fn write_ap(path: &std::path::Path, modality: XrayModality, model: fluoreg::IntensityModel) {
    write_xray_dicom(
        path,
        &image(),
        &positioner(0.0, 0.0, None),
        modality,
        None,
        model,
    )
    .unwrap();
}

#[test]
fn missing_geometry_is_named_tag_by_tag_and_overrides_fill_it() {
    let mut header = counts_header();
    header.source_to_patient_mm = Found::Missing;
    header.magnification = Found::Missing;
    header.primary_deg = Found::Implausible("NaN".into());
    header.imager_pixel_spacing_mm = Found::Missing;
    header.pixel_spacing_mm = Found::Implausible("0\\0".into());
    let e = header
        .positioner(0, &GeometryOverrides::default())
        .unwrap_err()
        .to_string();
    for needle in [
        "DistanceSourceToPatient (0018,1111): missing (supply source_to_patient_mm)",
        "PositionerPrimaryAngle (0018,1510): implausible: NaN (supply primary_deg)",
        "ImagerPixelSpacing (0018,1164): missing, PixelSpacing (0028,0030) implausible",
    ] {
        assert!(e.contains(needle), "{needle} not in {e}");
    }
    assert!(!e.contains("Secondary"), "{e}");
    let overrides = GeometryOverrides {
        source_to_patient_mm: Some(700.0),
        primary_deg: Some(10.0),
        pixel_spacing_mm: Some([0.5, 0.5]),
        ..Default::default()
    };
    let (p, _) = header.positioner(0, &overrides).unwrap();
    assert_eq!(
        (p.source_to_isocentre_mm, p.primary_deg, p.pixel_spacing_mm),
        (700.0, 10.0, [0.5, 0.5])
    );
    assert!(header
        .positioner(1, &overrides)
        .unwrap_err()
        .to_string()
        .contains("frame 1"));
    // ViewPosition stands in for missing angles; SOD from the magnification.
    header.primary_deg = Found::Missing;
    header.secondary_deg = Found::Missing;
    header.view_position = Some("AP".into());
    header.magnification = Found::Value(1.5);
    let (p, notes) = header
        .positioner(
            0,
            &GeometryOverrides {
                pixel_spacing_mm: Some([0.5, 0.5]),
                ..Default::default()
            },
        )
        .unwrap();
    assert_eq!((p.primary_deg, p.secondary_deg), (180.0, 0.0));
    assert!((p.source_to_isocentre_mm - 1195.25 / 1.5).abs() < 1e-9);
    assert!(
        notes.iter().any(|n| n.contains("ViewPosition AP")),
        "{notes:?}"
    );
}

#[test]
fn the_intensity_model_is_read_from_the_pixel_intensity_relationship() {
    let mut header = counts_header();
    // Counts are written as LIN, +1: read back as raw.
    assert_eq!(header.intensity_model().0, fluoreg::IntensityModel::Raw);
    // The intensity model from PixelIntensityRelationship, its sign and MONOCHROME1.
    use fluoreg::IntensityModel as M;
    for (relationship, sign, monochrome1, expected) in [
        (None, None, false, M::Processed),
        (Some("LIN"), Some(1), false, M::Raw),
        (Some("LIN"), Some(1), true, M::Processed),
        (Some("LOG"), Some(-1), false, M::LineIntegral),
        (Some("LOG"), Some(1), true, M::LineIntegral),
        (Some("LOG"), Some(1), false, M::Processed),
        (Some("DISP"), None, false, M::Processed),
    ] {
        header.pixel_intensity_relationship = relationship.map(String::from);
        header.pixel_intensity_sign = sign;
        header.monochrome1 = monochrome1;
        let (model, why) = header.intensity_model();
        assert_eq!(
            model, expected,
            "{relationship:?} {sign:?} {monochrome1}: {why}"
        );
    }
}

#[test]
fn a_number_of_frames_no_image_of_its_size_could_have_is_refused_before_any_allocation() {
    use dicom_core::{DataElement, PrimitiveValue, VR};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.dcm");
    write_ap(
        &path,
        XrayModality::Xa,
        fluoreg::IntensityModel::LineIntegral,
    );
    let mut file = dicom_object::open_file(&path).unwrap();
    file.put(DataElement::new(
        tags::NUMBER_OF_FRAMES,
        VR::IS,
        PrimitiveValue::from("2147483647"),
    ));
    file.write_to_file(&path).unwrap();
    let e = read_xray_header(&path).unwrap_err().to_string();
    assert!(
        e.contains("x.dcm") && e.contains("NumberOfFrames") && e.contains("limit"),
        "{e}"
    );
}
