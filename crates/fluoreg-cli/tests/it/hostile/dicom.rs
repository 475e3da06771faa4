//! Damaged or lying DICOM radiographs made by the tests themselves, and `case new`'s flags for
//! the geometry a header lacks.

use super::*;

/// A 96 x 96 XA radiograph of `vol` written by `fluoreg drr`, then changed by `edit` (its
/// dataset) and saved as `dir/NAME`: what a damaged or lying file looks like.
fn damaged_dicom(
    dir: &Path,
    vol: &Path,
    name: &str,
    edit: impl FnOnce(&mut dicom_object::DefaultDicomObject),
) -> PathBuf {
    let written = dir.join("written.dcm");
    let (code, e) = drr_mu(vol, &["--detector-px", "96", "--pixel-mm", "1"], &written);
    assert_eq!(code, Some(0), "{e}");
    let mut obj = dicom_object::open_file(&written).unwrap();
    edit(&mut obj);
    let path = dir.join(name);
    obj.write_to_file(&path).unwrap();
    path
}

/// `fragment` as the one frame of encapsulated pixel data under the transfer syntax `syntax`.
fn encapsulate(obj: &mut dicom_object::DefaultDicomObject, syntax: &str, fragment: Vec<u8>) {
    use dicom_core::value::PixelFragmentSequence;
    obj.put(dicom_core::DataElement::new(
        dicom_dictionary_std::tags::PIXEL_DATA,
        dicom_core::VR::OB,
        dicom_core::DicomValue::from(PixelFragmentSequence::new(vec![], vec![fragment])),
    ));
    obj.update_meta(|m| m.transfer_syntax = syntax.to_string());
}

/// A text element of `obj` set to `value`.
fn put_text(
    obj: &mut dicom_object::DefaultDicomObject,
    tag: dicom_core::Tag,
    vr: dicom_core::VR,
    value: &str,
) {
    obj.put(dicom_core::DataElement::new(
        tag,
        vr,
        dicom_core::PrimitiveValue::from(value),
    ));
}

/// Damaged radiographs of `vol` in `d`, each with the words its refusal must contain.
fn damaged_radiographs(d: &Path, vol: &Path) -> Vec<(PathBuf, &'static str)> {
    use dicom_core::VR;
    use dicom_dictionary_std::tags;
    // An RLE header of 15 segments for one 16-bit sample (2 expected), and one whose second
    // offset points past the data (once a panic in the decoder).
    let rle = |count: u32, offsets: &[u32]| {
        let mut words = [0u32; 16];
        words[0] = count;
        words[1..=offsets.len()].copy_from_slice(offsets);
        let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        bytes.resize(64 + 100, 0);
        bytes
    };
    // A 40 x 40 JPEG's SOF0 inside a 96 x 96 header (once read scrambled).
    let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x04, 0x00, 0x00];
    jpeg.extend([
        0xFF, 0xC0, 0x00, 0x0B, 0x08, 0x00, 40, 0x00, 40, 0x01, 0x01, 0x11, 0x00,
    ]);
    jpeg.extend([0xFF, 0xD9]);
    vec![
        (
            damaged_dicom(d, vol, "rle15.dcm", |o| {
                encapsulate(o, "1.2.840.10008.1.2.5", rle(15, &[64; 15]));
            }),
            "15 segments",
        ),
        (
            damaged_dicom(d, vol, "rle_offset.dcm", |o| {
                encapsulate(o, "1.2.840.10008.1.2.5", rle(2, &[64, 1 << 30]));
            }),
            "offset",
        ),
        (
            damaged_dicom(d, vol, "jpeg40.dcm", |o| {
                encapsulate(o, "1.2.840.10008.1.2.4.50", jpeg.clone());
            }),
            "40 x 40 px",
        ),
        (
            // 2^31 - 1 frames of 96 x 96 (once a 16 GiB allocation for the per-frame angles).
            damaged_dicom(d, vol, "frames.dcm", |o| {
                put_text(o, tags::NUMBER_OF_FRAMES, VR::IS, "2147483647");
            }),
            "NumberOfFrames",
        ),
        (
            // Rows and columns along one axis.
            damaged_dicom(d, vol, "orientation.dcm", |o| {
                put_text(o, tags::PATIENT_ORIENTATION, VR::CS, "L\\L");
            }),
            "PatientOrientation",
        ),
    ]
}

