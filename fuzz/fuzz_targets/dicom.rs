//! Any bytes as a DICOM radiograph and as a one-file series: an error or a result, never a
//! panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("f.dcm");
    std::fs::write(&path, data).expect("written");
    let _ = fluoreg_io::read_dicom_image(&path, 0);
    let _ = fluoreg_io::read_dicom_series(dir.path(), None);
});
