//! Any bytes as an experiment folder: the part before the first blank line as its
//! `experiment.json`, the rest as its `runs.jsonl`; read and checked (run indices, shards,
//! methods, duplicates): an error or records, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let split = data.windows(2).position(|w| w == b"\n\n");
    let (manifest, runs) = match split {
        Some(at) => (&data[..at], &data[at + 2..]),
        None => (&data[..0], data),
    };
    let dir = tempfile::tempdir().expect("a temporary folder");
    let runs_path = dir.path().join(fluoreg_io::experiment::RUNS);
    std::fs::write(&runs_path, runs).expect("written");
    let _ = fluoreg_io::experiment::read_runs(&runs_path);
    let manifest_path = dir.path().join(fluoreg_io::experiment::MANIFEST);
    std::fs::write(manifest_path, manifest).expect("written");
    if let Ok(manifest) = fluoreg_io::experiment::read_manifest(dir.path()) {
        let _ = fluoreg_io::experiment::read_experiment_runs(&runs_path, &manifest);
    }
});
