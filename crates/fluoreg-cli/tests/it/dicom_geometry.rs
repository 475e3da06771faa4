//! DICOM X-rays in: `drr --out X.dcm` writes the geometry tags, `case new` reads them back into
//! a case file, `register` recovers the pose; `info` reports a header's geometry and mask.

use std::path::{Path, PathBuf};

use crate::common::{data, fluoreg, read_json, stderr};

/// The head phantom, 64^3 voxels of 3 mm, in Hounsfield units, as `dir/ct.mha`.
fn phantom_ct(dir: &Path) -> PathBuf {
    let mu = fluoreg::head_phantom(&fluoreg::PhantomOptions {
        seed: 3,
        dims: [64, 64, 64],
        voxel_mm: 3.0,
    })
    .unwrap();
    let hu = fluoreg::Volume::new(
        mu.grid.clone(),
        mu.data.iter().map(|m| (m / 0.02 - 1.0) * 1000.0).collect(),
    )
    .unwrap();
    let path = dir.join("ct.mha");
    fluoreg_io::write_mha_volume(&path, &hu).unwrap();
    path
}

fn ok(args: &[&str]) -> String {
    let o = fluoreg(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `fluoreg drr` of `ct` at DICOM positioner `positioner` (SOD,SID,PRIMARY,SECONDARY) onto a
/// square detector of `px` pixels of `mm`, written as the DICOM file `out`.
fn dicom_drr(ct: &Path, out: &Path, positioner: &str, px: &str, mm: &str, extra: &[&str]) {
    let mut args = vec![
        "drr",
        "--volume",
        ct.to_str().unwrap(),
        "--positioner",
        positioner,
        "--detector-px",
        px,
        "--pixel-mm",
        mm,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ok(&args);
}

/// `fluoreg case new` of `ct` and one X-ray into `case`, with `extra` flags.
fn case_new(ct: &Path, xray: &Path, case: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "case",
        "new",
        "--volume",
        ct.to_str().unwrap(),
        "--xray",
        xray.to_str().unwrap(),
        "--out",
        case.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    fluoreg(&args)
}

const TRUTH: [f64; 6] = [4.0, -3.0, 5.0, 3.0, -2.0, 2.5];

/// DRRs at DICOM positioner angles, a case from their headers, a registration from the
/// identity: the final mean TRE.
fn round_trip(dir: &Path, name: &str, angles: [(f64, f64, &str); 2]) -> f64 {
    let ct = phantom_ct(dir);
    let pose = TRUTH.map(|v| v.to_string()).join(",");
    let mut xrays = Vec::new();
    for (k, (primary, secondary, modality)) in angles.iter().enumerate() {
        let out = dir.join(format!("{name}{k}.dcm"));
        dicom_drr(
            &ct,
            &out,
            &format!("800,1200,{primary},{secondary}"),
            "128",
            "2.4",
            &[
                &format!("--pose={pose}"),
                "--dicom-modality",
                modality,
                "--shutter",
                "3,126,2,127",
            ],
        );
        xrays.push(out);
    }
    let case = dir.join(format!("{name}.toml"));
    let mut args = vec!["case", "new", "--volume", ct.to_str().unwrap()];
    for x in &xrays {
        args.extend(["--xray", x.to_str().unwrap()]);
    }
    args.extend(["--out", case.to_str().unwrap()]);
    let said = ok(&args);
    assert!(said.contains("wrote"), "{said}");
    let mut text = std::fs::read_to_string(&case).unwrap();
    assert!(text.contains("positioner = {"), "{text}");
    // The shutter leaves columns 3..=126, rows 2..=127: a mask was written and named.
    assert!(text.contains("_mask.png"), "{text}");
    text.push_str(&format!(
        "\n[truth]\ntranslation_mm = [{}, {}, {}]\nrotation_deg = [{}, {}, {}]\n",
        TRUTH[0], TRUTH[1], TRUTH[2], TRUTH[3], TRUTH[4], TRUTH[5]
    ));
    std::fs::write(&case, text).unwrap();
    let out = dir.join(format!("{name}_result"));
    ok(&[
        "register",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let result = read_json(&out.join("result.json"));
    let tre = result["result"]["final_tre_mm"].as_f64().unwrap();
    eprintln!("{name}: final mTRE {tre:.4} mm");
    tre
}

#[test]
fn ap_and_lateral_dicom_views_register_back_to_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    // AP: the detector posterior (180), the source anterior; lateral: the detector at the
    // patient's left (LAO 90).
    let tre = round_trip(dir.path(), "aplat", [(180.0, 0.0, "dx"), (90.0, 0.0, "xa")]);
    assert!(tre < 0.5, "final mTRE {tre} mm");
}

#[test]
fn oblique_dicom_views_register_back_to_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let tre = round_trip(
        dir.path(),
        "oblique",
        [(30.0, 20.0, "xa"), (-60.0, 0.0, "xa")],
    );
    assert!(tre < 0.5, "final mTRE {tre} mm");
}

/// A DRR of transmitted intensity (`--intensity-i0`) written as DICOM states what it holds:
/// PixelIntensityRelationship LIN +1 (detector counts), read back as `raw`, while a line
/// integral's file says LOG and reads back as `line-integral`.
#[test]
fn a_dicom_drr_states_its_intensity_model() {
    let dir = tempfile::tempdir().unwrap();
    let ct = phantom_ct(dir.path());
    for (extra, model) in [
        (&["--intensity-i0", "1000"][..], "intensity model: raw"),
        (&[][..], "intensity model: line-integral"),
    ] {
        let out = dir.path().join("x.dcm");
        dicom_drr(&ct, &out, "850,1020,0,0", "32", "6", extra);
        let info = ok(&["info", out.to_str().unwrap()]);
        assert!(info.contains(model), "{extra:?}: {info}");
    }
}

#[test]
fn case_new_names_each_missing_tag_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ct = phantom_ct(d);
    // A DICOM without positioner tags: write one, then blank them with a header edit.
    let x = d.join("x.dcm");
    dicom_drr(&ct, &x, "800,1200,0,0", "64", "4", &[]);
    let mut bytes = std::fs::read(&x).unwrap();
    // DistanceSourceToPatient (0018,1111), the magnification (0018,1114) that would give it,
    // and PositionerPrimaryAngle (0018,1510) renamed to private tags (0019,....): the file
    // stays valid, the attributes are gone.
    for tag in [
        [0x18u8, 0x00, 0x11, 0x11],
        [0x18, 0x00, 0x14, 0x11],
        [0x18, 0x00, 0x10, 0x15],
    ] {
        let at = bytes.windows(4).position(|w| w == tag).unwrap();
        bytes[at] = 0x19;
    }
    std::fs::write(&x, &bytes).unwrap();
    let case = d.join("c.toml");
    let o = case_new(&ct, &x, &case, &[]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    for needle in [
        "x.dcm",
        "--source-to-patient-mm",
        "DistanceSourceToPatient (0018,1111): missing",
        "PositionerPrimaryAngle (0018,1510): missing",
    ] {
        assert!(e.contains(needle), "{needle}: {e}");
    }
    assert!(!case.exists());
    assert!(std::fs::read_dir(d).unwrap().all(|f| {
        let n = f.unwrap().file_name().to_string_lossy().into_owned();
        !n.ends_with(".png") && !n.contains(".tmp")
    }));
    // A frame past the last, a NaN override: errors too.
    let run = |extra: &[&str]| {
        let mut args = vec!["--source-to-patient-mm", "800", "--primary-deg", "0"];
        args.extend_from_slice(extra);
        case_new(&ct, &x, &case, &args)
    };
    let o = run(&["--frame", "3"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("frame 3"), "{}", stderr(&o));
    // A shutter that leaves nothing visible (outside the image, which `drr` refuses to write:
    // the file is made by the library's writer, as another tool might): refused, nothing
    // written.
    let shut = d.join("shut.dcm");
    let positioner = fluoreg::Positioner::from_camera(
        &fluoreg::CArm::new(800.0, 1200.0, 64, 64, 4.0)
            .camera()
            .unwrap(),
    )
    .unwrap();
    fluoreg_io::write_xray_dicom(
        &shut,
        &fluoreg::Image2::filled(64, 64, 1.0),
        &positioner,
        fluoreg_io::XrayModality::Xa,
        Some(&fluoreg::Shutter::Rectangle {
            left: 100.0,
            right: 120.0,
            upper: 100.0,
            lower: 120.0,
        }),
        fluoreg::IntensityModel::LineIntegral,
    )
    .unwrap();
    let o = case_new(&ct, &shut, &case, &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("visible"), "{}", stderr(&o));
    assert!(!case.exists());
    let o = run(&["--secondary-deg", "nan"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!case.exists());
    // With the overrides the case is written and checks.
    let o = run(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    ok(&["info", case.to_str().unwrap()]);
}

mod real_data {
    use super::*;

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn info_lists_the_chest_radiographs_geometry_tags_and_its_mask() {
        let dir = tempfile::tempdir().unwrap();
        let overlay = dir.path().join("overlay.png");
        let xray = data().join("chest_xray_cr.dcm");
        let o = fluoreg(&[
            "info",
            xray.to_str().unwrap(),
            "--overlay",
            overlay.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let out = String::from_utf8_lossy(&o.stdout);
        for needle in [
            "DistanceSourceToDetector (0018,1110): 1996 mm",
            "DistanceSourceToPatient (0018,1111): missing",
            "PixelSpacing (0028,0030): implausible",
            "CollimatorShape",
            "masked",
        ] {
            assert!(out.contains(needle), "{needle}: {out}");
        }
        assert!(stderr(&o).contains("clipped"), "{}", stderr(&o));
        assert!(overlay.exists());
    }
}

#[test]
fn case_new_sequence_writes_a_sequence_case_that_info_and_track_read() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ct = phantom_ct(d);
    let x = d.join("x.dcm");
    dicom_drr(&ct, &x, "800,1200,0,0", "64", "4", &[]);
    let case = d.join("c.toml");
    let o = case_new(&ct, &x, &case, &["--sequence"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&case).unwrap();
    assert!(text.contains("sequence = \"x.dcm\""), "{text}");
    assert!(!text.contains("\nimage = "), "{text}");
    // fluoreg's DICOM writer states no FrameTime: the rate is left for the user to set.
    assert!(
        text.contains("FrameTime (0018,1063)") && text.contains("# fps = "),
        "{text}"
    );
    let info = ok(&["info", case.to_str().unwrap()]);
    assert!(info.contains("sequence: 1 frames per view"), "{info}");
    let out = d.join("track");
    ok(&[
        "track",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let track = std::fs::read_to_string(out.join("track.jsonl")).unwrap();
    assert_eq!(track.lines().count(), 1);
}
