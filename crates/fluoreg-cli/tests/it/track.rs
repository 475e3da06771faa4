//! `fluoreg simulate --motion` and `fluoreg track`: sequences with a known motion followed
//! frame by frame, from another folder, live with `--follow`, and sequences that do not pair.

use std::path::Path;
use std::process::{Command, Stdio};

use crate::common::{fluoreg, read_json, stderr};

/// A small biplane sequence (96 px of 3 mm, DRRs with 1 % noise) of `frames` frames at 10 fps
/// with breathing and a drift, into `out`.
fn simulate(out: &Path, frames: usize) {
    let o = fluoreg(&[
        "simulate",
        "--out",
        out.to_str().unwrap(),
        "--motion",
        "breathing:8:3:0.2,drift:2:0:0",
        "--frames",
        &frames.to_string(),
        "--fps",
        "10",
        "--detector-px",
        "96",
        "--pixel-mm",
        "3",
        "--drr-noise",
        "0.01",
        "--pose",
        "2,-1,1,1,0,-1",
        "--start",
        "4,-3,2,2,1,0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

fn lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn a_simulated_breathing_sequence_is_tracked_from_another_folder_with_every_output() {
    let dir = tempfile::tempdir().unwrap();
    simulate(&dir.path().join("seq"), 8);
    let truth = std::fs::read_to_string(dir.path().join("seq/truth.jsonl")).unwrap();
    assert_eq!(truth.lines().count(), 8);
    // Run from another folder, with relative paths.
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir(&elsewhere).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(["track", "../seq/case.toml", "--out", "../out"])
        .current_dir(&elsewhere)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("out");
    let frames = lines(&out.join("track.jsonl"));
    assert_eq!(frames.len(), 8);
    assert_eq!(frames[0]["status"], "registered");
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f["frame"], k);
        assert!(f["verdict"].is_string(), "frame {k} without a verdict");
        let tre = f["tre_mm"].as_f64().unwrap();
        assert!(tre < 1.0, "frame {k}: {tre} mm");
        if k > 0 {
            assert_eq!(f["status"], "tracked");
            assert_ne!(f["verdict"], "failed");
            assert!(f["drrs_per_view"].as_u64().unwrap() <= 21);
            assert!(f["prediction_tre_mm"].as_f64().is_some());
        }
    }
    let csv = std::fs::read_to_string(out.join("track.csv")).unwrap();
    assert_eq!(csv.lines().count(), 9);
    assert!(csv.starts_with("frame,time_s,status"));
    let summary = read_json(&out.join("track_summary.json"));
    assert_eq!(summary["frames"], 8);
    assert_eq!(summary["tracked"], 7);
    for stem in ["track_translation", "track_rotation"] {
        for ext in ["png", "svg"] {
            assert!(out.join(format!("{stem}.{ext}")).is_file(), "{stem}.{ext}");
        }
    }
    // The overlays are animated PNGs: an acTL chunk before the image data.
    let apng = std::fs::read(out.join("ap_overlay.png")).unwrap();
    let actl = apng.windows(4).position(|w| w == b"acTL").unwrap();
    let idat = apng.windows(4).position(|w| w == b"IDAT").unwrap();
    assert!(actl < idat);
    assert!(stderr(&o).contains("8 frames: 7 tracked"), "{}", stderr(&o));
}

#[test]
fn sequences_of_different_lengths_are_refused_with_both_counts() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    simulate(&seq, 3);
    std::fs::remove_file(seq.join("lateral/frame_0002.tif")).unwrap();
    for command in ["info", "track"] {
        let case = seq.join("case.toml");
        let out = dir.path().join("out");
        let mut args = vec![command, case.to_str().unwrap()];
        if command == "track" {
            args.extend(["--out", out.to_str().unwrap()]);
        }
        let o = fluoreg(&args);
        assert_eq!(o.status.code(), Some(1), "{command}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains("ap has 3") && e.contains("lateral has 2") && e.contains("case.toml"),
            "{e}"
        );
    }
}

