//! Hostile and nonsensical input: every probe ends in exit 1 or 2 with a message
//! naming the file and the field; no panic, no abort, no hang, nothing half-written.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::common::{fluoreg, stderr};

/// Run `fluoreg` with `args`; its exit code and stderr. A panic or an abort fails the test.
fn run(args: &[&str]) -> (Option<i32>, String) {
    let o = fluoreg(args);
    let e = stderr(&o);
    assert!(
        !e.contains("panicked") && !e.contains("memory allocation"),
        "{args:?}: {e}"
    );
    (o.status.code(), e)
}

/// Run `fluoreg` with `args` under an address-space limit of `gib` GiB (`ulimit -v`).
fn run_limited(gib: u64, args: &[&str]) -> (Option<i32>, String) {
    let script = format!("ulimit -v {}; exec \"$0\" \"$@\"", gib << 20);
    let o = Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_fluoreg"))
        .args(args)
        .output()
        .expect("sh runs");
    let e = stderr(&o);
    assert!(
        !e.contains("panicked") && !e.contains("memory allocation"),
        "{args:?}: {e}"
    );
    (o.status.code(), e)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A 16^3 volume of attenuation values (1/mm) with a bright off-centre block, `dir/v.mha`.
fn volume(dir: &Path) -> PathBuf {
    let path = dir.join("v.mha");
    let mut bytes = b"ObjectType = Image\nNDims = 3\nDimSize = 16 16 16\nElementSpacing = 4 4 4\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n".to_vec();
    for k in 0..16 {
        for j in 0..16 {
            for i in 0..16 {
                let block = (3..9).contains(&i) && (5..12).contains(&j) && (2..10).contains(&k);
                let v: f32 = if block { 0.05 } else { 0.01 };
                bytes.extend(v.to_le_bytes());
            }
        }
    }
    std::fs::write(&path, bytes).unwrap();
    path
}

/// A two-view case of `volume` in `dir` (targets rendered at a small offset), with `edit`
/// applied to its text; the case file's path.
fn case(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let vol = volume(dir);
    for (name, primary) in [("ap.tif", "0"), ("lat.tif", "90")] {
        let (code, e) = run(&[
            "drr",
            "--volume",
            s(&vol),
            "--values",
            "mu",
            "--detector-px",
            "32",
            "--pixel-mm",
            "4",
            "--primary-deg",
            primary,
            "--pose",
            "2,1,0,1,0,0",
            "--out",
            s(&dir.join(name)),
        ]);
        assert_eq!(code, Some(0), "{e}");
    }
    let text = "[volume]\npath = \"v.mha\"\nvalues = \"mu\"\n\
        [[view]]\nname = \"ap\"\nimage = \"ap.tif\"\npixel_spacing_mm = [4.0, 4.0]\n\
        carm = { sid_mm = 850.0, sdd_mm = 1020.0, primary_deg = 0.0 }\n\
        [[view]]\nname = \"lateral\"\nimage = \"lat.tif\"\npixel_spacing_mm = [4.0, 4.0]\n\
        carm = { sid_mm = 850.0, sdd_mm = 1020.0, primary_deg = 90.0 }\n\
        [start]\ntranslation_mm = [0.0, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.0]\n\
        [method]\noptimizer = \"simplex\"\nlevels = 1\n";
    let path = dir.join("case.toml");
    std::fs::write(&path, edit(text.to_string())).unwrap();
    path
}

#[test]
fn overflowing_sizes_are_refused_by_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nrrd = d.join("big.nrrd");
    std::fs::write(
        &nrrd,
        "NRRD0004\ntype: short\ndimension: 3\nsizes: 2305843009213693952 4 4\nencoding: raw\nendian: little\n\n",
    )
    .unwrap();
    let mha = d.join("big.mha");
    std::fs::write(
        &mha,
        "ObjectType = Image\nNDims = 3\nDimSize = 2305843009213693952 4 4\nElementType = MET_SHORT\nElementDataFile = LOCAL\n",
    )
    .unwrap();
    for (file, field) in [(&nrrd, "sizes"), (&mha, "DimSize")] {
        for args in [
            vec!["info", s(file)],
            vec!["drr", "--volume", s(file), "--out", s(&d.join("o.tif"))],
        ] {
            let (code, e) = run(&args);
            assert_eq!(code, Some(1), "{e}");
            assert!(
                e.contains(s(file)) && e.contains(field) && e.contains("voxels"),
                "{e}"
            );
        }
    }
    assert!(!d.join("o.tif").exists());
}

