//! `fluoreg demo` and the method flags.

use std::path::Path;

use crate::common::{fluoreg, read_json, stderr};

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
    let r: serde_json::Value = read_json(&out.join("result.json"));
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
    // The transform file holds the inverse of the found world_from_ct, and the phantom file
    // is the volume that the transform moves.
    let ct_from_world = read_tfm(&out.join("result_simplex.tfm"));
    let found = matrix_rows(&run["found_world_from_ct"]);
    assert!(
        (ct_from_world * found - nalgebra::Matrix4::identity())
            .abs()
            .max()
            < 1e-9
    );
    let phantom = fluoreg_io::read_nrrd(&out.join("phantom.nrrd")).unwrap();
    let centre = phantom.grid.centre_in_ct();
    let stated = &r["rotation_centre_in_ct_mm"];
    for a in 0..3 {
        assert!((centre[a] - stated[a].as_f64().unwrap()).abs() < 1e-9);
    }
    assert!(
        phantom.data.iter().any(|&v| v > 0.01),
        "the phantom holds mu values"
    );
    // Only outputs in the folder: no temporary files left behind.
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .starts_with('.')));
}

/// A 4x4 matrix from result.json's rows.
fn matrix_rows(rows: &serde_json::Value) -> nalgebra::Matrix4<f64> {
    nalgebra::Matrix4::from_fn(|r, c| rows[r][c].as_f64().unwrap())
}

/// The affine map an ITK transform file holds (`Parameters`: the 3x3 matrix row by row, then
/// the translation; `FixedParameters`: the centre, which must be the origin here).
fn read_tfm(path: &Path) -> nalgebra::Matrix4<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.contains("Transform: AffineTransform_double_3_3\n"),
        "{text}"
    );
    let numbers = |key: &str| -> Vec<f64> {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .unwrap()
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect()
    };
    assert_eq!(numbers("FixedParameters: "), vec![0.0; 3]);
    let p = numbers("Parameters: ");
    let mut m = nalgebra::Matrix4::identity();
    for r in 0..3 {
        for c in 0..3 {
            m[(r, c)] = p[3 * r + c];
        }
        m[(r, 3)] = p[9 + r];
    }
    m
}

