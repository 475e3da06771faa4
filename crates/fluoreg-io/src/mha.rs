//! MetaImage (`.mha`, header and data in one file) 2D images.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use fluoreg::Image2;

use crate::IoError;

fn format_error(path: &Path, message: impl Into<String>) -> IoError {
    IoError::Format {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Decodes one element from its bytes, given the byte order (`true`: most significant first).
type Decoder = fn(&[u8], bool) -> f32;

/// The `Key = Value` header of a MetaImage file and the byte offset where its data starts
/// (right after the `ElementDataFile = LOCAL` line, which ends the header).
fn parse_header(path: &Path, bytes: &[u8]) -> Result<(HashMap<String, String>, usize), IoError> {
    let mut fields = HashMap::new();
    let mut at = 0;
    while at < bytes.len() {
        let end = bytes[at..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|p| at + p)
            .ok_or_else(|| format_error(path, "header: expected an ElementDataFile line"))?;
        let line = std::str::from_utf8(&bytes[at..end])
            .map_err(|_| format_error(path, "header: expected text lines `Key = Value`"))?
            .trim();
        at = end + 1;
        let Some((key, value)) = line.split_once('=') else {
            return Err(format_error(
                path,
                format!("header line `{line}`: expected `Key = Value`"),
            ));
        };
        let (key, value) = (key.trim().to_string(), value.trim().to_string());
        if key == "ElementDataFile" {
            if value != "LOCAL" {
                return Err(format_error(
                    path,
                    format!("ElementDataFile: expected LOCAL (data in the same file), got {value}"),
                ));
            }
            return Ok((fields, at));
        }
        fields.insert(key, value);
    }
    Err(format_error(
        path,
        "header: expected an ElementDataFile line",
    ))
}

/// Read a 2D MetaImage (`.mha`) as `f32`: element types MET_UCHAR, MET_CHAR, MET_USHORT,
/// MET_SHORT, MET_UINT, MET_INT, MET_FLOAT, MET_DOUBLE, either byte order, raw or zlib
/// (`CompressedData = True`). Row 0 of the file is row 0 of the image. Errors name the file and
/// the key: a missing or malformed field, a size that disagrees with the data, non-finite
/// pixels.
pub fn read_mha_image(path: &Path) -> Result<Image2<f32>, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let (fields, offset) = parse_header(path, &bytes)?;
    let get = |key: &str| {
        fields
            .get(key)
            .ok_or_else(|| format_error(path, format!("{key}: missing from the header")))
    };
    let ndims: usize = get("NDims")?
        .parse()
        .map_err(|_| format_error(path, "NDims: expected an integer"))?;
    if ndims != 2 {
        return Err(format_error(
            path,
            format!("NDims: expected 2 for an image, got {ndims}"),
        ));
    }
    let size: Vec<usize> = get("DimSize")?
        .split_whitespace()
        .map(|v| v.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| format_error(path, "DimSize: expected two positive integers"))?;
    let [width, height] = size[..] else {
        return Err(format_error(
            path,
            "DimSize: expected two positive integers",
        ));
    };
    let (element_size, decode): (usize, Decoder) = match get("ElementType")?.as_str() {
        "MET_UCHAR" => (1, |b, _| b[0] as f32),
        "MET_CHAR" => (1, |b, _| b[0] as i8 as f32),
        "MET_USHORT" => (2, |b, msb| u16_of(b, msb) as f32),
        "MET_SHORT" => (2, |b, msb| u16_of(b, msb) as i16 as f32),
        "MET_UINT" => (4, |b, msb| u32_of(b, msb) as f32),
        "MET_INT" => (4, |b, msb| u32_of(b, msb) as i32 as f32),
        "MET_FLOAT" => (4, |b, msb| f32::from_bits(u32_of(b, msb))),
        "MET_DOUBLE" => (8, |b, msb| {
            let a: [u8; 8] = b[..8].try_into().expect("8 bytes");
            (if msb {
                f64::from_be_bytes(a)
            } else {
                f64::from_le_bytes(a)
            }) as f32
        }),
        other => {
            return Err(format_error(
                path,
                format!("ElementType: expected a scalar MET_ type (UCHAR..DOUBLE), got {other}"),
            ))
        }
    };
    let msb = fields
        .get("BinaryDataByteOrderMSB")
        .or_else(|| fields.get("ElementByteOrderMSB"))
        .is_some_and(|v| v.eq_ignore_ascii_case("true"));
    let compressed = fields
        .get("CompressedData")
        .is_some_and(|v| v.eq_ignore_ascii_case("true"));
    let raw: Vec<u8> = if compressed {
        let mut out = Vec::new();
        flate2::read::ZlibDecoder::new(&bytes[offset..])
            .read_to_end(&mut out)
            .map_err(|e| {
                format_error(path, format!("CompressedData: zlib stream unreadable: {e}"))
            })?;
        out
    } else {
        bytes[offset..].to_vec()
    };
    let expected = width * height * element_size;
    if raw.len() != expected {
        return Err(format_error(
            path,
            format!(
                "DimSize {width} x {height} of {element_size}-byte elements: expected {expected} \
                 data bytes, found {}",
                raw.len()
            ),
        ));
    }
    let data: Vec<f32> = raw
        .chunks_exact(element_size)
        .map(|b| decode(b, msb))
        .collect();
    if let Some(n) = data.iter().position(|v| !v.is_finite()) {
        return Err(format_error(
            path,
            format!(
                "pixel ({}, {}): expected a finite value, got {}",
                n % width,
                n / width,
                data[n]
            ),
        ));
    }
    Image2::new(width, height, data).map_err(|e| format_error(path, e.to_string()))
}

fn u16_of(b: &[u8], msb: bool) -> u16 {
    let a = [b[0], b[1]];
    if msb {
        u16::from_be_bytes(a)
    } else {
        u16::from_le_bytes(a)
    }
}

fn u32_of(b: &[u8], msb: bool) -> u32 {
    let a = [b[0], b[1], b[2], b[3]];
    if msb {
        u32::from_be_bytes(a)
    } else {
        u32::from_le_bytes(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn file(header: &str, data: &[u8]) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("img.mha");
        let mut bytes = header.as_bytes().to_vec();
        bytes.extend_from_slice(data);
        std::fs::write(&path, bytes).unwrap();
        (dir, path)
    }

    #[test]
    fn reads_float_short_big_endian_and_zlib() {
        let floats: Vec<u8> = [1.5f32, -2.0, 3.25, 0.0, 7.0, 8.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let h = "ObjectType = Image\nNDims = 2\nDimSize = 3 2\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n";
        let (_d, p) = file(h, &floats);
        let img = read_mha_image(&p).unwrap();
        assert_eq!((img.width, img.height), (3, 2));
        assert_eq!(img.get(2, 0), 3.25);
        assert_eq!(img.get(0, 1), 0.0);
        let shorts: Vec<u8> = [-5i16, 300].iter().flat_map(|v| v.to_be_bytes()).collect();
        let h = "NDims = 2\nDimSize = 2 1\nElementType = MET_SHORT\nBinaryDataByteOrderMSB = True\nElementDataFile = LOCAL\n";
        let (_d, p) = file(h, &shorts);
        assert_eq!(read_mha_image(&p).unwrap().data, vec![-5.0, 300.0]);
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        z.write_all(&floats).unwrap();
        let h = "NDims = 2\nDimSize = 3 2\nElementType = MET_FLOAT\nCompressedData = True\nElementDataFile = LOCAL\n";
        let (_d, p) = file(h, &z.finish().unwrap());
        assert_eq!(read_mha_image(&p).unwrap().get(0, 0), 1.5);
    }

    #[test]
    fn bad_files_name_the_file_and_the_key() {
        for (header, data, expected) in [
            (
                "NDims = 3\nDimSize = 1 1 1\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n",
                vec![0u8; 4],
                "NDims",
            ),
            (
                "NDims = 2\nDimSize = 2 2\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n",
                vec![0u8; 12],
                "expected 16 data bytes",
            ),
            (
                "NDims = 2\nDimSize = 1 1\nElementType = MET_RGB\nElementDataFile = LOCAL\n",
                vec![0u8; 3],
                "ElementType",
            ),
            (
                "NDims = 2\nDimSize = 1 1\nElementType = MET_FLOAT\nElementDataFile = img.raw\n",
                vec![],
                "LOCAL",
            ),
            (
                "NDims = 2\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n",
                vec![0u8; 4],
                "DimSize",
            ),
            (
                "NDims = 2\nDimSize = 1 1\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n",
                f32::NAN.to_le_bytes().to_vec(),
                "pixel (0, 0)",
            ),
            ("just some text", vec![], "ElementDataFile"),
        ] {
            let (_d, p) = file(header, &data);
            let e = read_mha_image(&p).unwrap_err().to_string();
            assert!(
                e.contains("img.mha") && e.contains(expected),
                "{expected}: {e}"
            );
        }
    }
}