#[cfg(target_os = "linux")]
#[test]
fn a_volume_larger_than_the_memory_is_an_error_not_an_abort() {
    // 1024^3 int16 in a sparse file: within the voxel limit, but its 4 GiB of floats do not
    // fit under a 3 GiB address-space limit (before the check: exit 134, "memory allocation failed").
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("v.raw");
    std::fs::File::create(&raw)
        .unwrap()
        .set_len(2 << 30)
        .unwrap();
    let mhd = dir.path().join("v.mhd");
    std::fs::write(
        &mhd,
        "ObjectType = Image\nNDims = 3\nDimSize = 1024 1024 1024\nElementType = MET_SHORT\nElementDataFile = v.raw\n",
    )
    .unwrap();
    let (code, e) = run_limited(3, &["info", s(&mhd)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("v.raw") && e.contains("not enough memory"),
        "{e}"
    );
}

#[cfg(unix)]
#[test]
fn a_fifo_named_like_a_volume_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    // Each reader would block on a FIFO with no writer (before the check `.mha` hung; so did
    // `.nii`): refused at once, whatever the name says.
    for name in [
        "v.mha", "v.nii", "v.nii.gz", "v.nrrd", "x.png", "x.tif", "x.dcm", "c.toml",
    ] {
        let fifo = dir.path().join(name);
        assert!(Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success());
        let (code, e) = run(&["info", s(&fifo)]);
        assert_eq!(code, Some(1), "{name}: {e}");
        assert!(e.contains(name) && e.contains("FIFO"), "{name}: {e}");
    }
}

#[test]
fn sizes_past_the_limits_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let out = d.join("o.tif");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--detector-px",
        "100000",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("detector size") && e.contains("pixels"), "{e}");
    let (code, e) = run(&[
        "experiment",
        "two-view",
        "--phantom-dims",
        "3000",
        "--out",
        s(&d.join("x")),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("voxels") && !d.join("x").exists(), "{e}");
    let c = case(d, |t| {
        t.replace("levels = 1", "levels = 1\nmrf_labels = 10001")
    });
    let (code, e) = run(&["info", s(&c)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("labels") && e.contains("31"), "{e}");
    let c = case(d, |t| {
        t.replace("levels = 1", "levels = 1\nmetric = \"grad-ncc:1e9\"")
    });
    let (code, e) = run(&["info", s(&c)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("metric") && e.contains("SIGMA"), "{e}");
    // The limits can be raised or lowered by name; a bad name is a usage error.
    let (code, e) = run(&["--limit", "voxels=100", "info", s(&vol)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("the limit `voxels`"), "{e}");
    let (code, e) = run(&["info", s(&vol), "--limit", "voxel=100"]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("voxels, pixels, bytes, labels"), "{e}");
}

#[test]
fn nonsense_in_a_case_file_is_refused_by_info_as_by_register() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = case(d, |t| t);
    let (code, e) = run(&["info", s(&good)]);
    assert_eq!(code, Some(0), "{e}");
    let zero_mask = d.join("zero.png");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&volume(d)),
        "--values",
        "mu",
        "--detector-px",
        "32",
        "--pixel-mm",
        "4",
        "--pose",
        "0,0,5000,0,0,0",
        "--out",
        s(&zero_mask),
    ]);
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
fn overflowing_values_are_errors_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let huge = d.join("huge.mha");
    let mut bytes = b"ObjectType = Image\nNDims = 3\nDimSize = 8 8 8\nElementSpacing = 4 4 4\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n".to_vec();
    bytes.extend((0..512).flat_map(|_| 3e38f32.to_le_bytes()));
    std::fs::write(&huge, bytes).unwrap();
    let out = d.join("o.tif");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&huge),
        "--values",
        "mu",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("huge.mha") && e.contains("too large"), "{e}");
    assert!(!out.exists());
    // Targets near f32's largest value under ssd (once reported as `"cost": null`): either a
    // finite cost in result.json or an error naming the cost, and then no result.
    let c = case(d, |t| {
        t.replace("levels = 1", "levels = 2\nmetric = \"ssd\"")
    });
    let big = d.join("big.mha");
    let mut bytes = b"ObjectType = Image\nNDims = 2\nDimSize = 32 32\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n".to_vec();
    bytes.extend((0..1024).flat_map(|i| ((3.4e38 * (i % 7) as f64 / 6.0) as f32).to_le_bytes()));
    std::fs::write(&big, bytes).unwrap();
    // Stated as line integrals: an image stating nothing would be detected, and this one's
    // seven plateaus left nothing for `processed` once its clipped values are dropped.
    let text = std::fs::read_to_string(&c)
        .unwrap()
        .replace("\"ap.tif\"", "\"big.mha\"\nintensity = \"line-integral\"");
    std::fs::write(&c, text).unwrap();
    let r = d.join("r");
    let (code, e) = run(&["register", s(&c), "--out", s(&r)]);
    if code == Some(0) {
        let result = crate::common::read_json(&r.join("result.json"));
        let cost = &result["result"]["final_cost"];
        assert!(cost.as_f64().is_some_and(f64::is_finite), "{cost}");
    } else {
        assert_eq!(code, Some(1), "{e}");
        assert!(e.contains("cost"), "{e}");
        assert!(!r.join("result.json").exists());
    }
}

