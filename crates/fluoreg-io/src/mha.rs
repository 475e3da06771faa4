//! MetaImage: `.mha` (header and data in one file) and `.mhd` (header, with the data in the
//! file `ElementDataFile` names), 2D images and 3D volumes, read and written.
//!
//! Written by hand: the format is a dozen `Key = Value` lines before raw or zlib data, and no
//! maintained crate reads it. Its world frame is ITK's, LPS; `TransformMatrix` lists the
//! direction of axis 0, then of axis 1, then of axis 2 (ITK's order), so they are the columns
//! of the grid's direction matrix.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use fluoreg::{Grid3, Image2, Volume};
use nalgebra::{Matrix3, Vector3};

use crate::header::{decode_data, metaimage_scalar, next_line, truncate, Encoding, Header, Scalar};
use crate::{atomic_write, IoError};

/// Header fields, the detached data file (if any) and the offset of attached data.
type ParsedHeader<'a> = (Header<'a>, Option<PathBuf>, usize);

/// The `Key = Value` header, where the data is (`None`: in this file, from the offset), and
/// the byte offset after the header (the `ElementDataFile` line ends it).
fn parse_header<'a>(path: &'a Path, bytes: &[u8]) -> Result<ParsedHeader<'a>, IoError> {
    let mut fields = HashMap::new();
    let mut at = 0;
    while let Some((line, next)) = next_line(path, bytes, at)? {
        at = next.min(bytes.len());
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let Some((key, value)) = line.split_once('=') else {
            return Err(IoError::format(
                path,
                format!("header line `{}`: expected `Key = Value`", truncate(line)),
            ));
        };
        let (key, value) = (key.trim().to_string(), value.trim().to_string());
        if key == "ElementDataFile" {
            let data_file = if value == "LOCAL" {
                None
            } else if value.contains(' ') || value.starts_with("LIST") {
                return Err(IoError::format(
                    path,
                    format!("ElementDataFile: expected LOCAL or one file name, got {value}"),
                ));
            } else {
                Some(path.parent().unwrap_or(Path::new(".")).join(value))
            };
            return Ok((Header { path, fields }, data_file, at));
        }
        fields.insert(key, value);
    }
    Err(IoError::format(
        path,
        "header: expected an ElementDataFile line",
    ))
}

/// A MetaImage's contents before they become an image or a volume.
struct MetaImage {
    dims: Vec<usize>,
    spacing: Vec<f64>,
    offset: Vec<f64>,
    /// Row-major `n x n`, axis directions consecutive (ITK's order).
    transform: Vec<f64>,
    data: Vec<f32>,
}

/// The grid of a header: sizes, spacing, offset and axis directions, checked.
struct MetaGrid {
    dims: Vec<usize>,
    spacing: Vec<f64>,
    offset: Vec<f64>,
    transform: Vec<f64>,
}

fn meta_grid(h: &Header<'_>) -> Result<MetaGrid, IoError> {
    let path = h.path;
    let ndims: usize = h
        .get("NDims")?
        .parse()
        .map_err(|_| IoError::format(path, "NDims: expected an integer"))?;
    if !(2..=3).contains(&ndims) {
        return Err(IoError::unsupported(
            path,
            format!("NDims: expected 2 (an image) or 3 (a volume), got {ndims}"),
        ));
    }
    let dims: Vec<usize> = h
        .numbers("DimSize", ndims)?
        .ok_or_else(|| IoError::format(path, "DimSize: missing from the header"))?;
    let spacing: Vec<f64> = h
        .numbers("ElementSpacing", ndims)?
        .or(h.numbers("ElementSize", ndims)?)
        .unwrap_or(vec![1.0; ndims]);
    if let Some(s) = spacing.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
        return Err(IoError::format(
            path,
            format!("ElementSpacing: expected finite spacings > 0 mm, got {s}"),
        ));
    }
    let offset: Vec<f64> = h
        .numbers("Offset", ndims)?
        .or(h.numbers("Origin", ndims)?)
        .or(h.numbers("Position", ndims)?)
        .unwrap_or(vec![0.0; ndims]);
    let identity = || {
        (0..ndims * ndims)
            .map(|i| if i % (ndims + 1) == 0 { 1.0 } else { 0.0 })
            .collect()
    };
    let transform: Vec<f64> = h
        .numbers("TransformMatrix", ndims * ndims)?
        .or(h.numbers("Rotation", ndims * ndims)?)
        .or(h.numbers("Orientation", ndims * ndims)?)
        .unwrap_or_else(identity);
    if offset.iter().chain(&transform).any(|v| !v.is_finite()) {
        return Err(IoError::format(
            path,
            "Offset/TransformMatrix: expected finite numbers",
        ));
    }
    Ok(MetaGrid {
        dims,
        spacing,
        offset,
        transform,
    })
}

