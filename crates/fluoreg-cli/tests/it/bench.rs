//! `fluoreg bench`.

use std::process::Command;

use crate::common::{fluoreg, stderr};

/// Without `--volume` and `FLUOREG_DATA` the bench times the built-in phantom, and says so;
/// a file that is not a volume is named in the error.
#[test]
fn bench_drr_without_data_times_the_phantom_and_names_a_bad_volume() {
    let o = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args([
            "bench",
            "drr",
            "--detector",
            "32",
            "--repeats",
            "1",
            "--threads",
            "1",
            "--defaults",
        ])
        .env_remove("FLUOREG_DATA")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("the built-in phantom (256 x 256 x 256"),
        "{out}"
    );
    assert!(out.contains("trilinear") && out.contains("siddon"), "{out}");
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
        &["bench", "drr", "--primary", "nan"],
        &["bench", "drr", "--primary", "-inf"],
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

/// `--only` times the renderers whose names contain its text, in both tables: the sparse and
/// batch table's rows too, and none of that table when no row's name matches.
#[test]
fn bench_drr_only_picks_rows_in_both_tables() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let o = fluoreg(&[
        "simulate",
        "--out",
        out.to_str().unwrap(),
        "--detector-px",
        "32",
        "--pixel-mm",
        "8",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let volume = out.join("phantom.nii");
    let bench = |only: &str| {
        let o = fluoreg(&[
            "bench",
            "drr",
            "--volume",
            volume.to_str().unwrap(),
            "--detector",
            "16",
            "--threads",
            "1",
            "--repeats",
            "1",
            "--only",
            only,
        ]);
        assert!(o.status.success(), "{only}: {}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let table = bench("siddon");
    assert!(table.contains("| siddon scalar | 1 |"), "{table}");
    assert!(table.contains("| 16^2 | siddon | 1 |"), "{table}");
    assert!(
        !table.contains("trilinear scalar") && !table.contains("| trilinear |"),
        "{table}"
    );
    let table = bench("siddon scalar");
    assert!(table.contains("| siddon scalar | 1 |"), "{table}");
    assert!(!table.contains("1/16 sample"), "{table}");
}