#[test]
fn messages_are_clear_and_outputs_are_not_clobbered() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The OS's words once, not twice.
    let missing = d.join("missing.mha");
    let (code, e) = run(&["info", s(&missing)]);
    assert_eq!(code, Some(1), "{e}");
    assert_eq!(e.matches("No such file").count(), 1, "{e}");
    // A named file's error once, after the naming file's context.
    let c = case(d, |t| {
        t.replace("image = \"ap.tif\"", "image = \"gone.tif\"")
    });
    let (_, e) = run(&["info", s(&c)]);
    assert_eq!(e.matches("gone.tif").count(), 1, "{e}");
    // --preview onto --out is refused before anything is rendered.
    let vol = volume(d);
    let out = d.join("o.png");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--out",
        s(&out),
        "--preview",
        s(&out),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(!out.exists());
    // A folder given as an image says so.
    let c = case(d, |t| t.replace("image = \"ap.tif\"", "image = \"sub\""));
    std::fs::create_dir(d.join("sub")).unwrap();
    let (_, e) = run(&["info", s(&c)]);
    assert!(e.contains("found a folder"), "{e}");
}

#[test]
fn a_closed_stdout_ends_the_report_not_the_process() {
    // `fluoreg info F | head -0`, without the race: the pipe's reading end is closed before
    // the process starts (once a panic, "failed printing to stdout: Broken pipe").
    let dir = tempfile::tempdir().unwrap();
    let vol = volume(dir.path());
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(["info", s(&vol)])
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let e = stderr(&o);
    assert!(!e.contains("panicked"), "{e}");
    assert_eq!(o.status.code(), Some(0), "{e}");
}

/// The files under `dir` (recursively), each with its bytes, sorted by path.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.push((path.clone(), std::fs::read(&path).unwrap()));
            }
        }
    }
    out.sort();
    out
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut out: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    out.sort();
    out
}

/// A short registration of a fresh case in `d` into `d/r`: the case, the folder, its stderr.
fn registered_once(d: &Path) -> (PathBuf, PathBuf, String) {
    let out = d.join("r");
    let c = case(d, |t| {
        t.replace("levels = 1", "levels = 1\nmax_iterations_per_level = 2")
    });
    let (code, e) = run(&["register", s(&c), "--out", s(&out)]);
    assert_eq!(code, Some(0), "{e}");
    (c, out, e)
}

/// No staging folder is left in `d`.
fn assert_no_staging(d: &Path) {
    let left = names(d);
    assert!(!left.iter().any(|n| n.contains("staging")), "{left:?}");
}

