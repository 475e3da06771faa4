//! Shared helpers of the CLI tests: run the binary, read its output, find the data.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Run `fluoreg` with `args`.
pub fn fluoreg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(args)
        .output()
        .expect("the fluoreg binary runs")
}

/// What a run wrote on stderr.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The shared data folder. Tests that need it are `#[ignore = "needs FLUOREG_DATA"]` and live
/// in a `real_data` module, so they show as ignored without the data; `.ci/run` runs them with
/// `--ignored real_data` when the data is there. Run explicitly without it, they fail.
pub fn data() -> PathBuf {
    PathBuf::from(
        std::env::var_os("FLUOREG_DATA").expect(
            "this test needs FLUOREG_DATA (the shared data folder); it is ignored by default",
        ),
    )
}

/// Parse a JSON file.
pub fn read_json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}