#[test]
fn a_case_of_single_images_and_realtime_without_a_rate_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let one = dir.path().join("one");
    let o = fluoreg(&[
        "simulate",
        "--out",
        one.to_str().unwrap(),
        "--detector-px",
        "64",
        "--pixel-mm",
        "4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("out");
    let o = fluoreg(&[
        "track",
        one.join("case.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("single images"), "{}", stderr(&o));
    let seq = dir.path().join("seq");
    simulate(&seq, 2);
    let case = std::fs::read_to_string(seq.join("case.toml")).unwrap();
    std::fs::write(seq.join("case.toml"), case.replace("fps = 10.0\n", "")).unwrap();
    let o = fluoreg(&[
        "track",
        seq.join("case.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--realtime",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("fps"), "{}", stderr(&o));
    let o = fluoreg(&[
        "track",
        seq.join("case.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--rays",
        "10",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("rays_per_view"), "{}", stderr(&o));
    // The track written into a sequence's folder would add frames to it: refused.
    let inside = seq.join("ap").join("track");
    let o = fluoreg(&[
        "track",
        seq.join("case.toml").to_str().unwrap(),
        "--out",
        inside.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("sequence folder") && !inside.exists(),
        "{}",
        stderr(&o)
    );
    // A truth file that skips a frame names its file and line.
    let truth = std::fs::read_to_string(seq.join("truth.jsonl")).unwrap();
    let second = truth
        .lines()
        .nth(1)
        .unwrap()
        .replace("\"frame\":1", "\"frame\":5");
    std::fs::write(
        seq.join("truth.jsonl"),
        format!("{}\n{second}\n", truth.lines().next().unwrap()),
    )
    .unwrap();
    let o = fluoreg(&["info", seq.join("case.toml").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("truth.jsonl") && stderr(&o).contains("line 2"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn follow_tracks_frames_written_after_it_started_in_order_until_the_end_marker() {
    let dir = tempfile::tempdir().unwrap();
    let staged = dir.path().join("staged");
    simulate(&staged, 6);
    // The live folder starts with the first frame of each view; the rest arrive later,
    // renamed into place one frame at a time, then the end marker.
    let live = dir.path().join("live");
    std::fs::create_dir(&live).unwrap();
    for name in ["case.toml", "truth.jsonl", "phantom.nii"] {
        std::fs::copy(staged.join(name), live.join(name)).unwrap();
    }
    for view in ["ap", "lateral"] {
        std::fs::create_dir(live.join(view)).unwrap();
        std::fs::copy(
            staged.join(view).join("frame_0000.tif"),
            live.join(view).join("frame_0000.tif"),
        )
        .unwrap();
    }
    let out = dir.path().join("out");
    let child = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args([
            "track",
            live.join("case.toml").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--follow",
            "--idle-timeout-s",
            "60",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    for k in 1..6 {
        for view in ["ap", "lateral"] {
            let name = format!("frame_{k:04}.tif");
            let tmp = live.join(view).join(format!("{name}.part"));
            std::fs::copy(staged.join(view).join(&name), &tmp).unwrap();
            std::fs::rename(&tmp, live.join(view).join(&name)).unwrap();
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    std::fs::write(live.join("ap").join("END"), b"").unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let printed: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(printed.len(), 6, "{printed:?}");
    for (k, f) in printed.iter().enumerate() {
        assert_eq!(f["frame"], k);
        assert!(f["tre_mm"].as_f64().unwrap() < 1.0, "{f}");
    }
    assert_eq!(lines(&out.join("track.jsonl")).len(), 6);
}

#[test]
fn the_tracking_protocol_records_every_frame_and_counts_a_jump_as_lost_then_recovered() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let o = fluoreg(&[
        "experiment",
        "tracking",
        "--runs",
        "2",
        "--frames",
        "8",
        "--fps",
        "10",
        "--jump-mm",
        "20",
        "--jump-at-s",
        "0.35",
        "--noise",
        "0.02",
        "--phantom-dims",
        "64",
        "--phantom-voxel-mm",
        "3",
        "--detector-px",
        "96",
        "--pixel-mm",
        "3",
        "--levels",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let frames = lines(&out.join("frames.jsonl"));
    // 2 sequences x 2 optimisers (mrf, simplex) x 8 frames.
    assert_eq!(frames.len(), 32);
    for f in &frames {
        assert!(
            f["verdict"].is_string() && f["latency_ms"].as_f64().is_some(),
            "{f}"
        );
        // The jump's frame (t = 0.4 s) is never reported tracked and ok.
        if f["frame"] == 4 {
            assert!(f["lost"] == true || f["status"] != "tracked", "{f}");
            assert_ne!(f["verdict"], "ok", "{f}");
        }
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("| mrf |") && summary.contains("| simplex |"),
        "{summary}"
    );
    assert!(summary.contains("2 of 2"), "{summary}");
    assert!(out.join("tracking_error.svg").is_file());
}