/// The element type and byte order of a header.
fn meta_scalar(h: &Header<'_>) -> Result<(Scalar, bool), IoError> {
    let channels = h.opt("ElementNumberOfChannels");
    if channels.is_some_and(|c| c != "1") {
        return Err(IoError::unsupported(
            h.path,
            format!(
                "ElementNumberOfChannels: expected 1 (scalar), got {}",
                channels.unwrap_or("")
            ),
        ));
    }
    let name = h.get("ElementType")?;
    let scalar = metaimage_scalar(name).ok_or_else(|| {
        IoError::unsupported(
            h.path,
            format!("ElementType: expected a scalar MET_ type (MET_CHAR..MET_DOUBLE), got {name}"),
        )
    })?;
    let msb = h
        .opt("BinaryDataByteOrderMSB")
        .or_else(|| h.opt("ElementByteOrderMSB"))
        .is_some_and(|v| v.eq_ignore_ascii_case("true"));
    Ok((scalar, msb))
}

/// The name of element `n` of a grid, for messages.
fn element_name(dims: &[usize], n: usize) -> String {
    if dims.len() == 2 {
        format!("pixel ({}, {})", n % dims[0], n / dims[0])
    } else {
        let (i, j, k) = (n % dims[0], n / dims[0] % dims[1], n / (dims[0] * dims[1]));
        format!("voxel ({i}, {j}, {k})")
    }
}

/// Header, then grid and sizes (checked against the limits before any data is read), then
/// the data.
fn read_meta(path: &Path) -> Result<MetaImage, IoError> {
    let bytes = crate::limits::read_file(path)?;
    let (header, data_file, offset) = parse_header(path, &bytes)?;
    let grid = meta_grid(&header)?;
    let (scalar, msb) = meta_scalar(&header)?;
    let size = if grid.dims.len() == 2 {
        crate::limits::image_size(path, "DimSize", &grid.dims, scalar.size)?
    } else {
        crate::limits::volume_size(path, "DimSize", &grid.dims, scalar.size)?
    };
    let encoding = match header.opt("CompressedData") {
        Some(v) if v.eq_ignore_ascii_case("true") => Encoding::Zlib,
        _ => Encoding::Raw,
    };
    let detached;
    let (stored, data_path): (&[u8], &Path) = match &data_file {
        None => (&bytes[offset..], path),
        Some(file) => {
            detached = crate::limits::read_file(file)?;
            (&detached, file.as_path())
        }
    };
    let data = decode_data(data_path, stored, encoding, size, scalar, msb, |n| {
        element_name(&grid.dims, n)
    })?;
    Ok(MetaImage {
        dims: grid.dims,
        spacing: grid.spacing,
        offset: grid.offset,
        transform: grid.transform,
        data,
    })
}

/// Read a 2D MetaImage (`.mha` or `.mhd`) as `f32`: element types MET_UCHAR, MET_CHAR,
/// MET_USHORT, MET_SHORT, MET_UINT, MET_INT, MET_(U)LONG_LONG, MET_FLOAT, MET_DOUBLE, either
/// byte order, raw or
/// zlib (`CompressedData = True`). Row 0 of the file is row 0 of the image. Errors name the
/// file and the key: a missing or malformed field, a size that disagrees with the data,
/// non-finite pixels.
pub fn read_mha_image(path: &Path) -> Result<Image2<f32>, IoError> {
    let m = read_meta(path)?;
    if m.dims.len() != 2 {
        return Err(IoError::format(
            path,
            format!("NDims: expected 2 for an image, got {}", m.dims.len()),
        ));
    }
    Image2::new(m.dims[0], m.dims[1], m.data).map_err(|e| IoError::format(path, e.to_string()))
}