#[test]
fn a_rerun_replaces_the_previous_runs_set_and_leaves_other_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (c, out, e) = registered_once(d);
    assert!(!e.contains("earlier run") && !e.contains("removed"), "{e}");
    let manifest = crate::common::read_json(&out.join("fluoreg-outputs-register.json"));
    let listed: Vec<&str> = manifest["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert!(listed.contains(&"result.json") && listed.contains(&"drr_lateral_found.png"));
    // A file of the user's, and one an older fluoreg left (no manifest lists either).
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    std::fs::write(out.join("drr_old_found.png"), "old").unwrap();
    let renamed = std::fs::read_to_string(&c)
        .unwrap()
        .replace("\"lateral\"", "\"side\"");
    std::fs::write(&c, renamed).unwrap();
    let (code, e) = run(&["register", s(&c), "--out", s(&out)]);
    assert_eq!(code, Some(0), "{e}");
    // The previous run's pictures of the renamed view are removed, and named.
    assert!(
        e.contains("removed") && e.contains("drr_lateral_found.png"),
        "{e}"
    );
    assert!(!out.join("drr_lateral_found.png").exists());
    assert!(out.join("drr_side_found.png").exists());
    // Files no manifest lists are kept; an old output among them is pointed out.
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    assert!(
        e.contains("earlier run") && e.contains("drr_old_found.png"),
        "{e}"
    );
    // Nothing is left beside the folder.
    assert_no_staging(d);
}

#[test]
fn a_rerun_that_fails_leaves_the_previous_runs_files_whole() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (c, out, _) = registered_once(d);
    let before = snapshot(&out);
    // The rerun writes NRRD pictures, larger than a file-size limit of 2 KiB lets through:
    // its writes fail part-way, as on a full disk (`ulimit -f`: the write fails with EFBIG).
    let o = Command::new("sh")
        .arg("-c")
        .arg("ulimit -f 2; exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_fluoreg"))
        .args(["register", s(&c), "--out", s(&out), "--pictures", "nrrd"])
        .output()
        .expect("sh runs");
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("File too large") && e.contains("nothing in") && e.contains("left whole"),
        "{e}"
    );
    assert_eq!(
        snapshot(&out),
        before,
        "the previous run's files are as they were"
    );
    assert_no_staging(d);
}

#[test]
fn a_killed_run_leaves_the_folder_whole_and_the_next_run_sweeps_its_staging() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("sim");
    let simulate = |extra: &[&str]| {
        let mut args = vec!["simulate", "--detector-px", "64", "--out", s(&out)];
        args.extend(extra);
        let (code, e) = run(&args);
        assert_eq!(code, Some(0), "{e}");
    };
    simulate(&[]);
    let before = snapshot(&out);
    // A sequence into the same folder, killed (SIGKILL: no handler runs) while it works.
    let mut child = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args([
            "simulate",
            "--detector-px",
            "64",
            "--motion",
            "breathing:10:4",
            "--frames",
            "100000",
            "--out",
            s(&out),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Until its staging folder holds frames: killed mid-write.
    let started = std::time::Instant::now();
    while !names(d).iter().any(|n| n.contains("staging")) && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        names(d).iter().any(|n| n.contains("staging")),
        "{:?}",
        names(d)
    );
    assert_eq!(
        snapshot(&out),
        before,
        "the folder holds the previous run, whole"
    );
    // The next run into the folder removes what the killed one staged.
    simulate(&["--seed", "2"]);
    assert_no_staging(d);
    assert!(!out.join("ap").exists(), "no frames of the killed sequence");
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
fn an_output_onto_an_input_is_refused_and_the_input_kept() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let before = std::fs::read(&vol).unwrap();
    std::fs::create_dir(d.join("sub")).unwrap();
    std::fs::hard_link(&vol, d.join("link.mha")).unwrap();
    let around = d.join("sub").join("..").join("v.mha");
    for (flag, onto) in [
        ("--out", vol.clone()),
        ("--out", around),
        ("--out", d.join("link.mha")),
        ("--preview", vol.clone()),
    ] {
        let other = d.join("drr.tif");
        let mut args = vec!["drr", "--volume", s(&vol), "--values", "mu"];
        if flag == "--out" {
            args.extend(["--out", s(&onto)]);
        } else {
            args.extend(["--out", s(&other), "--preview", s(&onto)]);
        }
        let (code, e) = run(&args);
        assert_eq!(code, Some(2), "{flag} {}: {e}", onto.display());
        assert!(e.contains(flag) && e.contains("--volume"), "{e}");
        assert_eq!(std::fs::read(&vol).unwrap(), before, "the CT is kept");
        assert!(!other.exists());
    }
    // info's overlay onto the X-ray it describes.
    let xray = d.join("x.dcm");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--values",
        "mu",
        "--detector-px",
        "32",
        "--pixel-mm",
        "4",
        "--out",
        s(&xray),
    ]);
    assert_eq!(code, Some(0), "{e}");
    let written = std::fs::read(&xray).unwrap();
    let (code, e) = run(&["info", s(&xray), "--overlay", s(&xray)]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--overlay"), "{e}");
    assert_eq!(std::fs::read(&xray).unwrap(), written);
    // A picture name whose extension says another format than the PNG it would get.
    let (code, e) = run(&["info", s(&xray), "--overlay", s(&d.join("o.jpg"))]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains(".png") && !d.join("o.jpg").exists(), "{e}");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--values",
        "mu",
        "--out",
        s(&d.join("p.tif")),
        "--preview",
        s(&d.join("p.jpg")),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--preview") && !d.join("p.tif").exists(), "{e}");
    // A merge into one of its shards.
    let (sh1, sh2) = (d.join("sh1"), d.join("sh2"));
    std::fs::create_dir(&sh1).unwrap();
    std::fs::create_dir(&sh2).unwrap();
    std::fs::write(sh1.join("runs.jsonl"), "kept\n").unwrap();
    let (code, e) = run(&["experiment", "merge", s(&sh1), s(&sh2), "--out", s(&sh1)]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("none of the shards"), "{e}");
    assert_eq!(
        std::fs::read_to_string(sh1.join("runs.jsonl")).unwrap(),
        "kept\n"
    );
}

