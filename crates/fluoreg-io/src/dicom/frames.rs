//! The pixel data checked against the header before a decoder sees it: native data long
//! enough for Rows x Columns x frames, and compressed frames whose own structure agrees with
//! the header (RLE segment headers and segments, JPEG and JPEG 2000 image sizes), so that a
//! damaged or lying file is an error naming it, never a decoder's panic or a scrambled image.

use std::path::Path;

use dicom_dictionary_std::tags;
use dicom_object::DefaultDicomObject;

use crate::IoError;

/// Refuses native (uncompressed) pixel data shorter than its attributes say, before the
/// decoder allocates the whole image for it: a few hundred bytes that claim 16384^2 pixels
/// would otherwise cost a gigabyte (found by fuzzing). Encapsulated (compressed) data has no
/// such bound beyond the limits.
pub(super) fn check_native_pixel_length(
    obj: &DefaultDicomObject,
    path: &Path,
) -> Result<(), IoError> {
    let Some(len) = obj
        .element_opt(tags::PIXEL_DATA)
        .ok()
        .flatten()
        .and_then(|e| e.header().len.get())
    else {
        return Ok(()); // encapsulated (undefined length) or absent: the decoder says
    };
    let attribute = |tag, default: u64| {
        obj.element_opt(tag)
            .ok()
            .flatten()
            .and_then(|e| e.to_int::<u64>().ok())
            .unwrap_or(default)
    };
    let bits: u128 = [
        attribute(tags::ROWS, 0),
        attribute(tags::COLUMNS, 0),
        attribute(tags::NUMBER_OF_FRAMES, 1),
        attribute(tags::SAMPLES_PER_PIXEL, 1),
        attribute(tags::BITS_ALLOCATED, 16),
    ]
    .iter()
    .map(|&v| v as u128)
    .product();
    let needed = bits.div_ceil(8);
    if (len as u128) < needed {
        return Err(IoError::format(
            path,
            format!(
                "PixelData: {len} bytes, but Rows x Columns x NumberOfFrames x SamplesPerPixel x \
                 BitsAllocated need {needed} (truncated or damaged)"
            ),
        ));
    }
    Ok(())
}

/// Compressed frames checked against the header before a decoder sees them: an RLE frame's
/// segment header (PS3.5 G.3.1: the segment count that SamplesPerPixel x BitsAllocated / 8
/// gives, at most 15, the first offset 64, offsets increasing and within the fragment), and a
/// JPEG or JPEG 2000 frame's own size (its SOF or SIZ marker) against Rows x Columns, so
/// that neither an offset that lies nor a smaller image is read as the header's.
pub(super) fn check_encapsulated_frames(
    obj: &DefaultDicomObject,
    path: &Path,
) -> Result<(), IoError> {
    let syntax = obj
        .meta()
        .transfer_syntax()
        .trim_end_matches('\0')
        .to_string();
    let Some(fragments) = obj
        .element_opt(tags::PIXEL_DATA)
        .ok()
        .flatten()
        .and_then(|e| e.value().fragments())
    else {
        return Ok(());
    };
    let attribute = |tag, default: usize| {
        obj.element_opt(tag)
            .ok()
            .flatten()
            .and_then(|e| e.to_int::<usize>().ok())
            .unwrap_or(default)
    };
    let (rows, columns) = (attribute(tags::ROWS, 0), attribute(tags::COLUMNS, 0));
    let segments =
        attribute(tags::SAMPLES_PER_PIXEL, 1) * attribute(tags::BITS_ALLOCATED, 8).div_ceil(8);
    for (k, fragment) in fragments.iter().enumerate() {
        let at =
            |what: String| IoError::format(path, format!("PixelData fragment {}: {what}", k + 1));
        if syntax == "1.2.840.10008.1.2.5" {
            check_rle_header(fragment, segments).map_err(at)?;
            check_rle_segments(fragment, segments, rows * columns).map_err(at)?;
        } else if let Some((w, h)) = compressed_size(fragment) {
            if (w, h) != (columns, rows) {
                return Err(at(format!(
                    "its compressed image is {w} x {h} px, the header's Columns x Rows {columns} x {rows}"
                )));
            }
        }
    }
    Ok(())
}

