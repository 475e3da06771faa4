//! Outputs: a command's folder replaced as a set or left whole (reruns, failures, kills), an
//! output onto an input, a closed stdout.

use super::*;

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
    let (code, e) = drr_mu(&vol, &["--detector-px", "32", "--pixel-mm", "4"], &xray);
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
