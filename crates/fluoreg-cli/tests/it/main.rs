//! Integration tests of the `fluoreg` binary: real runs, checked through their outputs.

use std::path::Path;
use std::process::{Command, Output};

fn fluoreg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(args)
        .output()
        .expect("the fluoreg binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn demo_writes_pictures_and_a_result_file_scripts_can_read() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = fluoreg(&[
        "demo",
        "--optimizer",
        "simplex",
        "--seed",
        "4",
        "--metric",
        "grad-diff",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("simplex") && stdout.contains("mm"),
        "{stdout}"
    );
    assert!(
        stderr(&o).contains("level 3/3"),
        "progress is shown: {}",
        stderr(&o)
    );
    for f in [
        "target_ap.png",
        "target_lateral.png",
        "drr_ap_initial.png",
        "drr_lateral_simplex.png",
        "overlay_ap_initial.png",
        "overlay_lateral_simplex.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    let t = &r["true_world_from_ct"];
    assert_eq!(t.as_array().unwrap().len(), 4);
    assert_eq!(t[3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    assert_eq!(r["settings"]["metric"], "grad-diff");
    let run = &r["runs"][0];
    assert_eq!(run["optimizer"], "simplex");
    for key in ["initial_tre_mm", "final_tre_mm", "final_pe_px", "wall_s"] {
        assert!(run[key].as_f64().unwrap().is_finite(), "{key}");
    }
    assert!(run["drr_count"].as_u64().unwrap() > 0);
    assert_eq!(run["found_world_from_ct"].as_array().unwrap().len(), 4);
    // The registration improved on the start: the demo really registers.
    assert!(run["final_tre_mm"].as_f64().unwrap() < run["initial_tre_mm"].as_f64().unwrap());
    // Only outputs in the folder: no temporary files left behind.
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .starts_with('.')));
}

#[test]
fn bad_arguments_give_clear_errors_and_non_zero_exits() {
    let o = fluoreg(&["demo", "--views", "3"]);
    assert_eq!(o.status.code(), Some(2), "usage error");
    assert!(stderr(&o).contains("--views"), "{}", stderr(&o));

    let o = fluoreg(&["demo", "--metric", "local-ncc:4"]);
    assert_eq!(o.status.code(), Some(2), "usage error");
    assert!(stderr(&o).contains("odd PATCH"), "{}", stderr(&o));

    let o = fluoreg(&["demo", "--labels", "4"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("labels") && stderr(&o).contains("odd"),
        "{}",
        stderr(&o)
    );

    let o = fluoreg(&["demo", "--noise", "2"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--noise") && stderr(&o).contains("[0, 1]"));

    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let o = fluoreg(&["demo", "--out", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("a-file"), "{}", stderr(&o));
    assert!(Path::new(&file).is_file(), "the file is untouched");
}

#[test]
fn the_robustness_study_prints_a_table_and_writes_every_run() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("study.json");
    let o = fluoreg(&[
        "study",
        "robustness",
        "--labels",
        "3",
        "--alphas",
        "0.5",
        "--runs",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("| 3 | 0.5 | "), "{stdout}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let run = &r["settings"][0]["runs"][0];
    assert!(run["final_tre_mm"].as_f64().unwrap().is_finite());
    assert!(run["drr_count"].as_u64().unwrap() > 0);

    let o = fluoreg(&["study", "robustness", "--labels", "4"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--labels"), "{}", stderr(&o));
}

#[test]
fn bench_drr_without_a_volume_says_what_is_missing() {
    let o = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(["bench", "drr"])
        .env_remove("FLUOREG_DATA")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("FLUOREG_DATA"), "{}", stderr(&o));
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("not-a-ct.nii");
    std::fs::write(&bogus, b"hello").unwrap();
    let o = fluoreg(&["bench", "drr", "--volume", bogus.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("not-a-ct.nii"), "{}", stderr(&o));
}