/// An RLE frame's 64-byte header: `segments` segments, offsets from 64 up, inside the data.
fn check_rle_header(fragment: &[u8], segments: usize) -> Result<(), String> {
    let word = |i: usize| {
        fragment
            .get(4 * i..4 * i + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    let count = word(0).ok_or("RLE header: expected 64 bytes, the fragment is shorter")?;
    if fragment.len() < 64 {
        return Err(format!(
            "RLE header: expected 64 bytes, got {}",
            fragment.len()
        ));
    }
    if count != segments || !(1..=15).contains(&count) {
        return Err(format!(
            "RLE header: {count} segments, expected {segments} (SamplesPerPixel x BitsAllocated / 8, at most 15)"
        ));
    }
    let mut previous = 0;
    for i in 1..=count {
        let offset = word(i).unwrap_or(0);
        let first_ok = i > 1 || offset == 64;
        if !first_ok || offset <= previous || offset >= fragment.len() {
            return Err(format!(
                "RLE header: segment {i} at offset {offset}, expected {} within the fragment's {} bytes",
                if i == 1 { "64".to_string() } else { format!("above {previous}") },
                fragment.len()
            ));
        }
        previous = offset;
    }
    Ok(())
}

/// Each RLE segment (after a header [`check_rle_header`] passed) decodes, by PackBits
/// (PS3.5 G.3.1: a byte `n` in 0..=127 copies the next `n + 1`, -127..=-1 repeats the next one
/// `1 - n` times, -128 does nothing), to at least `pixels` bytes within its own bytes: a
/// segment that ends early would leave the decoder's output short.
fn check_rle_segments(fragment: &[u8], segments: usize, pixels: usize) -> Result<(), String> {
    let offset = |i: usize| {
        let b = &fragment[4 * i..4 * i + 4];
        u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize
    };
    for i in 1..=segments {
        let end = if i < segments {
            offset(i + 1)
        } else {
            fragment.len()
        };
        let segment = &fragment[offset(i)..end];
        let (mut at, mut produced) = (0usize, 0usize);
        while produced < pixels && at < segment.len() {
            let n = segment[at] as i8;
            at += 1;
            if n >= 0 {
                let run = (n as usize + 1).min(segment.len() - at);
                produced += run;
                at += n as usize + 1;
            } else if n != -128 {
                if at < segment.len() {
                    produced += (1 - isize::from(n)) as usize;
                }
                at += 1;
            }
        }
        if produced < pixels {
            return Err(format!(
                "RLE segment {i} decodes to {produced} bytes, expected Rows x Columns = {pixels}"
            ));
        }
    }
    Ok(())
}

/// The width and height a JPEG (its SOF marker) or JPEG 2000 codestream (its SIZ marker)
/// states, when the fragment starts one.
fn compressed_size(fragment: &[u8]) -> Option<(usize, usize)> {
    let be16 = |i: usize| {
        fragment
            .get(i..i + 2)
            .map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
    };
    let be32 = |i: usize| {
        fragment
            .get(i..i + 4)
            .map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    match fragment.get(0..4)? {
        // JPEG 2000 codestream: SOC, then SIZ: Lsiz Rsiz Xsiz Ysiz XOsiz YOsiz.
        [0xFF, 0x4F, 0xFF, 0x51] => {
            let (x, y, xo, yo) = (be32(8)?, be32(12)?, be32(16)?, be32(20)?);
            Some((x.checked_sub(xo)?, y.checked_sub(yo)?))
        }
        [0xFF, 0xD8, ..] => {
            // Walk the marker segments to the first SOFn (not DHT C4, JPG C8, DAC CC).
            let mut i = 2;
            while i + 4 <= fragment.len() {
                if fragment[i] != 0xFF {
                    return None;
                }
                let marker = fragment[i + 1];
                let length = be16(i + 2)?;
                if (0xC0..=0xCF).contains(&marker) && ![0xC4, 0xC8, 0xCC].contains(&marker) {
                    return Some((be16(i + 7)?, be16(i + 5)?));
                }
                i += 2 + length;
            }
            None
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::read_dicom_image;
    use dicom_core::value::PixelFragmentSequence;
    use dicom_core::{DataElement, VR};
    use fluoreg::Image2;
    use std::path::PathBuf;

    /// A 96 x 96 XA file written by fluoreg, its pixel data replaced by `fragment` under the
    /// transfer syntax `syntax`: what a damaged or lying compressed file looks like.
    fn encapsulated(dir: &Path, syntax: &str, fragment: Vec<u8>) -> PathBuf {
        let path = dir.join("native.dcm");
        let positioner = fluoreg::Positioner::from_camera(
            &fluoreg::CArm::new(850.0, 1020.0, 96, 96, 2.0)
                .camera()
                .unwrap(),
        )
        .unwrap();
        crate::write_xray_dicom(
            &path,
            &Image2::filled(96, 96, 100.0),
            &positioner,
            crate::XrayModality::Xa,
            None,
            fluoreg::IntensityModel::Processed,
        )
        .unwrap();
        let mut obj = dicom_object::open_file(&path).unwrap();
        obj.put(DataElement::new(
            tags::PIXEL_DATA,
            VR::OB,
            dicom_core::DicomValue::from(PixelFragmentSequence::new(vec![], vec![fragment])),
        ));
        obj.update_meta(|m| m.transfer_syntax = syntax.to_string());
        let out = dir.join("encapsulated.dcm");
        obj.write_to_file(&out).unwrap();
        out
    }

    /// An RLE header: `count`, then the offsets (the rest zero), then `data` bytes.
    fn rle(count: u32, offsets: &[u32], data: usize) -> Vec<u8> {
        let mut words = [0u32; 16];
        words[0] = count;
        words[1..=offsets.len()].copy_from_slice(offsets);
        let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        bytes.resize(64 + data, 0);
        bytes
    }

    #[test]
    fn rle_headers_that_lie_are_refused_naming_the_segment() {
        let dir = tempfile::tempdir().unwrap();
        // 16-bit greyscale: 2 segments. Fifteen segments, an offset past the data, a first
        // offset that is not 64, offsets that go back: each an error, never a panic.
        for (fragment, expected) in [
            (rle(15, &[64; 15], 100), "15 segments, expected 2"),
            (
                rle(2, &[64, 1 << 30], 100),
                "segment 2 at offset 1073741824",
            ),
            (
                rle(2, &[70, 80], 100),
                "segment 1 at offset 70, expected 64",
            ),
            (
                rle(2, &[64, 64], 100),
                "segment 2 at offset 64, expected above 64",
            ),
            (vec![2, 0, 0], "expected 64 bytes"),
        ] {
            let path = encapsulated(dir.path(), "1.2.840.10008.1.2.5", fragment);
            let e = read_dicom_image(&path, 0).unwrap_err().to_string();
            assert!(
                e.contains("encapsulated.dcm") && e.contains(expected),
                "{e}"
            );
        }
    }

    #[test]
    fn a_valid_rle_frame_passes_the_checks_and_decodes() {
        let dir = tempfile::tempdir().unwrap();
        // 96 x 96 px of stored value 100: each segment 72 replicate runs of 128 bytes
        // (control -127), the high bytes 0, the low bytes 100.
        let segment = |byte: u8| -> Vec<u8> { (0..72).flat_map(|_| [0x81, byte]).collect() };
        let (high, low) = (segment(0), segment(100));
        let mut fragment = rle(2, &[64, 64 + high.len() as u32], 0);
        fragment.extend(high);
        fragment.extend(low);
        let path = encapsulated(dir.path(), "1.2.840.10008.1.2.5", fragment);
        let image = read_dicom_image(&path, 0).unwrap().image;
        assert_eq!((image.width, image.height), (96, 96));
        assert!(
            image.data.iter().all(|&v| v == image.data[0]),
            "one stored value throughout"
        );
    }

    #[test]
    fn a_smaller_compressed_image_than_the_header_says_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        // A JPEG's SOI, then an SOF0 of a 40 x 40 image, in a 96 x 96 header.
        let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x04, 0x00, 0x00];
        jpeg.extend([
            0xFF, 0xC0, 0x00, 0x0B, 0x08, 0x00, 40, 0x00, 40, 0x01, 0x01, 0x11, 0x00,
        ]);
        jpeg.extend([0xFF, 0xD9]);
        let path = encapsulated(dir.path(), "1.2.840.10008.1.2.4.50", jpeg);
        let e = read_dicom_image(&path, 0).unwrap_err().to_string();
        assert!(e.contains("40 x 40 px") && e.contains("96 x 96"), "{e}");
        // A JPEG 2000 codestream of 40 x 40: its SIZ marker says so.
        let mut j2k = vec![0xFF, 0x4F, 0xFF, 0x51, 0x00, 0x29, 0x00, 0x00];
        for v in [40u32, 40, 0, 0, 40, 40, 0, 0] {
            j2k.extend(v.to_be_bytes());
        }
        let path = encapsulated(dir.path(), "1.2.840.10008.1.2.4.90", j2k);
        let e = read_dicom_image(&path, 0).unwrap_err().to_string();
        assert!(e.contains("40 x 40 px"), "{e}");
        assert_eq!(
            compressed_size(&[0xFF, 0xD8, 0x12]),
            None,
            "not a marker: no size"
        );
    }
}

#[cfg(test)]
mod properties {
    use super::{check_rle_header, check_rle_segments, compressed_size};
    use proptest::prelude::*;

    proptest! {
        /// The header readers take numbers from any bytes without panicking.
        #[test]
        fn any_bytes_give_an_answer_never_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200), segments in 1usize..4) {
            if check_rle_header(&bytes, segments).is_ok() {
                let _ = check_rle_segments(&bytes, segments, 16);
            }
            let _ = compressed_size(&bytes);
        }

        /// Every header that follows PS3.5 G.3.1 passes: the count, 64 first, increasing
        /// offsets inside the fragment.
        #[test]
        fn a_well_formed_rle_header_passes(segments in 1usize..=15, gaps in proptest::collection::vec(1u32..50, 15), tail in 1usize..50) {
            let mut offsets = vec![64u32];
            for g in &gaps[..segments - 1] {
                offsets.push(offsets.last().unwrap() + g);
            }
            let mut words = [0u32; 16];
            words[0] = segments as u32;
            words[1..=segments].copy_from_slice(&offsets);
            let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            bytes.resize(*offsets.last().unwrap() as usize + tail, 0);
            prop_assert_eq!(check_rle_header(&bytes, segments), Ok(()));
        }
    }
}
