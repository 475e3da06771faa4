//! `fluoreg bench`.

use std::process::Command;

use crate::common::{fluoreg, stderr};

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

#[test]
fn bench_drr_refuses_bad_counts_and_steps_before_reading_anything() {
    for args in [
        &["bench", "drr", "--detector", "0"][..],
        &["bench", "drr", "--detector", "5000"],
        &["bench", "drr", "--threads", "0"],
        &["bench", "drr", "--steps", "0.5,-1"],
        &["bench", "drr", "--steps", "nan"],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
            .args(args)
            .env_remove("FLUOREG_DATA")
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            !stderr(&o).contains("FLUOREG_DATA"),
            "{args:?}: {}",
            stderr(&o)
        );
    }
}
