//! Any bytes as an NRRD volume: an error or a volume, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("f.nrrd");
    std::fs::write(&path, data).expect("written");
    let _ = fluoreg_io::read_nrrd(&path);
});
