//! Any bytes as a MetaImage volume and image: an error or a result, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("f.mha");
    std::fs::write(&path, data).expect("written");
    let _ = fluoreg_io::read_mha_volume(&path);
    let _ = fluoreg_io::read_mha_image(&path);
});
