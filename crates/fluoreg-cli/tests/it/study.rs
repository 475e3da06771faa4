//! `fluoreg study` and `fluoreg bench`.

use std::process::Command;

use crate::common::{fluoreg, read_json, stderr};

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
    let r: serde_json::Value = read_json(&json);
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