/// Read a 3D MetaImage (`.mha` or `.mhd`) as a volume in the LPS frame: `Offset` is voxel
/// 0's centre, `ElementSpacing` the spacing, `TransformMatrix` the axis directions. The element
/// types, byte orders and compression of [`read_mha_image`]; the values are as stored.
pub fn read_mha_volume(path: &Path) -> Result<Volume<f32>, IoError> {
    let m = read_meta(path)?;
    if m.dims.len() != 3 {
        return Err(IoError::format(
            path,
            format!("NDims: expected 3 for a volume, got {}", m.dims.len()),
        ));
    }
    let t = &m.transform;
    let direction = Matrix3::from_columns(&[
        Vector3::new(t[0], t[1], t[2]),
        Vector3::new(t[3], t[4], t[5]),
        Vector3::new(t[6], t[7], t[8]),
    ]);
    let grid = Grid3::new(
        [m.dims[0], m.dims[1], m.dims[2]],
        Vector3::new(m.spacing[0], m.spacing[1], m.spacing[2]),
        Vector3::new(m.offset[0], m.offset[1], m.offset[2]),
        direction,
    )
    .map_err(|e| {
        IoError::format(
            path,
            format!("geometry (DimSize, ElementSpacing, TransformMatrix): {e}"),
        )
    })?;
    Volume::new(grid, m.data).map_err(|e| IoError::format(path, e.to_string()))
}

/// The `ElementSpacing` of a 2D MetaImage (`[between columns, between rows]`, mm), if given.
pub(crate) fn image_spacing(path: &Path) -> Result<Option<[f64; 2]>, IoError> {
    let bytes = crate::limits::read_file(path)?;
    let (header, _, _) = parse_header(path, &bytes)?;
    let spacing: Option<Vec<f64>> = header.numbers("ElementSpacing", 2)?;
    Ok(spacing
        .filter(|s| s.iter().all(|v| v.is_finite() && *v > 0.0))
        .map(|s| [s[0], s[1]]))
}

fn write_meta(path: &Path, header: &str, data: &[f32]) -> Result<(), IoError> {
    atomic_write(path, |w| {
        w.write_all(header.as_bytes())?;
        for v in data {
            w.write_all(&v.to_le_bytes())?;
        }
        Ok(())
    })
}

/// Write a 2D image as a `.mha` of MET_FLOAT (little endian, uncompressed), pixel spacing
/// `spacing_mm` (`[between columns, between rows]`), atomically.
pub fn write_mha_image(
    path: &Path,
    image: &Image2<f32>,
    spacing_mm: [f64; 2],
) -> Result<(), IoError> {
    let header = format!(
        "ObjectType = Image\nNDims = 2\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
         CompressedData = False\nDimSize = {} {}\nElementSpacing = {} {}\n\
         ElementType = MET_FLOAT\nElementDataFile = LOCAL\n",
        image.width, image.height, spacing_mm[0], spacing_mm[1]
    );
    write_meta(path, &header, &image.data)
}

/// Write a colour image (an overlay) as a 2D `.mha` of MET_UCHAR with three channels (RGB),
/// pixel spacing `spacing_mm` (`[between columns, between rows]`), atomically.
pub fn write_mha_rgb(
    path: &Path,
    image: &Image2<[u8; 3]>,
    spacing_mm: [f64; 2],
) -> Result<(), IoError> {
    let header = format!(
        "ObjectType = Image\nNDims = 2\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
         CompressedData = False\nDimSize = {} {}\nElementSpacing = {} {}\n\
         ElementNumberOfChannels = 3\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n",
        image.width, image.height, spacing_mm[0], spacing_mm[1]
    );
    atomic_write(path, |w| {
        w.write_all(header.as_bytes())?;
        for px in &image.data {
            w.write_all(px)?;
        }
        Ok(())
    })
}

