//! Any bytes as the one compressed frame of a DICOM radiograph: the first byte picks the
//! transfer syntax (RLE, JPEG baseline, JPEG lossless, JPEG 2000), the next two the rows and
//! columns (1..=64), the rest is the encapsulated fragment. The header is well formed, so the
//! fuzzer's bytes reach the frame checks and the decoders: an error or an image of the
//! header's size, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

const SYNTAXES: [&str; 4] = [
    "1.2.840.10008.1.2.5",
    "1.2.840.10008.1.2.4.50",
    "1.2.840.10008.1.2.4.70",
    "1.2.840.10008.1.2.4.90",
];

/// One explicit-VR little-endian element with a 2-byte length.
fn short(out: &mut Vec<u8>, group: u16, element: u16, vr: &[u8; 2], value: &[u8]) {
    out.extend(group.to_le_bytes());
    out.extend(element.to_le_bytes());
    out.extend(vr);
    out.extend((value.len() as u16).to_le_bytes());
    out.extend(value);
}

/// A text value padded to even length.
fn text(s: &str) -> Vec<u8> {
    let mut v = s.as_bytes().to_vec();
    if v.len() % 2 == 1 {
        v.push(0);
    }
    v
}

fn file(syntax: &str, rows: u16, columns: u16, fragment: &[u8]) -> Vec<u8> {
    // FileMetaInformationVersion: OB, a 4-byte length, written by hand.
    let mut meta = vec![0x02, 0x00, 0x01, 0x00, b'O', b'B', 0, 0, 2, 0, 0, 0, 0, 1];
    short(
        &mut meta,
        0x0002,
        0x0002,
        b"UI",
        &text("1.2.840.10008.5.1.4.1.1.12.1"),
    );
    short(&mut meta, 0x0002, 0x0003, b"UI", &text("1.2.3.4"));
    short(&mut meta, 0x0002, 0x0010, b"UI", &text(syntax));
    let mut out = vec![0u8; 128];
    out.extend(b"DICM");
    out.extend([0x02, 0x00, 0x00, 0x00, b'U', b'L', 4, 0]);
    out.extend((meta.len() as u32).to_le_bytes());
    out.extend(meta);
    short(
        &mut out,
        0x0008,
        0x0016,
        b"UI",
        &text("1.2.840.10008.5.1.4.1.1.12.1"),
    );
    short(&mut out, 0x0008, 0x0060, b"CS", &text("XA"));
    short(&mut out, 0x0028, 0x0002, b"US", &1u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0004, b"CS", &text("MONOCHROME2 "));
    short(&mut out, 0x0028, 0x0010, b"US", &rows.to_le_bytes());
    short(&mut out, 0x0028, 0x0011, b"US", &columns.to_le_bytes());
    short(&mut out, 0x0028, 0x0100, b"US", &16u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0101, b"US", &16u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0102, b"US", &15u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0103, b"US", &0u16.to_le_bytes());
    // PixelData, encapsulated: undefined length, an empty offset table, one fragment.
    out.extend([
        0xE0, 0x7F, 0x10, 0x00, b'O', b'B', 0, 0, 0xFF, 0xFF, 0xFF, 0xFF,
    ]);
    out.extend([0xFE, 0xFF, 0x00, 0xE0, 0, 0, 0, 0]);
    let mut data = fragment.to_vec();
    if data.len() % 2 == 1 {
        data.push(0);
    }
    out.extend([0xFE, 0xFF, 0x00, 0xE0]);
    out.extend((data.len() as u32).to_le_bytes());
    out.extend(data);
    out.extend([0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0]);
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
