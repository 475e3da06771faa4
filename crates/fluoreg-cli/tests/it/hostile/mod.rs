//! Hostile and nonsensical input: every probe ends in exit 1 or 2 with a message
//! naming the file and the field; no panic, no abort, no hang, nothing half-written.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::common::{fluoreg, stderr};

mod cases;
mod dicom;
mod flags;
mod outputs;
mod sizes;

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

/// `fluoreg drr --volume VOL --values mu EXTRA... --out OUT`: its exit code and stderr.
fn drr_mu(vol: &Path, extra: &[&str], out: &Path) -> (Option<i32>, String) {
    let mut args = vec!["drr", "--volume", s(vol), "--values", "mu"];
    args.extend(extra);
    args.extend(["--out", s(out)]);
    run(&args)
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
        let (code, e) = drr_mu(
            &vol,
            &[
                "--detector-px",
                "32",
                "--pixel-mm",
                "4",
                "--primary-deg",
                primary,
                "--pose",
                "2,1,0,1,0,0",
            ],
            &dir.join(name),
        );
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

/// No staging folder is left in `d`.
fn assert_no_staging(d: &Path) {
    let left = names(d);
    assert!(!left.iter().any(|n| n.contains("staging")), "{left:?}");
}
