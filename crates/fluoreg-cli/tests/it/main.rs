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

/// A tiny experiment (32^3 phantom of 6 mm, 40 x 40 px, one level): seconds per run.
fn tiny_experiment(out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "experiment",
        "two-view",
        "--runs",
        "6",
        "--seed",
        "5",
        "--phantom-dims",
        "32",
        "--phantom-voxel-mm",
        "6",
        "--detector-px",
        "40",
        "--pixel-mm",
        "6.4",
        "--levels",
        "1",
        "--labels",
        "3",
        "--threads",
        "1",
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

/// The runs of an experiment folder without their wall times, sorted.
fn runs_without_times(dir: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("runs.jsonl")).unwrap();
    let mut runs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("wall_s");
            v
        })
        .collect();
    runs.sort_by_key(|v| (v["run"].as_u64(), v["optimizer"].as_str().map(String::from)));
    runs
}

/// summary.json without the time fields.
fn summary_without_times(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    for o in v["optimizers"].as_array_mut().unwrap() {
        o.as_object_mut().unwrap().remove("median_wall_s");
    }
    v
}

#[test]
fn a_killed_and_resumed_experiment_gives_the_uninterrupted_summary() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let o = fluoreg(
        &tiny_experiment(&whole, &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("| mrf | 6 |") && stdout.contains("| simplex | 6 |"),
        "{stdout}"
    );
    for f in [
        "tre_scatter.png",
        "tre_scatter.svg",
        "tre_scatter_successes.svg",
        "success_by_bin.png",
    ] {
        assert!(whole.join(f).is_file(), "{f}");
    }
    assert_eq!(runs_without_times(&whole).len(), 12);

    // Kill a second run of the same experiment once its first registration is on disk.
    let killed = dir.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(tiny_experiment(&killed, &[]))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let runs = killed.join("runs.jsonl");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while std::fs::read_to_string(&runs).map_or(0, |t| t.lines().count()) < 1 {
        assert!(std::time::Instant::now() < deadline, "no run finished");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let kept = std::fs::read_to_string(&runs).unwrap().lines().count();
    assert!(
        !killed.join("summary.json").exists(),
        "killed before the summary"
    );

    // Without --resume the folder is refused, untouched.
    let o = fluoreg(
        &tiny_experiment(&killed, &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));
    // With other settings, --resume is refused.
    let o = fluoreg(
        &tiny_experiment(&killed, &["--resume", "--noise", "0.1"])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("other settings"), "{}", stderr(&o));

    let o = fluoreg(
        &tiny_experiment(&killed, &["--resume"])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("{} registrations to do", 12 - kept)),
        "kept {kept}: {}",
        stderr(&o)
    );
    assert_eq!(runs_without_times(&killed), runs_without_times(&whole));
    assert_eq!(
        summary_without_times(&killed),
        summary_without_times(&whole)
    );

    // Two shards, merged, are the whole experiment too.
    let shards: Vec<_> = (1..=2)
        .map(|i| dir.path().join(format!("shard{i}")))
        .collect();
    for (i, shard) in shards.iter().enumerate() {
        let spec = format!("{}/2", i + 1);
        let o = fluoreg(
            &tiny_experiment(shard, &["--shard", &spec])
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(runs_without_times(shard).len(), 6);
    }
    let merged = dir.path().join("merged");
    let o = fluoreg(&[
        "experiment",
        "merge",
        shards[0].to_str().unwrap(),
        shards[1].to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(runs_without_times(&merged), runs_without_times(&whole));
    assert_eq!(
        summary_without_times(&merged),
        summary_without_times(&whole)
    );
    // Shards of different experiments (here: another seed) do not merge.
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::copy(shards[1].join("runs.jsonl"), other.join("runs.jsonl")).unwrap();
    let manifest = std::fs::read_to_string(shards[1].join("experiment.json")).unwrap();
    assert!(manifest.contains("\"seed\": 5"), "{manifest}");
    std::fs::write(
        other.join("experiment.json"),
        manifest.replace("\"seed\": 5", "\"seed\": 6"),
    )
    .unwrap();
    let o = fluoreg(&[
        "experiment",
        "merge",
        shards[0].to_str().unwrap(),
        other.to_str().unwrap(),
        "--out",
        dir.path().join("bad").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("differ"), "{}", stderr(&o));
}

/// `FLUOREG_DATA`, or `None` with a note that the test was skipped.
fn data(test: &str) -> Option<std::path::PathBuf> {
    match std::env::var_os("FLUOREG_DATA") {
        Some(d) => Some(std::path::PathBuf::from(d)),
        None => {
            eprintln!("{test}: skipped (set FLUOREG_DATA to the shared data folder)");
            None
        }
    }
}

#[test]
fn drrs_of_the_chest_ct_at_a_known_pose_register_back_from_a_case_file() {
    let Some(data) = data("drrs_of_the_chest_ct_at_a_known_pose_register_back_from_a_case_file")
    else {
        return;
    };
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
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    let initial = r["truth"]["initial_tre_mm"].as_f64().unwrap();
    let tre = r["truth"]["final_tre_mm"].as_f64().unwrap();
    assert!(initial > 5.0, "{initial}");
    assert!(tre < 1.0, "final TRE {tre} mm");
    let found = r["result"]["found_params_user"].as_array().unwrap();
    assert!((found[0].as_f64().unwrap() - 4.0).abs() < 1.0, "{found:?}");
    assert!(out.join("overlay_lateral_found.png").is_file());
}

#[test]
fn bad_inputs_give_errors_naming_the_file_and_field_and_leave_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let run = |args: &[&str]| {
        let o = fluoreg(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        stderr(&o)
    };
    // A truncated .nii.gz.
    let vol = d.join("v.mha");
    let header = "ObjectType = Image\nNDims = 3\nDimSize = 4 4 4\nElementSpacing = 2 2 2\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n";
    let mut bytes = header.as_bytes().to_vec();
    bytes.extend((0..64).flat_map(|v| (v as f32 * 0.01).to_le_bytes()));
    std::fs::write(&vol, &bytes).unwrap();
    let o = fluoreg(&["info", vol.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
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
    // A singular projection matrix; the output is not written.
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

#[test]
fn one_view_and_capture_range_protocols_write_their_plots() {
    let dir = tempfile::tempdir().unwrap();
    for (protocol, plot) in [
        ("one-view", "pe_scatter.svg"),
        ("capture-range", "success_by_bin.svg"),
    ] {
        let out = dir.path().join(protocol);
        let mut args = tiny_experiment(&out, &["--optimizers", "simplex"]);
        args[1] = protocol.to_string();
        args[3] = "4".into(); // --runs
        let o = fluoreg(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{protocol}: {}", stderr(&o));
        assert!(out.join(plot).is_file(), "{protocol}: {plot}");
        let runs = runs_without_times(&out);
        assert_eq!(runs.len(), 4);
        // One-view records one PE per view; capture-range starts in bins 0-2, 2-4, 4-6, 6-8 mm.
        let views = if protocol == "one-view" { 1 } else { 2 };
        assert_eq!(runs[0]["final_pe_px"].as_array().unwrap().len(), views);
        if protocol == "capture-range" {
            for r in &runs {
                let k = r["run"].as_u64().unwrap() as f64;
                let tre = r["initial_tre_mm"].as_f64().unwrap();
                assert!(
                    tre >= 2.0 * k - 1e-6 && tre <= 2.0 * k + 2.0 + 1e-6,
                    "{k}: {tre}"
                );
            }
        }
    }
}
