//! NRRD volumes (`.nrrd` with attached data, `.nhdr` with a detached data file), raw or gzip.
//!
//! Written by hand: the header is text (`field: value` lines up to a blank line) and no
//! maintained crate reads it. `space` may be LPS, RAS or LAS (and their long names); the grid
//! is converted to LPS. `space directions` are the axis vectors (spacing included), `space
//! origin` is voxel 0's centre; without them `spacings` (and an identity direction) are used.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use fluoreg::{Grid3, Volume};
use nalgebra::{Matrix3, Vector3};

use crate::header::{decode_data, next_line, nrrd_scalar, Encoding, Header, Scalar};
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

/// The `field: value` header after the magic line, up to the blank line, and the offset
/// after it. Keys are lowercased; comments and `key:=value` pairs are skipped.
fn parse_header<'a>(path: &'a Path, bytes: &[u8]) -> Result<(Header<'a>, usize), IoError> {
    if !bytes.starts_with(b"NRRD000") {
        return Err(IoError::format(
            path,
            "magic: expected an NRRD file (first line NRRD0001..NRRD0005)",
        ));
    }
    let mut fields = HashMap::new();
    let truncated = || {
        IoError::format(
            path,
            "header: expected a blank line after the fields (truncated header?)",
        )
    };
    let (_, mut at) = next_line(path, bytes, 0)?.ok_or_else(truncated)?;
    loop {
        let (line, next) = next_line(path, bytes, at)?.ok_or_else(truncated)?;
        if next > bytes.len() && !line.is_empty() {
            return Err(truncated());
        }
        at = next.min(bytes.len());
        if line.is_empty() {
            return Ok((Header { path, fields }, at));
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
}

/// The factor per axis from the header's `space` to LPS.
fn lps_from_space(h: &Header<'_>) -> Result<Vector3<f64>, IoError> {
    Ok(
        match h.opt("space").map(|s| s.to_ascii_lowercase()).as_deref() {
            None | Some("left-posterior-superior" | "lps") => Vector3::new(1.0, 1.0, 1.0),
            Some("right-anterior-superior" | "ras") => Vector3::new(-1.0, -1.0, 1.0),
            Some("left-anterior-superior" | "las") => Vector3::new(1.0, -1.0, 1.0),
            Some(other) => {
                return Err(IoError::unsupported(
                    h.path,
                    format!("space: expected LPS, RAS or LAS (patient frames), got {other}"),
                ))
            }
        },
    )
}

/// Spacing and direction from `space directions` (the axis vectors, spacing included).
fn from_space_directions(
    path: &Path,
    text: &str,
    lps: &Vector3<f64>,
) -> Result<(Vector3<f64>, Matrix3<f64>), IoError> {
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
    let axes: Vec<Vector3<f64>> = axes.iter().map(|a| a.component_mul(lps)).collect();
    let spacing = Vector3::new(axes[0].norm(), axes[1].norm(), axes[2].norm());
    if let Some(a) = (0..3).find(|&a| spacing[a] <= 0.0) {
        return Err(IoError::format(
            path,
            format!("space directions: axis {a} has zero length"),
        ));
    }
    let columns = [
        axes[0] / spacing[0],
        axes[1] / spacing[1],
        axes[2] / spacing[2],
    ];
    Ok((spacing, Matrix3::from_columns(&columns)))
}

/// A header's grid, in LPS.
struct NrrdGrid {
    sizes: Vec<usize>,
    spacing: Vector3<f64>,
    direction: Matrix3<f64>,
    origin: Vector3<f64>,
}

/// The grid: sizes, then spacing and direction (`space directions`, else `spacings` and the
/// identity), then `space origin` (voxel 0's centre), all in LPS.
fn nrrd_grid(h: &Header<'_>) -> Result<NrrdGrid, IoError> {
    let path = h.path;
    let dimension: usize = h
        .get("dimension")?
        .parse()
        .map_err(|_| IoError::format(path, "dimension: expected an integer"))?;
    if dimension != 3 {
        return Err(IoError::unsupported(
            path,
            format!("dimension: expected 3 for a volume, got {dimension}"),
        ));
    }
    let sizes: Vec<usize> = h
        .numbers("sizes", 3)
        .map_err(|_| IoError::format(path, "sizes: expected 3 positive integers"))?
        .ok_or_else(|| IoError::format(path, "sizes: missing from the header"))?;
    let lps = lps_from_space(h)?;
    let (spacing, direction) = match h.opt("space directions") {
        Some(text) => from_space_directions(path, text, &lps)?,
        None => {
            let spacing: Vec<f64> = h
                .numbers("spacings", 3)
                .map_err(|_| IoError::format(path, "spacings: expected 3 numbers"))?
                .unwrap_or(vec![1.0; 3]);
            if spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(IoError::format(
                    path,
                    format!("spacings: expected 3 finite spacings > 0 mm, got {spacing:?}"),
                ));
            }
            let spacing = Vector3::new(spacing[0], spacing[1], spacing[2]);
            (spacing, Matrix3::identity())
        }
    };
    let origin = match h.opt("space origin") {
        Some(text) => vector(text)
            .ok_or_else(|| {
                IoError::format(
                    path,
                    format!("space origin: expected (x,y,z), got `{text}`"),
                )
            })?
            .component_mul(&lps),
        None => Vector3::zeros(),
    };
    Ok(NrrdGrid {
        sizes,
        spacing,
        direction,
        origin,
    })
}

/// The element type, byte order and encoding of the data.
fn nrrd_storage(h: &Header<'_>) -> Result<(Scalar, bool, Encoding), IoError> {
    let path = h.path;
    let type_name = h.get("type")?;
    let scalar = nrrd_scalar(type_name).ok_or_else(|| {
        IoError::unsupported(
            path,
            format!(
                "type: expected a scalar type (int8 .. uint64, float, double), got {type_name}"
            ),
        )
    })?;
    let big = match h.opt("endian") {
        None | Some("little") => false,
        Some("big") => true,
        Some(other) => {
            return Err(IoError::format(
                path,
                format!("endian: expected little or big, got {other}"),
            ))
        }
    };
    let encoding = match h.get("encoding")? {
        "raw" => Encoding::Raw,
        "gzip" | "gz" => Encoding::Gzip,
        other => {
            return Err(IoError::unsupported(
                path,
                format!("encoding: expected raw or gzip, got {other}"),
            ))
        }
    };
    Ok((scalar, big, encoding))
}

/// The detached data file the header names, if any.
fn data_file(h: &Header<'_>) -> Result<Option<PathBuf>, IoError> {
    let Some(name) = h.opt("data file").or_else(|| h.opt("datafile")) else {
        return Ok(None);
    };
    if name.starts_with("LIST") || name.contains('%') {
        return Err(IoError::unsupported(
            h.path,
            format!("data file: expected one file name, got {name}"),
        ));
    }
    Ok(Some(h.path.parent().unwrap_or(Path::new(".")).join(name)))
}

/// Read a 3D NRRD volume as `f32` in the LPS frame: header, then grid and sizes (checked
/// against the limits before any data is read), then the data. Errors name the file and the
/// field.
pub fn read_nrrd(path: &Path) -> Result<Volume<f32>, IoError> {
    let bytes = crate::limits::read_file(path)?;
    let (header, at) = parse_header(path, &bytes)?;
    let NrrdGrid {
        sizes,
        spacing,
        direction,
        origin,
    } = nrrd_grid(&header)?;
    let (scalar, big, encoding) = nrrd_storage(&header)?;
    let size = crate::limits::volume_size(path, "sizes", &sizes, scalar.size)?;
    let detached;
    let (stored, data_path): (&[u8], PathBuf) = match data_file(&header)? {
        None => (&bytes[at..], path.to_path_buf()),
        Some(file) => {
            detached = crate::limits::read_file(&file)?;
            (&detached, file)
        }
    };
    let data = decode_data(&data_path, stored, encoding, size, scalar, big, |n| {
        format!("voxel {n}")
    })?;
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