#[test]
fn an_experiment_of_more_runs_than_the_limit_is_refused_before_it_writes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let (code, e) = run(&[
        "experiment",
        "two-view",
        "--runs",
        "99999999999999",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--runs") && e.contains("--limit runs="), "{e}");
    assert!(!out.exists(), "nothing written");
    // The limit is a named one: raised, the same count passes this check (and is refused by
    // the next, --phantom-dims 4, so that nothing runs).
    let (code, e) = run(&[
        "--limit",
        "runs=1e15",
        "experiment",
        "two-view",
        "--runs",
        "99999999999999",
        "--phantom-dims",
        "4",
        "--out",
        s(&out),
    ]);
    assert_ne!(code, Some(0), "{e}");
    assert!(!e.contains("--runs"), "{e}");
    assert!(!out.exists(), "nothing written");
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
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--values",
        "mu",
        "--pose",
        "0,-850,0,0,0,0",
        "--out",
        s(&d.join("in.tif")),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--pose") && e.contains("inside its box"), "{e}");
    assert!(!d.join("in.tif").exists());
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--values",
        "mu",
        "--pose",
        "1e6,0,0,0,0,0",
        "--out",
        s(&d.join("far.tif")),
    ]);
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
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--values",
        "mu",
        "--detector-px",
        "64",
        "--shutter",
        "1,65,1,64",
        "--out",
        s(&d.join("shutter.dcm")),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--shutter") && e.contains("64 x 64 px"), "{e}");
    assert!(!d.join("shutter.dcm").exists());
}

/// A 96 x 96 XA radiograph of `vol` written by `fluoreg drr`, then changed by `edit` (its
/// dataset) and saved as `dir/NAME`: what a damaged or lying file looks like.
fn damaged_dicom(
    dir: &Path,
    vol: &Path,
    name: &str,
    edit: impl FnOnce(&mut dicom_object::DefaultDicomObject),
) -> PathBuf {
    let written = dir.join("written.dcm");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(vol),
        "--values",
        "mu",
        "--detector-px",
        "96",
        "--pixel-mm",
        "1",
        "--out",
        s(&written),
    ]);
    assert_eq!(code, Some(0), "{e}");
    let mut obj = dicom_object::open_file(&written).unwrap();
    edit(&mut obj);
    let path = dir.join(name);
    obj.write_to_file(&path).unwrap();
    path
}

/// `fragment` as the one frame of encapsulated pixel data under the transfer syntax `syntax`.
fn encapsulate(obj: &mut dicom_object::DefaultDicomObject, syntax: &str, fragment: Vec<u8>) {
    use dicom_core::value::PixelFragmentSequence;
    obj.put(dicom_core::DataElement::new(
        dicom_dictionary_std::tags::PIXEL_DATA,
        dicom_core::VR::OB,
        dicom_core::DicomValue::from(PixelFragmentSequence::new(vec![], vec![fragment])),
    ));
    obj.update_meta(|m| m.transfer_syntax = syntax.to_string());
}

