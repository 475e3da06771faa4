//! NRRD volumes (`.nrrd` with attached data, `.nhdr` with a detached data file), raw or gzip.
//!
//! Written by hand: the header is text (`field: value` lines up to a blank line) and no
//! maintained crate reads it. `space` may be LPS, RAS or LAS (and their long names); the grid
//! is converted to LPS. `space directions` are the axis vectors (spacing included), `space
//! origin` is voxel 0's centre; without them `spacings` (and an identity direction) are used.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use fluoreg::{Grid3, Volume};
use nalgebra::{Matrix3, Vector3};

use crate::bytes::Fields;
use crate::IoError;

/// A parsed `(x,y,z)` vector.
fn vector(text: &str) -> Option<Vector3<f64>> {
    let inner = text.trim().strip_prefix('(')?.strip_suffix(')')?;
    let v: Vec<f64> = inner
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()?;
    (v.len() == 3 && v.iter().all(|x| x.is_finite())).then(|| Vector3::new(v[0], v[1], v[2]))
}

/// Decodes one element from its bytes, given the byte order (`true`: big endian).
type Decoder = fn(&[u8], bool) -> f32;

/// `(bytes per element, decoder)` of an NRRD `type`.
fn element_type(name: &str) -> Option<(usize, Decoder)> {
    Some(match name {
        "signed char" | "int8" | "int8_t" => (1, |b, _| b[0] as i8 as f32),
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => (1, |b, _| b[0] as f32),
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            (2, |b, e| Fields { bytes: b, big: e }.i16(0) as f32)
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => {
            (2, |b, e| Fields { bytes: b, big: e }.u16(0) as f32)
        }
        "int" | "signed int" | "int32" | "int32_t" => {
            (4, |b, e| Fields { bytes: b, big: e }.i32(0) as f32)
        }
        "uint" | "unsigned int" | "uint32" | "uint32_t" => {
            (4, |b, e| Fields { bytes: b, big: e }.u32(0) as f32)
        }
        "longlong" | "long long" | "long long int" | "signed long long" | "int64" | "int64_t" => {
            (8, |b, e| Fields { bytes: b, big: e }.i64(0) as f32)
        }
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => {
            (8, |b, e| Fields { bytes: b, big: e }.u64(0) as f32)
        }
        "float" => (4, |b, e| Fields { bytes: b, big: e }.f32(0)),
        "double" => (8, |b, e| Fields { bytes: b, big: e }.f64(0) as f32),
        _ => return None,
    })
}

