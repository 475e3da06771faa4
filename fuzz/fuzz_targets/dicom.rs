//! Any bytes as a DICOM radiograph, its geometry header and mask, and as a one-file series:
//! an error or a result, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("f.dcm");
    std::fs::write(&path, data).expect("written");
    let image = fluoreg_io::read_dicom_image(&path, 0);
    if let Ok(header) = fluoreg_io::xray_header::read_xray_header(&path) {
        for frame in [0, 1] {
            let _ = header.positioner(frame, &Default::default());
        }
        if let Ok(d) = &image {
            if (d.image.width, d.image.height) == (header.columns, header.rows) {
                let _ = header.mask(&d.image, true);
            }
        }
    }
    let _ = fluoreg_io::read_dicom_series(dir.path(), None);
});
