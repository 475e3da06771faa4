//! Any bytes as a multi-frame DICOM cine (an X-ray angiography run): the first bytes pick the
//! encoding (native, or RLE with one fragment per frame and a basic offset table), the rows
//! and columns (1..=16), the NumberOfFrames text (small counts, zero, huge or non-numbers),
//! the per-frame PositionerPrimaryAngleIncrement and FrameTime texts; the rest is the pixel
//! data. The header is otherwise well formed, so the bytes reach the frame counting, the
//! per-frame geometry and the decoders: an error or frames of the header's size, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

#[path = "../src/dicom_bytes.rs"]
mod dicom_bytes;
use dicom_bytes::{item, short, text, xa_header, ENCAPSULATED_PIXEL_DATA, SEQUENCE_END};

struct Fields<'a> {
    rle: bool,
    rows: u16,
    columns: u16,
    frames: Vec<u8>,
    angles: &'a [u8],
    frame_time: &'a [u8],
    pixels: &'a [u8],
}

fn file(f: &Fields) -> Vec<u8> {
    let syntax: &[u8] = if f.rle {
        b"1.2.840.10008.1.2.5"
    } else {
        b"1.2.840.10008.1.2.1"
    };
    let mut out = xa_header(syntax);
    short(&mut out, 0x0018, 0x1063, b"DS", &text(f.frame_time));
    short(&mut out, 0x0018, 0x1110, b"DS", &text(b"1000"));
    short(&mut out, 0x0018, 0x1111, b"DS", &text(b"750"));
    short(&mut out, 0x0018, 0x1510, b"DS", &text(b"10"));
    short(&mut out, 0x0018, 0x1511, b"DS", &text(b"-5"));
    short(&mut out, 0x0018, 0x1521, b"DS", &text(f.angles));
    short(&mut out, 0x0018, 0x1164, b"DS", &text(b"0.3\\0.3"));
    short(&mut out, 0x0028, 0x0002, b"US", &1u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0004, b"CS", &text(b"MONOCHROME2 "));
    short(&mut out, 0x0028, 0x0008, b"IS", &text(&f.frames));
    short(&mut out, 0x0028, 0x0010, b"US", &f.rows.to_le_bytes());
    short(&mut out, 0x0028, 0x0011, b"US", &f.columns.to_le_bytes());
    short(&mut out, 0x0028, 0x0100, b"US", &8u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0101, b"US", &8u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0102, b"US", &7u16.to_le_bytes());
    short(&mut out, 0x0028, 0x0103, b"US", &0u16.to_le_bytes());
    if f.rle {
        // Fragments of the fuzzer's sizes, the offset table listing where each starts.
        out.extend(ENCAPSULATED_PIXEL_DATA);
        let chunks: Vec<&[u8]> = f.pixels.chunks(f.pixels.len().div_ceil(3).max(1)).collect();
        let mut table = Vec::new();
        let mut at = 0u32;
        for c in &chunks {
            table.extend(at.to_le_bytes());
            at += 8 + c.len().next_multiple_of(2) as u32;
        }
        item(&mut out, &table);
        for c in chunks {
            item(&mut out, c);
        }
        out.extend(SEQUENCE_END);
    } else {
        let mut data = f.pixels.to_vec();
        if data.len() % 2 == 1 {
            data.push(0);
        }
        out.extend([0xE0, 0x7F, 0x10, 0x00, b'O', b'B', 0, 0]);
        out.extend((data.len() as u32).to_le_bytes());
        out.extend(data);
    }
    out
}

/// The NumberOfFrames text: mostly small counts, sometimes zero, huge or the fuzzer's text.
fn frames_text(pick: u8, raw: &[u8]) -> Vec<u8> {
    match pick % 8 {
        0 => b"0".to_vec(),
        1 => b"2147483647".to_vec(),
        2 => raw.to_vec(),
        k => (k - 2).to_string().into_bytes(),
    }
}

fuzz_target!(|data: &[u8]| {
    let [pick, rows, columns, frames, rest @ ..] = data else {
        return;
    };
    // Two texts separated by 0 bytes, then the pixels.
    let mut parts = rest.splitn(3, |&b| b == 0);
    let (angles, frame_time) = (parts.next().unwrap_or(b""), parts.next().unwrap_or(b""));
    let pixels = parts.next().unwrap_or(b"");
    let fields = Fields {
        rle: pick & 1 == 1,
        rows: u16::from(rows % 16) + 1,
        columns: u16::from(columns % 16) + 1,
        frames: frames_text(*frames, &angles[..angles.len().min(12)]),
        angles,
        frame_time,
        pixels,
    };
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("cine.dcm");
    std::fs::write(&path, file(&fields)).expect("written");
    let size = (usize::from(fields.columns), usize::from(fields.rows));
    if let Ok((frames, first)) = fluoreg_io::read_dicom_cine(&path) {
        assert!(!frames.is_empty(), "a cine of no frames");
        for f in &frames {
            assert_eq!(
                (f.width, f.height),
                size,
                "a frame of another size than the header's"
            );
        }
        assert_eq!((first.image.width, first.image.height), size);
    }
    for frame in [0, 1, 5] {
        let _ = fluoreg_io::read_dicom_image(&path, frame);
    }
    if let Ok(header) = fluoreg_io::xray_header::read_xray_header(&path) {
        for frame in [0, 1, 2, 1000] {
            let _ = header.positioner(frame, &Default::default());
        }
    }
});
