//! Any bytes as a `.nii` and, gzip-framed, as a `.nii.gz`: an error or a volume, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("f.nii");
    std::fs::write(&path, data).expect("written");
    let _ = fluoreg_io::read_volume(&path, None);
    let gz = dir.path().join("f.nii.gz");
    std::fs::write(&gz, data).expect("written");
    let _ = fluoreg_io::read_volume(&gz, None);
});