/// Write a volume as a `.mha` of MET_FLOAT (little endian, uncompressed) with its grid
/// (`Offset`, `ElementSpacing`, `TransformMatrix`; LPS), atomically.
pub fn write_mha_volume(path: &Path, volume: &Volume<f32>) -> Result<(), IoError> {
    let g = &volume.grid;
    let d = &g.direction;
    let header = format!(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
         CompressedData = False\nTransformMatrix = {} {} {} {} {} {} {} {} {}\n\
         Offset = {} {} {}\nAnatomicalOrientation = RAI\nElementSpacing = {} {} {}\n\
         DimSize = {} {} {}\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n",
        d[(0, 0)],
        d[(1, 0)],
        d[(2, 0)],
        d[(0, 1)],
        d[(1, 1)],
        d[(2, 1)],
        d[(0, 2)],
        d[(1, 2)],
        d[(2, 2)],
        g.origin_mm.x,
        g.origin_mm.y,
        g.origin_mm.z,
        g.spacing_mm.x,
        g.spacing_mm.y,
        g.spacing_mm.z,
        g.dims[0],
        g.dims[1],
        g.dims[2]
    );
    write_meta(path, &header, &volume.data)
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
                "NDims = 4\nDimSize = 1 1 1 1\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n",
                vec![0u8; 4],
                "NDims",
            ),
            (
                "NDims = 3\nDimSize = 1 1 1\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n",
                vec![0u8; 4],
                "expected 2 for an image",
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
                "NDims = 2\nDimSize = 1 1\nElementType = MET_FLOAT\nElementDataFile = missing.raw\n",
                vec![],
                "missing.raw",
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
            ("just some text", vec![], "Key = Value"),
            ("NDims = 2\n", vec![], "ElementDataFile"),
        ] {
            let (_d, p) = file(header, &data);
            let e = read_mha_image(&p).unwrap_err().to_string();
            assert!(
                (e.contains("img.mha") || e.contains("missing.raw")) && e.contains(expected),
                "{expected}: {e}"
            );
        }
    }

    #[test]
    fn volumes_round_trip_with_their_geometry_and_detached_data_reads() {
        let dir = tempfile::tempdir().unwrap();
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.5).into_inner();
        let grid = Grid3::new(
            [3, 4, 2],
            Vector3::new(0.5, 0.75, 2.0),
            Vector3::new(-10.0, 20.0, 5.5),
            r,
        )
        .unwrap();
        let volume = Volume::new(grid, (0..24).map(|v| v as f32 * 0.5 - 3.0).collect()).unwrap();
        let path = dir.path().join("v.mha");
        write_mha_volume(&path, &volume).unwrap();
        let back = read_mha_volume(&path).unwrap();
        assert_eq!(back.data, volume.data);
        assert_eq!(back.grid.dims, volume.grid.dims);
        assert!((back.grid.direction - r).abs().max() < 1e-12);
        assert!((back.grid.origin_mm - volume.grid.origin_mm).norm() < 1e-12);
        assert!((back.grid.spacing_mm - volume.grid.spacing_mm).norm() < 1e-12);
        // A voxel's world position agrees, so the axis order of TransformMatrix is right.
        let p = Vector3::new(2.0, 3.0, 1.0);
        assert!((back.grid.point_from_index(&p) - volume.grid.point_from_index(&p)).norm() < 1e-9);
        // The same data detached in a .mhd + .raw pair.
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        let at = text.find("ElementDataFile = LOCAL\n").unwrap();
        let header = text[..at].to_string() + "ElementDataFile = v.raw\n";
        std::fs::write(dir.path().join("v.mhd"), header).unwrap();
        std::fs::write(dir.path().join("v.raw"), &bytes[at + 24..]).unwrap();
        assert_eq!(
            read_mha_volume(&dir.path().join("v.mhd")).unwrap().data,
            volume.data
        );
        // An image is not a volume.
        let img = Image2::new(2, 2, vec![1.0f32, 2.0, 3.0, 4.0]).unwrap();
        let ip = dir.path().join("i.mha");
        write_mha_image(&ip, &img, [0.5, 0.5]).unwrap();
        assert_eq!(read_mha_image(&ip).unwrap(), img);
        assert!(read_mha_volume(&ip)
            .unwrap_err()
            .to_string()
            .contains("NDims"));
    }
}
