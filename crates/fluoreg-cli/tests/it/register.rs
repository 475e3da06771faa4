//! `fluoreg register`, `drr` and `info` on case files and real data.

use std::path::{Path, PathBuf};

use crate::common::{fluoreg, stderr};

/// The MetaImage header of a 4^3 float volume of 2 mm voxels.
const HEADER: &str = "ObjectType = Image\nNDims = 3\nDimSize = 4 4 4\nElementSpacing = 2 2 2\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n";

/// A valid 4^3 volume, `dir/v.mha`.
fn small_volume(d: &Path) -> PathBuf {
    let vol = d.join("v.mha");
    let mut bytes = HEADER.as_bytes().to_vec();
    bytes.extend((0..64).flat_map(|v| (v as f32 * 0.01).to_le_bytes()));
    std::fs::write(&vol, &bytes).unwrap();
    let o = fluoreg(&["info", vol.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    vol
}

/// Run a command that must fail with exit code 1; its stderr.
fn refused(args: &[&str]) -> String {
    let o = fluoreg(args);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
    stderr(&o)
}

#[test]
fn bad_volume_and_image_files_give_errors_naming_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = refused;
    let header = HEADER;
    small_volume(d);
    let gz = d.join("t.nii.gz");
    std::fs::write(&gz, [0x1f, 0x8b, 8, 0, 0, 0, 0, 0, 0, 3, 1, 2, 3]).unwrap();
    assert!(run(&["info", gz.to_str().unwrap()]).contains("t.nii.gz"));
    // Zero and negative spacing; NaN voxels.
    for (name, text, field) in [
        (
            "zero.mha",
            header.replace("2 2 2", "2 0 2"),
            "ElementSpacing",
        ),
        (
            "neg.mha",
            header.replace("2 2 2", "2 2 -1"),
            "ElementSpacing",
        ),
        (
            "type.mha",
            header.replace("MET_FLOAT", "MET_FLOAT_ARRAY"),
            "ElementType",
        ),
    ] {
        let p = d.join(name);
        let mut b = text.into_bytes();
        b.extend((0..64).flat_map(|v| (v as f32).to_le_bytes()));
        std::fs::write(&p, b).unwrap();
        let e = run(&["info", p.to_str().unwrap()]);
        assert!(e.contains(name) && e.contains(field), "{e}");
    }
    let nan = d.join("nan.mha");
    let mut b = header.as_bytes().to_vec();
    b.extend((0..64).flat_map(|v| if v == 5 { f32::NAN } else { 0.0 }.to_le_bytes()));
    std::fs::write(&nan, b).unwrap();
    assert!(run(&["info", nan.to_str().unwrap()]).contains("voxel (1, 1, 0)"));
    // A non-image file.
    let txt = d.join("notes.txt");
    std::fs::write(&txt, "not an image").unwrap();
    assert!(run(&["info", txt.to_str().unwrap()]).contains("notes.txt"));
}

#[test]
fn a_singular_projection_matrix_is_refused_and_no_drr_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = refused;
    let vol = small_volume(d);
    let p = d.join("p.txt");
    std::fs::write(&p, "1 0 0 0\n2 0 0 0\n0 0 0 1\n").unwrap();
    let out = d.join("drr.tif");
    let e = run(&[
        "drr",
        "--volume",
        vol.to_str().unwrap(),
        "--projection",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("p.txt") && e.contains("non-singular"), "{e}");
    assert!(!out.exists());
}

#[test]
fn bad_case_files_name_the_case_the_table_and_the_field_and_leave_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = refused;
    let vol = small_volume(d);
    // Case files: a typo in a key, a missing file, an image whose size disagrees with the
    // geometry.
    let img = d.join("img.tif");
    let o = fluoreg(&[
        "drr",
        "--volume",
        vol.to_str().unwrap(),
        "--detector-px",
        "32",
        "--pixel-mm",
        "2",
        "--out",
        img.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let case = |body: &str| {
        let c = d.join("case.toml");
        std::fs::write(
            &c,
            format!("[volume]\npath = \"v.mha\"\nvalues = \"mu\"\n{body}"),
        )
        .unwrap();
        c
    };
    let view = "[[view]]\nimage = \"img.tif\"\npixel_spacing_mm = [2.0, 2.0]\ncarm = { sid_mm = 850.0, sdd_mm = 1020.0 }\n";
    let c = case(view);
    let o = fluoreg(&["info", c.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c = case(&view.replace("sdd_mm", "sdd_nm"));
    let e = run(&[
        "register",
        c.to_str().unwrap(),
        "--out",
        d.join("r").to_str().unwrap(),
    ]);
    assert!(e.contains("case.toml") && e.contains("sdd_nm"), "{e}");
    assert!(!d.join("r").join("result.json").exists());
    let c = case(&view.replace("img.tif", "missing.tif"));
    let e = run(&["info", c.to_str().unwrap()]);
    assert!(
        e.contains("missing.tif") && e.contains("[[view]] 1 image"),
        "{e}"
    );
    let c = case(&format!("{view}detector_px = [64, 64]\n"));
    let e = run(&["info", c.to_str().unwrap()]);
    assert!(e.contains("detector_px") && e.contains("32 x 32"), "{e}");
    let c = case("");
    assert!(run(&["info", c.to_str().unwrap()]).contains("view"));
}

mod real_data {
    use crate::common::{data, fluoreg, read_json, stderr};

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn drrs_of_the_chest_ct_at_a_known_pose_register_back_from_a_case_file() {
        let data = data();
        let dir = tempfile::tempdir().unwrap();
        let ct = data.join("chest_ct.nii.gz");
        let pose = "4,-3,5,2,-1.5,3";
        // AP as float TIFF, lateral as MHA (which records its pixel spacing).
        for (out, primary) in [("ap.tif", "0"), ("lateral.mha", "90")] {
            let o = fluoreg(&[
                "drr",
                "--volume",
                ct.to_str().unwrap(),
                "--pose",
                pose,
                "--primary-deg",
                primary,
                "--detector-px",
                "128",
                "--pixel-mm",
                "3",
                "--out",
                dir.path().join(out).to_str().unwrap(),
            ]);
            assert!(o.status.success(), "{}", stderr(&o));
        }
        let case = dir.path().join("case.toml");
        std::fs::write(
            &case,
            format!(
                r#"
    [volume]
    path = "{}"
    [[view]]
    name = "ap"
    image = "ap.tif"
    pixel_spacing_mm = [3.0, 3.0]
    carm = {{ sid_mm = 850.0, sdd_mm = 1020.0 }}
    [[view]]
    name = "lateral"
    image = "lateral.mha"
    carm = {{ sid_mm = 850.0, sdd_mm = 1020.0, primary_deg = 90.0 }}
    [truth]
    translation_mm = [4.0, -3.0, 5.0]
    rotation_deg = [2.0, -1.5, 3.0]
    [method]
    optimizer = "simplex"
    "#,
                ct.display()
            ),
        )
        .unwrap();
        let o = fluoreg(&["info", case.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("case OK"));
        let out = dir.path().join("out");
        let o = fluoreg(&[
            "register",
            case.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let r: serde_json::Value = read_json(&out.join("result.json"));
        let initial = r["result"]["initial_tre_mm"].as_f64().unwrap();
        let tre = r["result"]["final_tre_mm"].as_f64().unwrap();
        assert!(initial > 5.0, "{initial}");
        assert!(tre < 1.0, "final TRE {tre} mm");
        let found = r["result"]["found_params_user"].as_array().unwrap();
        assert!((found[0].as_f64().unwrap() - 4.0).abs() < 1.0, "{found:?}");
        assert!(out.join("overlay_lateral_found.png").is_file());
    }
}