/// Read a 3D NRRD volume as `f32` in the LPS frame. Errors name the file and the field.
pub fn read_nrrd(path: &Path) -> Result<Volume<f32>, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    if !bytes.starts_with(b"NRRD000") {
        return Err(IoError::format(
            path,
            "magic: expected an NRRD file (first line NRRD0001..NRRD0005)",
        ));
    }
    let mut fields: HashMap<String, String> = HashMap::new();
    let mut at = 0;
    let mut first = true;
    loop {
        let Some(end) = bytes[at..].iter().position(|&b| b == b'\n').map(|p| at + p) else {
            return Err(IoError::format(
                path,
                "header: expected a blank line after the fields (truncated header?)",
            ));
        };
        let line = std::str::from_utf8(&bytes[at..end])
            .map_err(|_| IoError::format(path, "header: expected text lines"))?
            .trim_end_matches('\r');
        at = end + 1;
        if first {
            first = false;
            continue;
        }
        if line.is_empty() {
            break;
        }
        if line.starts_with('#') || line.contains(":=") {
            continue;
        }
        let Some((key, value)) = line.split_once(':') else {
            return Err(IoError::format(
                path,
                format!("header line `{line}`: expected `field: value`"),
            ));
        };
        fields.insert(key.trim().to_ascii_lowercase(), value.trim().to_string());
    }
    let get = |key: &str| {
        fields
            .get(key)
            .ok_or_else(|| IoError::format(path, format!("{key}: missing from the header")))
    };
    let dimension: usize = get("dimension")?
        .parse()
        .map_err(|_| IoError::format(path, "dimension: expected an integer"))?;
    if dimension != 3 {
        return Err(IoError::format(
            path,
            format!("dimension: expected 3 for a volume, got {dimension}"),
        ));
    }
    let sizes: Vec<usize> = get("sizes")?
        .split_whitespace()
        .map(|s| s.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| IoError::format(path, "sizes: expected 3 positive integers"))?;
    if sizes.len() != 3 || sizes.contains(&0) {
        return Err(IoError::format(
            path,
            format!("sizes: expected 3 positive integers, got {sizes:?}"),
        ));
    }
    let type_name = get("type")?;
    let (element_size, decode) = element_type(type_name).ok_or_else(|| {
        IoError::format(
            path,
            format!(
                "type: expected a scalar type (int8 .. uint64, float, double), got {type_name}"
            ),
        )
    })?;
    let big = match fields.get("endian").map(String::as_str) {
        None | Some("little") => false,
        Some("big") => true,
        Some(other) => {
            return Err(IoError::format(
                path,
                format!("endian: expected little or big, got {other}"),
            ))
        }
    };
    let gzip = match get("encoding")?.as_str() {
        "raw" => false,
        "gzip" | "gz" => true,
        other => {
            return Err(IoError::format(
                path,
                format!("encoding: expected raw or gzip, got {other}"),
            ))
        }
    };
    // Geometry: space directions (with spacing) and origin, else spacings.
    let lps_from_space = match fields
        .get("space")
        .map(|s| s.to_ascii_lowercase())
        .as_deref()
    {
        None => Vector3::new(1.0, 1.0, 1.0),
        Some("left-posterior-superior" | "lps") => Vector3::new(1.0, 1.0, 1.0),
        Some("right-anterior-superior" | "ras") => Vector3::new(-1.0, -1.0, 1.0),
        Some("left-anterior-superior" | "las") => Vector3::new(1.0, -1.0, 1.0),
        Some(other) => {
            return Err(IoError::format(
                path,
                format!("space: expected LPS, RAS or LAS (patient frames), got {other}"),
            ))
        }
    };
    let (spacing, direction) = match fields.get("space directions") {
        Some(text) => {
            let axes: Vec<Vector3<f64>> = text
                .split(')')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(|s| vector(&format!("{s})")))
                .collect::<Option<_>>()
                .ok_or_else(|| {
                    IoError::format(
                        path,
                        format!("space directions: expected three (x,y,z) vectors, got `{text}`"),
                    )
                })?;
            if axes.len() != 3 {
                return Err(IoError::format(
                    path,
                    format!(
                        "space directions: expected three vectors, got {}",
                        axes.len()
                    ),
                ));
            }
            let axes: Vec<Vector3<f64>> = axes
                .iter()
                .map(|a| a.component_mul(&lps_from_space))
                .collect();
            let spacing = Vector3::new(axes[0].norm(), axes[1].norm(), axes[2].norm());
            if let Some(a) = (0..3).find(|&a| spacing[a] <= 0.0) {
                return Err(IoError::format(
                    path,
                    format!("space directions: axis {a} has zero length"),
                ));
            }
            let direction = Matrix3::from_columns(&[
                axes[0] / spacing[0],
                axes[1] / spacing[1],
                axes[2] / spacing[2],
            ]);
            (spacing, direction)
        }
        None => {
            let spacing: Vec<f64> = match fields.get("spacings") {
                Some(text) => text
                    .split_whitespace()
                    .map(|s| s.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| IoError::format(path, "spacings: expected 3 numbers"))?,
                None => vec![1.0; 3],
            };
            if spacing.len() != 3 || spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(IoError::format(
                    path,
                    format!("spacings: expected 3 finite spacings > 0 mm, got {spacing:?}"),
                ));
            }
            (
                Vector3::new(spacing[0], spacing[1], spacing[2]),
                Matrix3::identity(),
            )
        }
    };
    let origin = match fields.get("space origin") {
        Some(text) => vector(text)
            .ok_or_else(|| {
                IoError::format(
                    path,
                    format!("space origin: expected (x,y,z), got `{text}`"),
                )
            })?
            .component_mul(&lps_from_space),
        None => Vector3::zeros(),
    };
    let detached = fields.get("data file").or_else(|| fields.get("datafile"));
    let (stored, data_path): (Vec<u8>, PathBuf) = match detached {
        None => (bytes[at..].to_vec(), path.to_path_buf()),
        Some(name) => {
            if name.starts_with("LIST") || name.contains('%') {
                return Err(IoError::format(
                    path,
                    format!("data file: expected one file name, got {name}"),
                ));
            }
            let file = path.parent().unwrap_or(Path::new(".")).join(name);
            (
                std::fs::read(&file).map_err(|e| IoError::io(&file, e))?,
                file,
            )
        }
    };
    let raw = if gzip {
        let mut out = Vec::new();
        flate2::read::MultiGzDecoder::new(&stored[..])
            .read_to_end(&mut out)
            .map_err(|e| {
                IoError::format(&data_path, format!("encoding gzip: unreadable stream: {e}"))
            })?;
        out
    } else {
        stored
    };
    let count = sizes[0] * sizes[1] * sizes[2];
    let expected = count * element_size;
    // A detached raw file may hold more (byte skip); an attached one must be exact.
    if raw.len() != expected {
        return Err(IoError::format(
            &data_path,
            format!(
                "sizes {sizes:?} of {element_size}-byte {type_name}: expected {expected} data bytes, found {}",
                raw.len()
            ),
        ));
    }
    let data: Vec<f32> = raw
        .chunks_exact(element_size)
        .map(|b| decode(b, big))
        .collect();
    if let Some(n) = data.iter().position(|v| !v.is_finite()) {
        return Err(IoError::format(
            &data_path,
            format!("voxel {n}: expected a finite value, got {}", data[n]),
        ));
    }
    let grid = Grid3::new([sizes[0], sizes[1], sizes[2]], spacing, origin, direction)
        .map_err(|e| IoError::format(path, format!("geometry (sizes, space directions): {e}")))?;
    Volume::new(grid, data).map_err(|e| IoError::format(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn nrrd(header: &str, data: &[u8]) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.nrrd");
        let mut bytes = header.as_bytes().to_vec();
        bytes.extend_from_slice(data);
        std::fs::write(&path, bytes).unwrap();
        (dir, path)
    }

    const RAS: &str = "NRRD0004\n# a comment\ntype: short\ndimension: 3\nspace: right-anterior-superior\nsizes: 2 2 2\nspace directions: (-0.5,0,0) (0,-0.5,0) (0,0,2.5)\nkinds: domain domain domain\nendian: little\nencoding: ENC\nspace origin: (10,20,-30)\n\n";

    #[test]
    fn ras_headers_become_lps_and_gzip_reads_the_same() {
        let values: Vec<i16> = (0..8).map(|v| v * 100 - 300).collect();
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let (_d, p) = nrrd(&RAS.replace("ENC", "raw"), &raw);
        let v = read_nrrd(&p).unwrap();
        assert_eq!(v.data, values.iter().map(|&x| x as f32).collect::<Vec<_>>());
        assert!((v.grid.spacing_mm - Vector3::new(0.5, 0.5, 2.5)).norm() < 1e-12);
        // RAS (-0.5, 0, 0) per i is LPS (+0.5, 0, 0); the origin RAS (10, 20, -30) is LPS
        // (-10, -20, -30).
        assert!((v.grid.direction - Matrix3::identity()).abs().max() < 1e-12);
        assert!((v.grid.origin_mm - Vector3::new(-10.0, -20.0, -30.0)).norm() < 1e-12);
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(&raw).unwrap();
        let (_d, p) = nrrd(&RAS.replace("ENC", "gzip"), &gz.finish().unwrap());
        assert_eq!(read_nrrd(&p).unwrap().data, v.data);
    }

    #[test]
    fn bad_headers_name_the_field() {
        let raw = [0u8; 16];
        let ok = RAS.replace("ENC", "raw");
        for (header, data, expected) in [
            (
                RAS.replace("ENC", "raw"),
                &raw[..8],
                "expected 16 data bytes",
            ),
            (RAS.replace("ENC", "bzip2"), &raw[..], "encoding"),
            (ok.replace("type: short", "type: block"), &raw[..], "type"),
            (
                ok.replace("dimension: 3", "dimension: 2"),
                &raw[..],
                "dimension",
            ),
            (ok.replace("(0,0,2.5)", "(0,0,0)"), &raw[..], "zero length"),
            (
                ok.replace("right-anterior-superior", "scanner-xyz"),
                &raw[..],
                "space",
            ),
            (
                "NRRD0004\ntype: short\n".to_string(),
                &raw[..],
                "blank line",
            ),
            ("P5 not nrrd\n".to_string(), &raw[..], "magic"),
        ] {
            let (_d, p) = nrrd(&header, data);
            let e = read_nrrd(&p).unwrap_err().to_string();
            assert!(
                e.contains("v.nrrd") && e.contains(expected),
                "{expected}: {e}"
            );
        }
    }
}
