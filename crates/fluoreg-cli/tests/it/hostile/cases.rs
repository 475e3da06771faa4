//! Case files that could never register: nonsense values, a missing start pose, a CT that
//! attenuates nowhere, sources inside the CT, blank views, shutters outside the image.

use super::*;

#[test]
fn nonsense_in_a_case_file_is_refused_by_info_as_by_register() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = case(d, |t| t);
    let (code, e) = run(&["info", s(&good)]);
    assert_eq!(code, Some(0), "{e}");
    let zero_mask = d.join("zero.png");
    let (code, e) = drr_mu(
        &volume(d),
        &[
            "--detector-px",
            "32",
            "--pixel-mm",
            "4",
            "--pose",
            "0,0,5000,0,0,0",
        ],
        &zero_mask,
    );
    assert_eq!(code, Some(0), "an all-zero DRR as a mask: {e}");
    for (edit, expected) in [
        ("name = \"lateral\"", "name = \"ap\"", "a name no other view has"),
        ("name = \"lateral\"", "name = \"../../escape\"", "not starting with '.'"),
        ("pixel_spacing_mm = [4.0, 4.0]\ncarm = { sid_mm = 850.0, sdd_mm = 1020.0, primary_deg = 90.0 }",
         "pixel_spacing_mm = [1e30, 1e30]\ncarm = { sid_mm = 850.0, sdd_mm = 1020.0, primary_deg = 90.0 }",
         "pixel_spacing_mm[0]"),
        ("translation_mm = [0.0, 0.0, 0.0]", "translation_mm = [1e9, 0.0, 0.0]", "projects onto view"),
        ("image = \"lat.tif\"", "image = \"lat.tif\"\nmask = \"zero.png\"", "keeps at least one pixel"),
        ("image = \"lat.tif\"", "image = \"zero.png\"", "some contrast"),
        ("values = \"mu\"", "values = \"hu\"\nmin_hu = nan", "min_hu"),
    ]
    .map(|(a, b, c)| ((a, b), c))
    {
        let (from, to) = edit;
        let c = case(d, |t| {
            assert!(t.contains(from), "{from}");
            t.replacen(from, to, 1)
        });
        for command in ["info", "register"] {
            let out = d.join("r");
            let (code, e) = run(&[command, s(&c), "--out", s(&out)][..if command == "info" { 2 } else { 4 }]);
            assert_eq!(code, Some(1), "{command} {to}: {e}");
            assert!(e.contains("case.toml") && e.contains(expected), "{command} {to}: {e}");
            assert!(!out.join("result.json").exists(), "{to}");
        }
    }
}

#[test]
fn a_case_without_a_start_pose_is_shown_by_info_registered_and_refused_with_a_pose() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let pose = "translation_mm = [0.0, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.0]\n";
    let global = case(d, |t| {
        assert!(t.contains(pose));
        t.replace(
            pose,
            "search = \"global\"\n[start.region]\ntilt_deg = 30.0\nroll_deg = [-90.0, 90.0]\n",
        )
    });
    let o = fluoreg(&["info", s(&global)]);
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &stderr(&o);
    assert!(o.status.success(), "{text}");
    assert!(
        text.contains("global search, no start pose") && text.contains("30 degrees"),
        "{text}"
    );
    let out = d.join("out");
    let (code, e) = run(&["register", s(&global), "--out", s(&out)]);
    assert_eq!(code, Some(0), "{e}");
    let report = crate::common::read_json(&out.join("result.json"));
    assert_eq!(report["start_search"], "global");
    assert_eq!(report["region"]["tilt_deg"], 30.0);
    assert!(
        report.get("initial_params_user").is_none(),
        "no start pose is read"
    );
    assert!(!report["result"]["global"]["candidates"]
        .as_array()
        .unwrap()
        .is_empty());
    assert!(
        !out.join("ap_initial_drr.png").exists(),
        "no start, no start picture"
    );
    // The case has no pose to start from locally; region flags need a search.
    let (code, e) = run(&["register", s(&global), "--start", "local", "--out", s(&out)]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("needs a start pose"), "{e}");
    let posed = case(d, |t| t);
    let (code, e) = run(&[
        "register",
        s(&posed),
        "--region-tilt-deg",
        "20",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, Some(2), "{e}");
    // A pose beside search = "global" is refused, naming the table.
    let both = case(d, |t| {
        t.replace(pose, &format!("{pose}search = \"global\"\n"))
    });
    let (code, e) = run(&["info", s(&both)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("[start]") && e.contains("takes no pose"), "{e}");
}

#[test]
fn a_ct_that_is_all_air_after_min_hu_is_refused_by_info_and_register() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The volume read as HU with every voxel below min_hu: nothing attenuates.
    let c = case(d, |t| {
        t.replace("values = \"mu\"\n", "values = \"hu\"\nmin_hu = 1e9\n")
    });
    for command in ["info", "register"] {
        let out = d.join(format!("out-{command}"));
        let (code, e) =
            run(&[command, s(&c), "--out", s(&out)][..if command == "info" { 2 } else { 4 }]);
        assert_eq!(code, Some(1), "{command}: {e}");
        assert!(
            e.contains("min_hu") && e.contains("attenuates"),
            "{command}: {e}"
        );
        assert!(!out.join("result.json").exists(), "{command}: no result");
    }
}

/// Geometry no X-ray has or that shows nothing (issue 39's decisions): a source inside the
/// CT is refused by `drr`, `simulate` and case files; a DRR that shows no CT is written with a
/// warning naming the pose and the share of pixels; `simulate` refuses such a view and writes
/// nothing; a shutter outside the image is refused.
#[test]
fn sources_inside_the_ct_blank_views_and_shutters_outside_the_image_are_caught() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    // The AP source is 850 mm posterior of the isocentre: a CT moved there holds it.
    let (code, e) = drr_mu(&vol, &["--pose", "0,-850,0,0,0,0"], &d.join("in.tif"));
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--pose") && e.contains("inside its box"), "{e}");
    assert!(!d.join("in.tif").exists());
    let (code, e) = drr_mu(&vol, &["--pose", "1e6,0,0,0,0,0"], &d.join("far.tif"));
    assert_eq!(code, Some(0), "{e}");
    assert!(
        e.contains("warning") && e.contains("0.0 % of the pixels") && e.contains("1000000"),
        "{e}"
    );
    for pose in ["0,-850,0,0,0,0", "5000,0,0,0,0,0"] {
        let out = d.join(format!("sim{pose}"));
        let (code, e) = run(&[
            "simulate",
            "--pose",
            pose,
            "--detector-px",
            "32",
            "--out",
            s(&out),
        ]);
        assert_eq!(code, Some(2), "{pose}: {e}");
        assert!(e.contains("--pose"), "{e}");
        assert!(!out.exists(), "{pose}: a refused simulation writes nothing");
    }
    let c = case(d, |t| {
        t.replace(
            "translation_mm = [0.0, 0.0, 0.0]",
            "translation_mm = [0.0, -850.0, 0.0]",
        )
    });
    let (code, e) = run(&["info", s(&c)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("case.toml") && e.contains("inside its box"),
        "{e}"
    );
    let (code, e) = drr_mu(
        &vol,
        &["--detector-px", "64", "--shutter", "1,65,1,64"],
        &d.join("shutter.dcm"),
    );
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--shutter") && e.contains("64 x 64 px"), "{e}");
    assert!(!d.join("shutter.dcm").exists());
}