#[test]
fn nrrd_pictures_lie_on_the_detector_and_the_transform_moves_the_phantom_onto_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = fluoreg(&[
        "demo",
        "--optimizer",
        "simplex",
        "--levels",
        "1",
        "--pictures",
        "nrrd",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "target_ap.nrrd",
        "drr_lateral_initial.nrrd",
        "overlay_ap_simplex.nrrd",
        "phantom.nrrd",
        "result_simplex.tfm",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(!out.join("target_ap.png").exists());
    // The AP target's first pixel lies on the AP detector: 1020 - 850 = 170 mm beyond the
    // isocentre, opposite the source, whose side is the world's anterior (-y).
    let r = read_json(&out.join("result.json"));
    let ap = &r["views"][0];
    assert_eq!(ap["name"], "ap");
    let header = std::fs::read(out.join("target_ap.nrrd")).unwrap();
    let header =
        String::from_utf8_lossy(&header[..header.windows(2).position(|w| w == b"\n\n").unwrap()])
            .into_owned();
    let origin = header
        .lines()
        .find_map(|l| l.strip_prefix("space origin: ("))
        .unwrap()
        .trim_end_matches(')')
        .split(',')
        .map(|v| v.parse::<f64>().unwrap())
        .collect::<Vec<_>>();
    assert!((origin[1] - 170.0).abs() < 1e-6, "{header}");
    assert!(header.contains("space: left-posterior-superior\n"));
}

#[test]
fn bad_arguments_give_clear_errors_and_non_zero_exits() {
    let o = fluoreg(&["demo", "--views", "3"]);
    assert_eq!(o.status.code(), Some(2), "usage error");
    assert!(stderr(&o).contains("--views"), "{}", stderr(&o));

    let o = fluoreg(&["demo", "--metric", "local-ncc:4"]);
    assert_eq!(o.status.code(), Some(2), "usage error");
    assert!(stderr(&o).contains("odd PATCH"), "{}", stderr(&o));

    let o = fluoreg(&["demo", "--mrf-labels", "4"]);
    assert_eq!(o.status.code(), Some(2), "usage error");
    assert!(
        stderr(&o).contains("mrf_labels") && stderr(&o).contains("odd"),
        "{}",
        stderr(&o)
    );
    // The flag's name before 0.2.0 is still read, with a warning naming the new one.
    let o = fluoreg(&["demo", "--labels", "4"]);
    assert_eq!(o.status.code(), Some(2), "usage error");
    assert!(
        stderr(&o).contains("deprecated") && stderr(&o).contains("--mrf-labels"),
        "{}",
        stderr(&o)
    );
    let o = fluoreg(&["demo", "--labels", "5", "--mrf-labels", "5"]);
    assert_eq!(o.status.code(), Some(2), "old and new name together");

    let o = fluoreg(&["demo", "--noise", "2"]);
    assert_eq!(o.status.code(), Some(2), "usage error");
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
fn a_bad_method_value_reads_the_same_from_the_command_line_and_a_case_file() {
    let dir = tempfile::tempdir().unwrap();
    let case = dir.path().join("case.toml");
    // The volume does not exist: the method is refused before any file is read.
    for (flag, value, toml_line) in [
        ("--mrf-solver", "trws", "mrf_solver = \"trws\""),
        ("--mrf-labels", "4", "mrf_labels = 4"),
        ("--renderer", "raycast", "renderer = \"raycast\""),
        ("--slab-voxels", "20", "slab_voxels = 20.0"),
    ] {
        let cli = fluoreg(&["demo", flag, value, "--out", dir.path().to_str().unwrap()]);
        assert_eq!(cli.status.code(), Some(2), "{}", stderr(&cli));
        std::fs::write(
            &case,
            format!(
                "[volume]\npath = \"missing.nii\"\n[[view]]\nimage = \"a.png\"\n\
                 carm = {{ sid_mm = 850.0, sdd_mm = 1020.0 }}\n[method]\n{toml_line}\n"
            ),
        )
        .unwrap();
        let file = fluoreg(&["register", case.to_str().unwrap()]);
        assert_eq!(file.status.code(), Some(1), "{}", stderr(&file));
        let (cli, file) = (stderr(&cli), stderr(&file));
        let message = cli.lines().find(|l| l.contains("expected")).unwrap();
        let message = &message[message.rfind("invalid ").unwrap()..];
        assert!(file.contains(message.trim()), "{message:?} not in {file}");
        assert!(
            file.contains("case.toml") && !file.contains("missing.nii"),
            "{file}"
        );
    }
}

/// `fluoreg demo --seed 1` with the paper's MRF schedule: the paper's schedule is the
/// reference of every study and must not drift. A change of the renderer may move it; then
/// the new poses must stay within 0.05 mm TRE of these before they replace them (the history
/// of these numbers is in BENCHMARKS.md, "The paper's demo pose").
const PAPER_DEMO_SEED_1: [f64; 6] = [
    -1.0653735059875395,
    -4.232171471050659,
    0.8740690806234321,
    1.3909728380360253,
    -0.3136436219770713,
    -2.3013818310913643,
];

/// The `result.json` of `fluoreg demo --optimizer OPTIMIZER --seed SEED`, which must succeed.
fn demo_result(optimizer: &str, seed: u64) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let seed = seed.to_string();
    let o = fluoreg(&[
        "demo",
        "--optimizer",
        optimizer,
        "--seed",
        &seed,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    read_json(&out.join("result.json"))
}

#[test]
fn the_paper_schedule_reproduces_the_reference_demo_poses() {
    let r = demo_result("mrf-paper", 1);
    let run = &r["runs"][0];
    assert_eq!(run["optimizer"], "mrf-paper");
    let found: Vec<f64> = run["found_params"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (f, reference) in found.iter().zip(PAPER_DEMO_SEED_1) {
        assert!((f - reference).abs() < 1e-9, "{found:?}");
    }
    assert_eq!(run["drr_count"], 15010);
}

#[test]
fn the_default_mrf_is_staged_on_a_deeper_pyramid_and_reaches_the_truth() {
    let r = demo_result("mrf", 2);
    assert_eq!(r["settings"]["mrf_schedule"], "staged");
    let run = &r["runs"][0];
    // 17 mm from the truth at the start; the simplex of the same demo ends at 0.15 mm.
    assert!(run["initial_tre_mm"].as_f64().unwrap() > 10.0);
    assert!(run["final_tre_mm"].as_f64().unwrap() < 0.3, "{run}");
    // Levels 3 (16 px, the extra one) and 2 are the MRF's, 1 and 0 the finish's; every
    // level says why it stopped.
    let levels = run["levels"].as_array().unwrap();
    let sides: Vec<u64> = levels
        .iter()
        .map(|l| l["detector_px"][0].as_u64().unwrap())
        .collect();
    assert_eq!(sides, vec![16, 32, 64, 128]);
    for l in levels {
        let why = l["termination"].as_str().unwrap();
        assert!(
            ["converged", "stopped-improving", "iteration-limit"].contains(&why),
            "{why}"
        );
    }
}

#[test]
fn demo_start_global_draws_the_truth_from_the_region_and_finds_it_from_no_start() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = fluoreg(&[
        "demo",
        "--start",
        "global",
        "--region-orientation",
        "feet-first",
        "--optimizer",
        "simplex",
        "--seed",
        "7",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("global search"),
        "progress: {}",
        stderr(&o)
    );
    let report = crate::common::read_json(&out.join("result.json"));
    assert_eq!(report["start_search"], "global");
    assert_eq!(report["region"]["orientation"], "feet-first");
    let run = &report["runs"][0];
    assert!(run["final_tre_mm"].as_f64().unwrap() < 2.0, "{run}");
    assert!(
        run["initial_tre_mm"].as_f64().unwrap() > 50.0,
        "a feet-first truth"
    );
    let global = &run["global"];
    assert_eq!(global["candidates"][0]["distance_mm"], 0.0);
    assert!(global["rotations_scored"].as_u64().unwrap() > 100);
    // Region flags without a search without a start are refused.
    let o = fluoreg(&["demo", "--region-tilt-deg", "30"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--start global"), "{}", stderr(&o));
}
