//! Any bytes as a PNG and as a TIFF X-ray image: an error or an image, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("a temporary folder");
    for name in ["f.png", "f.tif"] {
        let path = dir.path().join(name);
        std::fs::write(&path, data).expect("written");
        let _ = fluoreg_io::read_image(&path, 0);
    }
});