/// A text element of `obj` set to `value`.
fn put_text(
    obj: &mut dicom_object::DefaultDicomObject,
    tag: dicom_core::Tag,
    vr: dicom_core::VR,
    value: &str,
) {
    obj.put(dicom_core::DataElement::new(
        tag,
        vr,
        dicom_core::PrimitiveValue::from(value),
    ));
}

/// Damaged radiographs of `vol` in `d`, each with the words its refusal must contain.
fn damaged_radiographs(d: &Path, vol: &Path) -> Vec<(PathBuf, &'static str)> {
    use dicom_core::VR;
    use dicom_dictionary_std::tags;
    // An RLE header of 15 segments for one 16-bit sample (2 expected), and one whose second
    // offset points past the data (once a panic in the decoder).
    let rle = |count: u32, offsets: &[u32]| {
        let mut words = [0u32; 16];
        words[0] = count;
        words[1..=offsets.len()].copy_from_slice(offsets);
        let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        bytes.resize(64 + 100, 0);
        bytes
    };
    // A 40 x 40 JPEG's SOF0 inside a 96 x 96 header (once read scrambled).
    let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x04, 0x00, 0x00];
    jpeg.extend([
        0xFF, 0xC0, 0x00, 0x0B, 0x08, 0x00, 40, 0x00, 40, 0x01, 0x01, 0x11, 0x00,
    ]);
    jpeg.extend([0xFF, 0xD9]);
    vec![
        (
            damaged_dicom(d, vol, "rle15.dcm", |o| {
                encapsulate(o, "1.2.840.10008.1.2.5", rle(15, &[64; 15]));
            }),
            "15 segments",
        ),
        (
            damaged_dicom(d, vol, "rle_offset.dcm", |o| {
                encapsulate(o, "1.2.840.10008.1.2.5", rle(2, &[64, 1 << 30]));
            }),
            "offset",
        ),
        (
            damaged_dicom(d, vol, "jpeg40.dcm", |o| {
                encapsulate(o, "1.2.840.10008.1.2.4.50", jpeg.clone());
            }),
            "40 x 40 px",
        ),
        (
            // 2^31 - 1 frames of 96 x 96 (once a 16 GiB allocation for the per-frame angles).
            damaged_dicom(d, vol, "frames.dcm", |o| {
                put_text(o, tags::NUMBER_OF_FRAMES, VR::IS, "2147483647");
            }),
            "NumberOfFrames",
        ),
        (
            // Rows and columns along one axis.
            damaged_dicom(d, vol, "orientation.dcm", |o| {
                put_text(o, tags::PATIENT_ORIENTATION, VR::CS, "L\\L");
            }),
            "PatientOrientation",
        ),
    ]
}

#[test]
fn damaged_dicom_radiographs_are_refused_by_info_and_case_new() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let probes = damaged_radiographs(d, &vol);
    for (file, expected) in &probes {
        let name = file.file_name().unwrap().to_str().unwrap();
        let o = crate::common::fluoreg(&["info", s(file)]);
        let e = stderr(&o);
        if name == "orientation.dcm" {
            // info describes a header whose geometry cannot be used: exit 0, the reason said.
            let text = String::from_utf8_lossy(&o.stdout).into_owned();
            assert_eq!(o.status.code(), Some(0), "info {name}: {e}");
            assert!(
                text.contains("cannot be made") && text.contains(expected),
                "info {name}: {text}"
            );
        } else {
            assert_eq!(o.status.code(), Some(1), "info {name}: {e}");
            assert!(e.contains(name) && e.contains(expected), "info {name}: {e}");
        }
        let case = d.join(format!("{name}.toml"));
        let (code, e) = run(&[
            "case",
            "new",
            "--volume",
            s(&vol),
            "--xray",
            s(file),
            "--out",
            s(&case),
        ]);
        assert_eq!(code, Some(1), "case new {name}: {e}");
        assert!(
            e.contains(name) && e.contains(expected),
            "case new {name}: {e}"
        );
        assert!(!case.exists(), "case new {name} wrote {}", case.display());
    }
}