#[test]
fn damaged_dicom_radiographs_are_refused_by_info_and_case_new() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let probes = damaged_radiographs(d, &vol);
    for (file, expected) in &probes {
        let name = file.file_name().unwrap().to_str().unwrap();
        let o = crate::common::fluoreg(&["info", s(file)]);
        let e = stderr(&o);
        if name == "orientation.dcm" {
            // info describes a header whose geometry cannot be used: exit 0, the reason said.
            let text = String::from_utf8_lossy(&o.stdout).into_owned();
            assert_eq!(o.status.code(), Some(0), "info {name}: {e}");
            assert!(
                text.contains("cannot be made") && text.contains(expected),
                "info {name}: {text}"
            );
        } else {
            assert_eq!(o.status.code(), Some(1), "info {name}: {e}");
            assert!(e.contains(name) && e.contains(expected), "info {name}: {e}");
        }
        let case = d.join(format!("{name}.toml"));
        let (code, e) = run(&[
            "case",
            "new",
            "--volume",
            s(&vol),
            "--xray",
            s(file),
            "--out",
            s(&case),
        ]);
        assert_eq!(code, Some(1), "case new {name}: {e}");
        assert!(
            e.contains(name) && e.contains(expected),
            "case new {name}: {e}"
        );
        assert!(!case.exists(), "case new {name} wrote {}", case.display());
    }
}

#[test]
fn an_implausible_patient_orientation_flag_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let good = damaged_dicom(d, &vol, "good.dcm", |_| {});
    let (code, e) = run(&[
        "case",
        "new",
        "--volume",
        s(&vol),
        "--xray",
        s(&good),
        "--patient-orientation",
        "L,L",
        "--out",
        s(&d.join("flag.toml")),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--patient-orientation"), "{e}");
}

#[test]
fn case_new_refuses_geometry_flags_out_of_range_as_flags_and_a_uid_it_cannot_use() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let xray = damaged_dicom(d, &vol, "ap.dcm", |_| {});
    let out = d.join("c.toml");
    let case_new = |extra: &[&str]| {
        let mut args = vec![
            "case",
            "new",
            "--volume",
            s(&vol),
            "--xray",
            s(&xray),
            "--out",
            s(&out),
        ];
        args.extend(extra);
        run(&args)
    };
    for (flags, named) in [
        (
            &["--source-to-patient-mm", "0"][..],
            "--source-to-patient-mm",
        ),
        (
            &[
                "--source-to-patient-mm",
                "2000",
                "--source-to-detector-mm",
                "1000",
            ][..],
            "--source-to-detector-mm",
        ),
        (&["--primary-deg", "1e300"][..], "--primary-deg"),
        (&["--secondary-deg", "-91"][..], "--secondary-deg"),
        (&["--start", "0,0,0,0,0,1e308"][..], "one turn"),
    ] {
        let (code, e) = case_new(flags);
        assert_eq!(code, Some(2), "{flags:?}: {e}");
        assert!(e.contains(named) && e.len() < 400, "{flags:?}: {e}");
        assert!(!out.exists(), "{flags:?}");
    }
    // A series UID picks a series of a DICOM folder; with a NIfTI it would be ignored.
    let (code, e) = case_new(&["--series-uid", "1.2.3"]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("1.2.3") && e.contains("DICOM series folder"),
        "{e}"
    );
    assert!(!out.exists());
    let (code, e) = case_new(&[]);
    assert_eq!(code, Some(0), "{e}");
}
