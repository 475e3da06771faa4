//! `fluoreg experiment`: protocols, resume, shards and merge.

use std::path::Path;
use std::process::Command;

use crate::common::{fluoreg, read_json, stderr};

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
        "--mrf-labels",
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

/// The runs of an experiment folder without their wall times (the confidence's too), sorted.
fn runs_without_times(dir: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("runs.jsonl")).unwrap();
    let mut runs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("wall_s");
            if let Some(c) = v.get_mut("confidence").and_then(|c| c.as_object_mut()) {
                c.remove("wall_s");
            }
            v
        })
        .collect();
    runs.sort_by_key(|v| (v["run"].as_u64(), v["optimizer"].as_str().map(String::from)));
    runs
}

/// summary.json without the time fields.
fn summary_without_times(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = read_json(&dir.join("summary.json"));
    for o in v["optimizers"].as_array_mut().unwrap() {
        o.as_object_mut().unwrap().remove("median_wall_s");
    }
    v
}

/// Run the tiny experiment into `out` with `extra` arguments.
fn run_tiny(out: &Path, extra: &[&str]) -> std::process::Output {
    let args = tiny_experiment(out, extra);
    fluoreg(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// The uninterrupted tiny experiment in `dir/whole`, checked for its table and plots.
fn whole_experiment(dir: &Path) -> std::path::PathBuf {
    let whole = dir.join("whole");
    let o = run_tiny(&whole, &[]);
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
    whole
}

/// Start the tiny experiment into `out` and kill it once its first registration is on disk;
/// returns the runs kept.
fn kill_after_first_run(out: &Path) -> usize {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(tiny_experiment(out, &[]))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let runs = out.join("runs.jsonl");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while std::fs::read_to_string(&runs).map_or(0, |t| t.lines().count()) < 1 {
        assert!(std::time::Instant::now() < deadline, "no run finished");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !out.join("summary.json").exists(),
        "killed before the summary"
    );
    std::fs::read_to_string(&runs).unwrap().lines().count()
}

#[test]
fn a_killed_and_resumed_experiment_gives_the_uninterrupted_summary() {
    let dir = tempfile::tempdir().unwrap();
    let whole = whole_experiment(dir.path());
    let killed = dir.path().join("killed");
    let kept = kill_after_first_run(&killed);
    // Without --resume the folder is refused, untouched.
    let o = run_tiny(&killed, &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));
    // With other settings, --resume is refused.
    let o = run_tiny(&killed, &["--resume", "--noise", "0.1"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("other settings"), "{}", stderr(&o));
    let o = run_tiny(&killed, &["--resume"]);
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
}

#[test]
fn shards_merge_into_the_whole_experiment_and_other_experiments_do_not() {
    let dir = tempfile::tempdir().unwrap();
    let whole = whole_experiment(dir.path());
    let shards: Vec<_> = (1..=2)
        .map(|i| dir.path().join(format!("shard{i}")))
        .collect();
    for (i, shard) in shards.iter().enumerate() {
        let o = run_tiny(shard, &["--shard", &format!("{}/2", i + 1)]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(runs_without_times(shard).len(), 6);
    }
    let merge = |a: &Path, b: &Path, out: &Path| {
        let paths = [a, b, out].map(|p| p.to_str().unwrap().to_string());
        fluoreg(&[
            "experiment",
            "merge",
            &paths[0],
            &paths[1],
            "--out",
            &paths[2],
        ])
    };
    let merged = dir.path().join("merged");
    let o = merge(&shards[0], &shards[1], &merged);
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
    let o = merge(&shards[0], &other, &dir.path().join("bad"));
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("differ"), "{}", stderr(&o));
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

#[test]
fn a_label_and_alpha_grid_runs_the_mrf_once_per_pair_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grid");
    let grid = ["--grid-labels", "3,5", "--grid-alphas", "0.5"];
    let mut args = tiny_experiment(&out, &["--optimizers", "mrf,simplex"]);
    args.extend(grid.iter().map(|s| s.to_string()));
    let runs = args.iter().position(|a| a == "--runs").unwrap() + 1;
    args[runs] = "2".into();
    let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    let o = fluoreg(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let runs = runs_without_times(&out);
    // 2 runs x (2 grid points + the simplex).
    assert_eq!(runs.len(), 6);
    let labels: Vec<_> = runs.iter().map(|r| r["grid"]["labels"].clone()).collect();
    assert_eq!(
        labels
            .iter()
            .filter(|l| **l == serde_json::json!(3))
            .count(),
        2
    );
    assert_eq!(
        labels
            .iter()
            .filter(|l| **l == serde_json::json!(5))
            .count(),
        2
    );
    let summary = read_json(&out.join("summary.json"));
    let names: Vec<&str> = summary["optimizers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["method"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["mrf L=3 alpha=0.5", "mrf L=5 alpha=0.5", "simplex"]);
    // Nothing left to do on resume: the same summary.
    let mut again = args.clone();
    again.push("--resume");
    let o = fluoreg(&again);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(runs_without_times(&out), runs);
    let o = fluoreg(&[
        "experiment",
        "two-view",
        "--grid-labels",
        "4",
        "--grid-alphas",
        "0.5",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("labels"), "{}", stderr(&o));
}

#[test]
fn a_bad_volume_is_refused_before_the_experiment_folder_is_made() {
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("ct.nii");
    std::fs::write(&bogus, b"hello").unwrap();
    let out = dir.path().join("exp");
    let o = fluoreg(&[
        "experiment",
        "two-view",
        "--volume",
        bogus.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("ct.nii"), "{}", stderr(&o));
    assert!(!out.join("experiment.json").exists(), "no experiment left");
}

#[test]
fn a_failed_start_leaves_no_experiment_behind() {
    // Twelve levels need a detector of 16384 px: the first registration refuses, after the
    // folder and its manifest were made (every rerun was once refused then).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let twelve_levels = |out: &Path| {
        let mut args = tiny_experiment(out, &[]);
        let at = args.iter().position(|a| a == "--levels").unwrap();
        args[at + 1] = "12".into();
        fluoreg(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let o = twelve_levels(&out);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("16384"), "{}", stderr(&o));
    assert!(!out.exists(), "the folder this run made is gone");
    // A folder the user made stays, emptied of what the run wrote.
    std::fs::create_dir(&out).unwrap();
    let o = twelve_levels(&out);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
    let o = run_tiny(&out, &[]);
    assert!(o.status.success(), "a rerun is not refused: {}", stderr(&o));
}

#[test]
fn a_second_process_is_refused_while_the_first_runs_and_a_killed_ones_lock_is_not() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let mut first = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(tiny_experiment(&out, &[]))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let manifest = out.join("experiment.json");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !manifest.exists() {
        assert!(
            std::time::Instant::now() < deadline,
            "the first never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let second = run_tiny(&out, &["--resume"]);
    let still_running = first.try_wait().unwrap().is_none();
    if still_running {
        assert_eq!(second.status.code(), Some(1), "{}", stderr(&second));
        assert!(
            stderr(&second).contains("another fluoreg process"),
            "{}",
            stderr(&second)
        );
    }
    first.kill().unwrap();
    first.wait().unwrap();
    // The killed process's lock file may remain; the OS released its lock, so a resume runs.
    let o = run_tiny(&out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(runs_without_times(&out).len(), 12, "each run once");
    let left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "no lock or temporary files left: {left:?}");
}

#[test]
fn duplicated_and_foreign_run_lines_are_never_counted() {
    let dir = tempfile::tempdir().unwrap();
    let out = whole_experiment(dir.path());
    let runs = out.join("runs.jsonl");
    let text = std::fs::read_to_string(&runs).unwrap();
    let first = text.lines().next().unwrap().to_string();
    std::fs::write(&runs, format!("{text}{first}\n")).unwrap();
    let o = run_tiny(&out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("not counted"), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("| mrf | 6 |") && stdout.contains("| simplex | 6 |"),
        "{stdout}"
    );
    let mut foreign: serde_json::Value = serde_json::from_str(&first).unwrap();
    foreign["run"] = 400.into();
    std::fs::write(&runs, format!("{text}{foreign}\n")).unwrap();
    let o = run_tiny(&out, &["--resume"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("line 13") && e.contains("run 400"), "{e}");
}

/// The three shards in `out` merge into `whole`; without shard 2 the merge is refused
/// unless `--allow-partial`.
fn merge_checks(dir: &Path, out: &Path, whole: &Path) {
    let shards: Vec<String> = (1..=3)
        .map(|i| out.join(format!("shard-{i}")).to_str().unwrap().to_string())
        .collect();
    let merged = dir.join("merged");
    let mut args = vec!["experiment", "merge"];
    args.extend(shards.iter().map(String::as_str));
    args.extend(["--out", merged.to_str().unwrap()]);
    let o = fluoreg(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(runs_without_times(&merged), runs_without_times(whole));
    // A shard left out: refused, naming it, unless --allow-partial.
    let partial = dir.join("partial");
    let mut args = vec!["experiment", "merge", &shards[0], &shards[2]];
    args.extend(["--out", partial.to_str().unwrap()]);
    let o = fluoreg(&args);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("missing") && stderr(&o).contains("shard(s) 2 of 3"),
        "{}",
        stderr(&o)
    );
    assert!(!partial.exists(), "a refused merge writes nothing");
    args.push("--allow-partial");
    let o = fluoreg(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(runs_without_times(&partial).len(), 8);
}

#[test]
fn the_slurm_array_script_runs_shards_that_merge_into_the_whole_experiment() {
    let dir = tempfile::tempdir().unwrap();
    let whole = whole_experiment(dir.path());
    // sbatch runs a copy of the script from its spool folder, in the folder it was submitted
    // from: here a copy alone in a folder of its own, run from yet another folder.
    let spool = dir.path().join("spool");
    let submitted_from = dir.path().join("elsewhere");
    std::fs::create_dir_all(&spool).unwrap();
    std::fs::create_dir_all(&submitted_from).unwrap();
    let script = spool.join("slurm_script");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/cluster/experiment.sbatch"),
        &script,
    )
    .unwrap();
    // The tiny experiment's flags, without the command, --out and --threads (the script's).
    let all = tiny_experiment(&whole, &[]);
    let mut flags: Vec<String> = Vec::new();
    let mut k = 2;
    while k < all.len() {
        if all[k] == "--out" || all[k] == "--threads" {
            k += 2;
        } else {
            flags.push(all[k].clone());
            k += 1;
        }
    }
    let task = |id: &str, count: &str, extra: &[&str], binary: &str| {
        Command::new("bash")
            .arg(&script)
            .args(extra)
            .arg("array")
            .arg("two-view")
            .args(&flags)
            .current_dir(&submitted_from)
            .env("SLURM_ARRAY_TASK_ID", id)
            .env("SLURM_ARRAY_TASK_COUNT", count)
            .env("FLUOREG", binary)
            .env_remove("SHARDS")
            .output()
            .unwrap()
    };
    let bin = env!("CARGO_BIN_EXE_fluoreg");
    let out = submitted_from.join("array");
    // The array's tasks, one after another as a loop stands in for SLURM; task 2 twice, as a
    // requeued task would run: it resumes and adds nothing.
    for id in ["1", "2", "3", "2"] {
        let o = task(id, "3", &[], bin);
        assert!(o.status.success(), "task {id}: {}", stderr(&o));
    }
    assert_eq!(runs_without_times(&out.join("shard-2")).len(), 4);
    // Task 3 resubmitted alone (`sbatch --array=3`: SLURM's count is 1): with --shards it
    // is shard 3 of 3 again; without, it is refused before anything runs.
    let o = task("3", "1", &["--shards", "3"], bin);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = task("3", "1", &[], bin);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--shards N"), "{}", stderr(&o));
    // No binary: one message that says how to give it.
    let o = task("1", "3", &[], "/nonexistent/fluoreg");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("set FLUOREG"), "{}", stderr(&o));
    merge_checks(dir.path(), &out, &whole);
    // A task number outside the array is a usage error, and runs nothing.
    let o = task("4", "3", &[], bin);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!out.join("shard-4").exists());
}

#[test]
fn the_global_protocol_draws_truths_over_the_region_and_runs_the_baseline_on_the_same_cases() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("global");
    let o = fluoreg(&[
        "experiment",
        "global",
        "--runs",
        "2",
        "--seed",
        "3",
        "--phantom-dims",
        "32",
        "--phantom-voxel-mm",
        "6",
        "--detector-px",
        "48",
        "--pixel-mm",
        "5",
        "--levels",
        "2",
        "--optimizers",
        "simplex",
        "--multistart",
        "simplex",
        "--outside-region",
        "0.5",
        "--region-roll-deg",
        "-90,90",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let runs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        runs.len(),
        4,
        "two cases, the global search and the baseline each"
    );
    for run in 0..2 {
        let of_run: Vec<_> = runs.iter().filter(|r| r["run"] == run).collect();
        assert_eq!(of_run.len(), 2);
        assert_eq!(
            of_run[0]["offset"], of_run[1]["offset"],
            "one case for both methods"
        );
    }
    assert!(runs.iter().any(|r| r["multistart"] == true));
    assert!(runs.iter().all(|r| r["truth_in_region"].is_boolean()));
    let manifest = read_json(&out.join("experiment.json"));
    assert_eq!(manifest["config"]["global"]["region"]["roll_deg"][0], -90.0);
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("Global search") && summary.contains("multistart simplex"),
        "{summary}"
    );
    // A bad baseline name is refused before anything is written.
    let bad = dir.path().join("bad");
    let o = fluoreg(&[
        "experiment",
        "global",
        "--multistart",
        "lbfgs",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!bad.exists());
}

/// scripts/cluster/test-slurm.sh under a real SLURM (README, "Experiments on a cluster"):
/// ignored unless asked for, and then it needs `FLUOREG_SLURM_TEST=1` and a running SLURM.
#[test]
#[ignore = "needs a running SLURM: FLUOREG_SLURM_TEST=1 cargo test --release -p fluoreg-cli -- --ignored slurm"]
fn real_slurm_runs_the_recipe_as_the_readme_gives_it() {
    assert_eq!(
        std::env::var("FLUOREG_SLURM_TEST").as_deref(),
        Ok("1"),
        "set FLUOREG_SLURM_TEST=1 to run this test against a running SLURM"
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/cluster/test-slurm.sh");
    let o = Command::new("bash")
        .arg(&script)
        .env("FLUOREG", env!("CARGO_BIN_EXE_fluoreg"))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
}