#[test]
fn an_implausible_patient_orientation_flag_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let good = damaged_dicom(d, &vol, "good.dcm", |_| {});
    let (code, e) = run(&[
        "case",
        "new",
        "--volume",
        s(&vol),
        "--xray",
        s(&good),
        "--patient-orientation",
        "L,L",
        "--out",
        s(&d.join("flag.toml")),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--patient-orientation"), "{e}");
}

#[test]
fn flags_and_case_values_of_the_first_probes_are_refused_or_read_right() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A negative number is a value, not a flag (once "unexpected argument '-8'").
    let out = d.join("kvp");
    let (code, e) = run(&["simulate", "--kvp", "-80", "--out", s(&out)]);
    assert_eq!(code, Some(2), "{e}");
    assert!(
        e.contains("--kvp") && !e.contains("unexpected argument"),
        "{e}"
    );
    assert!(!out.exists());
    // Two views of one name would write one over the other.
    let out = d.join("dup");
    let (code, e) = run(&[
        "simulate",
        "--views",
        "ap:0:0,ap:90:0",
        "--detector-px",
        "32",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--views") && e.contains("ap"), "{e}");
    assert!(!out.exists());
    // A DICOM of intensities (a DRR through --intensity-i0) says so: not a line integral.
    let vol = volume(d);
    let dcm = d.join("i0.dcm");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--values",
        "mu",
        "--detector-px",
        "32",
        "--pixel-mm",
        "4",
        "--intensity-i0",
        "1000",
        "--out",
        s(&dcm),
    ]);
    assert_eq!(code, Some(0), "{e}");
    let obj = dicom_object::open_file(&dcm).unwrap();
    let relationship = obj
        .element(dicom_dictionary_std::tags::PIXEL_INTENSITY_RELATIONSHIP)
        .unwrap()
        .to_str()
        .unwrap()
        .trim()
        .to_string();
    assert_eq!(relationship, "LIN");
    // Case values that could never register: a bound below the stop tolerance, a
    // projection matrix that is only scaled (homogeneous: as good as unscaled).
    let c = case(d, |t| {
        t.replace("[method]", "[method]\nsearch_bound = 1e-9")
    });
    let (code, e) = run(&["info", s(&c)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("search_bound"), "{e}");
}

#[test]
fn an_empty_detector_is_a_usage_error_and_a_file_is_no_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let drr = d.join("d.png");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--detector-px",
        "0",
        "--out",
        s(&drr),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--detector-px"), "{e}");
    assert!(!drr.exists());
    let out = d.join("sim");
    let (code, e) = run(&["simulate", "--detector-px", "0", "--out", s(&out)]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--detector-px"), "{e}");
    assert!(!out.exists());
    // An output folder named like a file that exists: the file is kept, the reason given.
    let file = d.join("notes.txt");
    std::fs::write(&file, "mine").unwrap();
    let (code, e) = run(&["simulate", "--detector-px", "32", "--out", s(&file)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("notes.txt") && e.contains("expected a folder"),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
    assert_no_staging(d);
}

#[test]
fn case_new_refuses_geometry_flags_out_of_range_as_flags_and_a_uid_it_cannot_use() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let xray = damaged_dicom(d, &vol, "ap.dcm", |_| {});
    let out = d.join("c.toml");
    let case_new = |extra: &[&str]| {
        let mut args = vec![
            "case",
            "new",
            "--volume",
            s(&vol),
            "--xray",
            s(&xray),
            "--out",
            s(&out),
        ];
        args.extend(extra);
        run(&args)
    };
    for (flags, named) in [
        (
            &["--source-to-patient-mm", "0"][..],
            "--source-to-patient-mm",
        ),
        (
            &[
                "--source-to-patient-mm",
                "2000",
                "--source-to-detector-mm",
                "1000",
            ][..],
            "--source-to-detector-mm",
        ),
        (&["--primary-deg", "1e300"][..], "--primary-deg"),
        (&["--secondary-deg", "-91"][..], "--secondary-deg"),
        (&["--start", "0,0,0,0,0,1e308"][..], "one turn"),
    ] {
        let (code, e) = case_new(flags);
        assert_eq!(code, Some(2), "{flags:?}: {e}");
        assert!(e.contains(named) && e.len() < 400, "{flags:?}: {e}");
        assert!(!out.exists(), "{flags:?}");
    }
    // A series UID picks a series of a DICOM folder; with a NIfTI it would be ignored.
    let (code, e) = case_new(&["--series-uid", "1.2.3"]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("1.2.3") && e.contains("DICOM series folder"),
        "{e}"
    );
    assert!(!out.exists());
    let (code, e) = case_new(&[]);
    assert_eq!(code, Some(0), "{e}");
}
