//! Any bytes as the one compressed frame of a DICOM radiograph: the first byte picks the
//! transfer syntax (RLE, JPEG baseline, JPEG lossless, JPEG 2000), the next two the rows and
//! columns (1..=64), the rest is the encapsulated fragment. The header is well formed, so the
//! fuzzer's bytes reach the frame checks and the decoders: an error or an image of the
//! header's size, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

#[path = "../src/dicom_bytes.rs"]
mod dicom_bytes;
use dicom_bytes::{item, short, text, xa_header, ENCAPSULATED_PIXEL_DATA, SEQUENCE_END};

const SYNTAXES: [&str; 4] = [
    "1.2.840.10008.1.2.5",
    "1.2.840.10008.1.2.4.50",
    "1.2.840.10008.1.2.4.70",
    "1.2.840.10008.1.2.4.90",
];

fn file(syntax: &str, rows: u16, columns: u16, fragment: &[u8]) -> Vec<u8> {
    let mut out = xa_header(syntax.as_bytes());
    short(&mut out, 0x0028, 0x0002, b"US", &1u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0004, b"CS", &text(b"MONOCHROME2 "));
    short(&mut out, 0x0028, 0x0010, b"US", &rows.to_le_bytes());
    short(&mut out, 0x0028, 0x0011, b"US", &columns.to_le_bytes());
    short(&mut out, 0x0028, 0x0100, b"US", &16u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0101, b"US", &16u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0102, b"US", &15u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0103, b"US", &0u16.to_le_bytes());
    // PixelData, encapsulated: an empty offset table, one fragment.
    out.extend(ENCAPSULATED_PIXEL_DATA);
    item(&mut out, &[]);
    item(&mut out, fragment);
    out.extend(SEQUENCE_END);
    out
}

fuzz_target!(|data: &[u8]| {
    let [pick, rows, columns, fragment @ ..] = data else {
        return;
    };
    let syntax = SYNTAXES[usize::from(*pick) % SYNTAXES.len()];
    let (rows, columns) = (u16::from(rows % 64) + 1, u16::from(columns % 64) + 1);
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("f.dcm");
    std::fs::write(&path, file(syntax, rows, columns, fragment)).expect("written");
    if let Ok(d) = fluoreg_io::read_dicom_image(&path, 0) {
        assert_eq!(
            (d.image.width, d.image.height),
            (usize::from(columns), usize::from(rows)),
            "an image of another size than the header's"
        );
    }
});
