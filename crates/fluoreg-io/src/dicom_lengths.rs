//! A pre-scan of a DICOM file's element lengths, before dicom-rs parses it.
//!
//! dicom-rs zero-fills a value's declared length before it reads the value, so a 500-byte
//! file that declares a 4 GB element makes it touch 4 GB of memory (found by fuzzing). This
//! scan walks the element headers of the two common uncompressed encodings (explicit and
//! implicit VR little endian; encapsulated pixel data included) and refuses a defined length
//! that runs past the end of the file. It only refuses what is certainly wrong: anything it
//! does not follow (another transfer syntax, a structure it cannot walk) is left to dicom-rs
//! and its errors. Written by hand because the parser that owns the format has no such bound.

use std::path::Path;

use crate::IoError;

/// Undefined length (sequences, items, encapsulated pixel data).
const UNDEFINED: u32 = 0xFFFF_FFFF;

/// VRs whose explicit header has 2 reserved bytes and a 4-byte length (PS3.5 7.1.2).
const LONG_VRS: [&[u8; 2]; 13] = [
    b"OB", b"OD", b"OF", b"OL", b"OV", b"OW", b"SQ", b"SV", b"UC", b"UN", b"UR", b"UT", b"UV",
];

/// Refuse `bytes` (the file `path`) when an element's defined length runs past its end.
pub(crate) fn check_element_lengths(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    if bytes.len() < 132 || &bytes[128..132] != b"DICM" {
        return Ok(());
    }
    let le16 = |at: usize| u16::from_le_bytes([bytes[at], bytes[at + 1]]);
    let le32 = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    // The file meta group (0002) is always explicit VR little endian; its transfer syntax
    // says how the rest is encoded.
    let (mut at, mut explicit, mut syntax) = (132usize, true, None::<String>);
    let mut in_pixel_fragments = false;
    while at + 8 <= bytes.len() {
        let (group, element) = (le16(at), le16(at + 2));
        if group != 0x0002 && syntax.is_none() {
            return Ok(()); // no transfer syntax found: not walked
        }
        if group != 0x0002 {
            match syntax.as_deref() {
                Some("1.2.840.10008.1.2.1") => explicit = true,
                Some(s) if s.starts_with("1.2.840.10008.1.2.4") || s == "1.2.840.10008.1.2.5" => {
                    explicit = true // compressed pixel data: the data set itself is explicit LE
                }
                Some("1.2.840.10008.1.2") => explicit = false,
                _ => return Ok(()), // big endian, deflated, private: left to dicom-rs
            }
        }
        let item = group == 0xFFFE;
        let (len, header) = if item || !explicit {
            (le32(at + 4), 8)
        } else if LONG_VRS.contains(&&[bytes[at + 4], bytes[at + 5]]) {
            if at + 12 > bytes.len() {
                return Ok(());
            }
            (le32(at + 8), 12)
        } else {
            (u32::from(le16(at + 6)), 8)
        };
        let vr_sq = explicit && !item && &bytes[at + 4..at + 6] == b"SQ";
        at += header;
        if item && element == 0xE0DD {
            in_pixel_fragments = false; // a sequence delimiter (also ends encapsulated data)
            continue;
        }
        if len == UNDEFINED {
            // Entered: a sequence, an item, or encapsulated pixel data (7FE0,0010).
            if (group, element) == (0x7FE0, 0x0010) {
                in_pixel_fragments = true;
            }
            continue;
        }
        let enters = !in_pixel_fragments && (vr_sq || (item && element == 0xE000));
        if len as usize > bytes.len() - at {
            return Err(IoError::format(
                path,
                format!(
                    "element ({group:04X},{element:04X}): its length of {len} bytes runs past \
                     the end of the file ({} bytes left; truncated or damaged)",
                    bytes.len() - at
                ),
            ));
        }
        if group == 0x0002 && element == 0x0010 {
            let uid = &bytes[at..at + len as usize];
            syntax = Some(
                String::from_utf8_lossy(uid)
                    .trim_end_matches(['\0', ' '])
                    .to_string(),
            );
        }
        if !enters {
            at += len as usize;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal Part 10 file: preamble, meta group with the transfer syntax, then `body`.
    fn file(syntax: &str, body: &[u8]) -> Vec<u8> {
        let mut b = vec![0u8; 128];
        b.extend(b"DICM");
        let mut uid = syntax.as_bytes().to_vec();
        if uid.len() % 2 == 1 {
            uid.push(0);
        }
        b.extend([0x02, 0x00, 0x10, 0x00]);
        b.extend(b"UI");
        b.extend((uid.len() as u16).to_le_bytes());
        b.extend(uid);
        b.extend(body);
        b
    }

    #[test]
    fn a_length_past_the_end_is_refused_and_sound_files_pass() {
        let p = Path::new("f.dcm");
        // (0028,0010) Rows US 2 bytes, then (7FE0,0010) OW of 8 bytes: sound.
        let mut body = vec![0x28, 0x00, 0x10, 0x00, b'U', b'S', 2, 0, 4, 0];
        body.extend([0xE0, 0x7F, 0x10, 0x00, b'O', b'W', 0, 0, 8, 0, 0, 0]);
        body.extend([0u8; 8]);
        assert!(check_element_lengths(p, &file("1.2.840.10008.1.2.1", &body)).is_ok());
        // The same pixel data declaring 4 GB - 2.
        let n = body.len();
        body[n - 12..n - 8].copy_from_slice(&0xFFFF_FFFEu32.to_le_bytes());
        let e = check_element_lengths(p, &file("1.2.840.10008.1.2.1", &body))
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.dcm") && e.contains("(7FE0,0010)"), "{e}");
        // Implicit VR: tag, 4-byte length.
        let mut implicit = vec![0x28, 0x00, 0x10, 0x00, 2, 0, 0, 0, 4, 0];
        implicit.extend([0x10, 0x00, 0x10, 0x00, 0, 0, 0, 0x10]);
        let e = check_element_lengths(p, &file("1.2.840.10008.1.2", &implicit)).unwrap_err();
        assert!(e.to_string().contains("(0010,0010)"), "{e}");
        // Another encoding is left to dicom-rs.
        assert!(check_element_lengths(p, &file("1.2.840.10008.1.2.2", &implicit)).is_ok());
    }

    #[test]
    fn sequences_and_encapsulated_fragments_are_walked() {
        let p = Path::new("f.dcm");
        // An undefined-length SQ with one defined-length item holding a US element, then
        // encapsulated pixel data with an empty offset table and one 4-byte fragment.
        let mut body = vec![
            0x08, 0x00, 0x15, 0x11, b'S', b'Q', 0, 0, 0xFF, 0xFF, 0xFF, 0xFF,
        ];
        body.extend([0xFE, 0xFF, 0x00, 0xE0, 10, 0, 0, 0]);
        body.extend([0x28, 0x00, 0x10, 0x00, b'U', b'S', 2, 0, 4, 0]);
        body.extend([0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0]);
        body.extend([
            0xE0, 0x7F, 0x10, 0x00, b'O', b'B', 0, 0, 0xFF, 0xFF, 0xFF, 0xFF,
        ]);
        body.extend([0xFE, 0xFF, 0x00, 0xE0, 0, 0, 0, 0]);
        body.extend([0xFE, 0xFF, 0x00, 0xE0, 4, 0, 0, 0, 1, 2, 3, 4]);
        body.extend([0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0]);
        let sound = file("1.2.840.10008.1.2.4.90", &body);
        assert!(check_element_lengths(p, &sound).is_ok());
        let mut bad = sound.clone();
        let n = bad.len();
        // The fragment's length (4) becomes 400: past the end.
        bad[n - 16..n - 12].copy_from_slice(&400u32.to_le_bytes());
        assert!(check_element_lengths(p, &bad).is_err());
    }
}
