//! `fluoreg simulate`: realistic radiographs and their case file, registered back; the case
//! file's region of interest.

use crate::common::{fluoreg, read_json, stderr};

#[test]
fn simulated_processed_radiographs_register_back_and_a_region_of_interest_applies() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let o = fluoreg(&[
        "simulate",
        "--out",
        out.to_str().unwrap(),
        "--detector-px",
        "128",
        "--pixel-mm",
        "2",
        "--pose",
        "6,-4,5,3,-2,2",
        "--seed",
        "2",
        "--dicom",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let case = out.join("case.toml");
    let text = std::fs::read_to_string(&case).unwrap();
    assert!(text.contains("intensity = \"processed\"") && text.contains("[truth]"));
    for f in [
        "ap.png",
        "ap_mask.png",
        "lateral.png",
        "phantom.nii",
        "ap.dcm",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // The DICOM copy says what its values are, and where the collimation is.
    let o = fluoreg(&["info", out.join("ap.dcm").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info = String::from_utf8_lossy(&o.stdout).into_owned() + &stderr(&o);
    assert!(
        info.contains("intensity model: processed") && info.contains("ShutterShape"),
        "{info}"
    );
    let result = dir.path().join("reg");
    let o = fluoreg(&[
        "register",
        case.to_str().unwrap(),
        "--out",
        result.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let json = read_json(&result.join("result.json"));
    let run = &json["result"];
    let tre = run["final_tre_mm"].as_f64().unwrap();
    assert!(run["initial_tre_mm"].as_f64().unwrap() > 8.0);
    assert!(tre < 1.0, "final mTRE {tre} mm");
    assert_eq!(run["search"]["at_bound"], false);

    // A region of interest: a box about the head's centre still registers; a box beside the
    // CT is refused, naming the case and the key.
    let boxed = text.replace(
        "values = \"mu\"",
        "values = \"mu\"\nroi_box_mm = [[-60.0, -60.0, -60.0], [60.0, 60.0, 60.0]]",
    );
    assert_ne!(boxed, text);
    let boxed_case = out.join("boxed.toml");
    std::fs::write(&boxed_case, &boxed).unwrap();
    let o = fluoreg(&["info", boxed_case.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let beside = text.replace(
        "values = \"mu\"",
        "values = \"mu\"\nroi_box_mm = [[5000.0, 0.0, 0.0], [6000.0, 10.0, 10.0]]",
    );
    let beside_case = out.join("beside.toml");
    std::fs::write(&beside_case, beside).unwrap();
    let o = fluoreg(&["info", beside_case.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("beside.toml") && e.contains("roi"), "{e}");
}

#[test]
fn bad_simulator_settings_are_usage_errors_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    for (flag, value, field) in [
        ("--kvp", "300", "kvp"),
        // A negative number is a value (refused by its range), not an unknown flag `-8`.
        ("--kvp", "-80", "kvp"),
        ("--scatter-to-primary", "11", "scatter_to_primary"),
        ("--display-lut", "rainbow", "display-lut"),
        // Two views of one name would write one over the other.
        ("--views", "ap:0:0,ap:90:0", "a name no other view has"),
    ] {
        let o = fluoreg(&["simulate", "--out", out.to_str().unwrap(), flag, value]);
        assert_eq!(o.status.code(), Some(2), "{flag}: {}", stderr(&o));
        assert!(stderr(&o).contains(field), "{flag}: {}", stderr(&o));
        assert!(!out.exists(), "{flag}: nothing written");
    }
}
