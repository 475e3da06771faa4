//! NIfTI-1 and NIfTI-2 volumes (`.nii`, `.nii.gz`) into the library's types, in the LPS
//! patient frame, and NIfTI-1 volumes out.
//!
//! NIfTI-1 is read by the `nifti` crate; it has no NIfTI-2 (540-byte header, 64-bit sizes
//! and double-precision geometry), whose header is parsed here. The writer is ours too (the
//! crate's needs ndarray): a 348-byte header and float32 data.

use std::io::Read;
use std::path::Path;

use fluoreg::{Grid3, Volume};
use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};
use nifti::{NiftiObject, NiftiType, ReaderOptions};

use crate::bytes::Fields;
use crate::IoError;

/// Read a NIfTI-1 or NIfTI-2 volume, `.nii` or `.nii.gz`, as `f32` values after the file's scaling
/// (`value = scl_slope * stored + scl_inter` when `scl_slope != 0`; Hounsfield units for CT).
///
/// The voxel-to-world affine is the sform when `sform_code > 0`, else the qform when
/// `qform_code > 0` (quaternion, offsets and `qfac = pixdim[0]`), else `diag(pixdim)` (the
/// NIfTI-1 standard's order). NIfTI's world is RAS (+x right... to the left is -x); it is
/// converted to DICOM LPS by negating x and y, so that the grid's frame is the CT frame of
/// [`fluoreg::Grid3`]. Errors name the file and the field: a 4D volume, an unsupported data
/// type, a non-positive spacing, a sheared affine, non-finite voxels, a truncated file.
pub fn read_nifti(path: &Path) -> Result<Volume<f32>, IoError> {
    crate::limits::regular_file(path)?;
    if let Some(bytes) = nifti2_bytes(path)? {
        return read_nifti2(path, &bytes);
    }
    let inflated = check_nifti1_size(path)?;
    let object = match inflated {
        // A gzip file was inflated whole by `check_nifti1_size` (to its end, so that its CRC
        // and length were checked): the crate parses those bytes.
        Some(bytes) => nifti::InMemNiftiObject::from_reader(&bytes[..]),
        None => ReaderOptions::new().read_file(path),
    }
    .map_err(|e| {
        IoError::format(
            path,
            format!("not a readable NIfTI-1 file: {}", nifti_error(&e)),
        )
    })?;
    let header = object.header().clone();
    let dim = header.dim;
    let rank = dim[0] as usize;
    if !(3..=7).contains(&rank) || dim[4..=rank.min(7)].iter().any(|&d| d > 1) {
        return Err(IoError::format(
            path,
            format!(
                "dim: expected a 3D volume, got rank {rank} with sizes {:?}",
                &dim[1..=rank.clamp(1, 7)]
            ),
        ));
    }
    let dims = [dim[1] as usize, dim[2] as usize, dim[3] as usize];
    let data_type = header
        .data_type()
        .map_err(|e| IoError::format(path, format!("datatype: {e}")))?;
    let volume = object.into_volume();
    let (slope, inter) = (header.scl_slope as f64, header.scl_inter as f64);
    if !(slope.is_finite() && inter.is_finite()) {
        return Err(IoError::format(
            path,
            format!("scl_slope/scl_inter: expected finite values, got {slope} / {inter}"),
        ));
    }
    // value = slope * stored + inter, unless slope is 0 (the standard's "no scaling").
    let (slope, inter) = if slope != 0.0 {
        (slope, inter)
    } else {
        (1.0, 0.0)
    };
    let scaled = |v: f64| (slope * v + inter) as f32;
    let data: Vec<f32> = match data_type {
        NiftiType::Uint8 => cast(volume.into_nifti_typed_data::<u8>(), path, &scaled)?,
        NiftiType::Int8 => cast(volume.into_nifti_typed_data::<i8>(), path, &scaled)?,
        NiftiType::Uint16 => cast(volume.into_nifti_typed_data::<u16>(), path, &scaled)?,
        NiftiType::Int16 => cast(volume.into_nifti_typed_data::<i16>(), path, &scaled)?,
        NiftiType::Uint32 => cast(volume.into_nifti_typed_data::<u32>(), path, &scaled)?,
        NiftiType::Int32 => cast(volume.into_nifti_typed_data::<i32>(), path, &scaled)?,
        NiftiType::Float32 => cast(volume.into_nifti_typed_data::<f32>(), path, &scaled)?,
        NiftiType::Float64 => cast(volume.into_nifti_typed_data::<f64>(), path, &scaled)?,
        other => {
            return Err(IoError::format(
                path,
                format!(
                    "datatype: expected an integer or float scalar type \
                     (uint8..int32, float32, float64), got {other:?}"
                ),
            ))
        }
    };

    volume_from(path, dims, &Geometry::of_nifti1(&header), data)
}

/// The volume of `data` on the grid the header's affine gives, in LPS, checked finite.
fn volume_from(
    path: &Path,
    dims: [usize; 3],
    geometry: &Geometry,
    data: Vec<f32>,
) -> Result<Volume<f32>, IoError> {
    let ras_from_index = affine(geometry).map_err(|m| IoError::format(path, m))?;
    let lps_from_ras = Matrix4::from_diagonal(&nalgebra::Vector4::new(-1.0, -1.0, 1.0, 1.0));
    let lps_from_index = lps_from_ras * ras_from_index;
    let linear: Matrix3<f64> = lps_from_index.fixed_view::<3, 3>(0, 0).into_owned();
    let spacing = Vector3::new(
        linear.column(0).norm(),
        linear.column(1).norm(),
        linear.column(2).norm(),
    );
    if let Some(axis) = (0..3).find(|&a| !(spacing[a].is_finite() && spacing[a] > 0.0)) {
        return Err(IoError::format(
            path,
            format!(
                "voxel spacing (affine column {axis}): expected a finite length > 0 mm, got {}",
                spacing[axis]
            ),
        ));
    }
    let direction = Matrix3::from_columns(&[
        linear.column(0) / spacing[0],
        linear.column(1) / spacing[1],
        linear.column(2) / spacing[2],
    ]);
    let origin: Vector3<f64> = lps_from_index.fixed_view::<3, 1>(0, 3).into_owned();
    let grid = Grid3::new(dims, spacing, origin, direction).map_err(|e| {
        IoError::format(
            path,
            format!("voxel-to-world affine: {e} (sheared or degenerate)"),
        )
    })?;
    let volume = Volume::new(grid, data).map_err(|e| IoError::format(path, e.to_string()))?;
    volume
        .check_finite()
        .map_err(|e| IoError::format(path, e.to_string()))?;
    Ok(volume)
}

/// Stored values to scaled `f32`, or the reader's error named as a data problem.
fn cast<T: Into<f64> + Copy>(
    data: nifti::Result<Vec<T>>,
    path: &Path,
    scaled: &dyn Fn(f64) -> f32,
) -> Result<Vec<f32>, IoError> {
    data.map(|v| v.into_iter().map(|x| scaled(x.into())).collect())
        .map_err(|e| IoError::format(path, format!("voxel data: {e} (truncated or corrupt?)")))
}

/// The geometry fields of a NIfTI-1 or NIfTI-2 header, in double precision.
struct Geometry {
    sform_code: i32,
    srow_x: [f64; 4],
    srow_y: [f64; 4],
    srow_z: [f64; 4],
    qform_code: i32,
    quatern_b: f64,
    quatern_c: f64,
    quatern_d: f64,
    quatern_x: f64,
    quatern_y: f64,
    quatern_z: f64,
    pixdim: [f64; 8],
}

impl Geometry {
    /// The geometry fields of a NIfTI-2 header (64-bit floats at their NIfTI-2 offsets).
    fn of_nifti2(f: &Fields) -> Self {
        let row = |at: usize| [f.f64(at), f.f64(at + 8), f.f64(at + 16), f.f64(at + 24)];
        let mut pixdim = [0.0; 8];
        for (k, p) in pixdim.iter_mut().enumerate() {
            *p = f.f64(104 + 8 * k);
        }
        Geometry {
            sform_code: f.i32(348),
            srow_x: row(400),
            srow_y: row(432),
            srow_z: row(464),
            qform_code: f.i32(344),
            quatern_b: f.f64(352),
            quatern_c: f.f64(360),
            quatern_d: f.f64(368),
            quatern_x: f.f64(376),
            quatern_y: f.f64(384),
            quatern_z: f.f64(392),
            pixdim,
        }
    }

    fn of_nifti1(h: &nifti::NiftiHeader) -> Self {
        let f = |v: f32| v as f64;
        Self {
            sform_code: h.sform_code as i32,
            srow_x: h.srow_x.map(f),
            srow_y: h.srow_y.map(f),
            srow_z: h.srow_z.map(f),
            qform_code: h.qform_code as i32,
            quatern_b: f(h.quatern_b),
            quatern_c: f(h.quatern_c),
            quatern_d: f(h.quatern_d),
            quatern_x: f(h.quatern_x),
            quatern_y: f(h.quatern_y),
            quatern_z: f(h.quatern_z),
            pixdim: h.pixdim.map(f),
        }
    }
}

/// The RAS voxel-to-world affine of the header (sform, else qform, else pixdim).
fn affine(h: &Geometry) -> Result<Matrix4<f64>, String> {
    let f = |v: f64| v;
    if h.sform_code > 0 {
        let rows = [h.srow_x, h.srow_y, h.srow_z];
        let mut m = Matrix4::identity();
        for (r, row) in rows.iter().enumerate() {
            for c in 0..4 {
                m[(r, c)] = f(row[c]);
            }
        }
        if !m.iter().all(|v| v.is_finite()) {
            return Err("srow_x/y/z: expected finite values".into());
        }
        return Ok(m);
    }
    let pixdim = Vector3::new(f(h.pixdim[1]), f(h.pixdim[2]), f(h.pixdim[3]));
    if h.qform_code > 0 {
        let (b, c, d) = (f(h.quatern_b), f(h.quatern_c), f(h.quatern_d));
        let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
        let rotation = UnitQuaternion::from_quaternion(Quaternion::new(a, b, c, d));
        let qfac = if h.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
        let scale = Matrix3::from_diagonal(&Vector3::new(pixdim.x, pixdim.y, qfac * pixdim.z));
        let linear = rotation.to_rotation_matrix().into_inner() * scale;
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&linear);
        m[(0, 3)] = f(h.quatern_x);
        m[(1, 3)] = f(h.quatern_y);
        m[(2, 3)] = f(h.quatern_z);
        if !m.iter().all(|v| v.is_finite()) {
            return Err("qform (quatern_*, qoffset_*, pixdim): expected finite values".into());
        }
        return Ok(m);
    }
    let mut m = Matrix4::identity();
    for a in 0..3 {
        m[(a, a)] = pixdim[a];
    }
    Ok(m)
}

/// A `nifti` crate error in words (its I/O errors otherwise print as `Io(Kind(..))`).
fn nifti_error(e: &nifti::NiftiError) -> String {
    match e {
        nifti::NiftiError::Io(io) => crate::describe_io(io),
        e => e.to_string(),
    }
}

/// Refuse a NIfTI-1 header whose sizes pass the reader limits, or (uncompressed) need more
/// voxel bytes than the file holds, before the `nifti` crate reserves memory for them (a
/// corrupt header could ask for terabytes). A gzip file is then inflated whole, no further
/// than the header's data size, and checked (CRC and length: a corrupt byte is an error); its
/// bytes are returned. `None` for an uncompressed file (or one too short for a header, left
/// to the crate's errors).
fn check_nifti1_size(path: &Path) -> Result<Option<Vec<u8>>, IoError> {
    let mut file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut start = [0u8; 2];
    let gz = file.read_exact(&mut start).is_ok() && start == [0x1f, 0x8b];
    let file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut reader: Box<dyn Read> = if gz {
        Box::new(flate2::read::MultiGzDecoder::new(file))
    } else {
        Box::new(file)
    };
    let mut h = [0u8; 348];
    if reader.read_exact(&mut h).is_err() {
        return Ok(None); // too short, or not NIfTI: the reader says so
    }
    let f = Fields {
        bytes: &h,
        big: i32::from_le_bytes(h[0..4].try_into().expect("4")) != 348,
    };
    let (i16_at, f32_at) = (|at| f.i16(at), |at| f.f32(at));
    let rank = i16_at(40).clamp(0, 7) as usize;
    let dims: Vec<usize> = (1..=rank)
        .map(|k| i16_at(40 + 2 * k).max(0) as usize)
        .collect();
    let element = (i16_at(72).max(0) as usize / 8).max(1);
    if rank >= 1 {
        let data = crate::limits::volume_size(path, "dim", &dims, element)?;
        if gz {
            let offset = f32_at(108).clamp(348.0, 1e9) as usize;
            let expected = offset.saturating_add(data.bytes) - 348;
            let rest = crate::limits::read_at_most(reader, expected, path, "gzip data")?;
            let mut bytes = h.to_vec();
            bytes.extend_from_slice(&rest);
            return Ok(Some(bytes));
        }
    }
    if gz {
        return Ok(None);
    }
    let voxels: u128 = dims.iter().map(|&d| d as u128).product();
    let bytes = voxels * (i16_at(72).max(0) as u128 / 8) + f32_at(108).max(0.0) as u128;
    let size = std::fs::metadata(path)
        .map_err(|e| IoError::io(path, e))?
        .len() as u128;
    if bytes > size {
        return Err(IoError::format(
            path,
            format!(
                "dim/bitpix/vox_offset: the header needs {bytes} bytes, the file has {size} (truncated or corrupt)"
            ),
        ));
    }
    Ok(None)
}

/// The whole (decompressed) file when it is NIfTI-2, `None` for anything else (NIfTI-1 or not
/// NIfTI, left to the crate's reader and its errors).
fn nifti2_bytes(path: &Path) -> Result<Option<Vec<u8>>, IoError> {
    let mut file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut start = [0u8; 4];
    let n = file.read(&mut start).map_err(|e| IoError::io(path, e))?;
    let gz = n >= 2 && start[..2] == [0x1f, 0x8b];
    let mut bytes = Vec::new();
    let mut reader: Box<dyn Read> = if gz {
        Box::new(flate2::read::MultiGzDecoder::new(
            std::fs::File::open(path).map_err(|e| IoError::io(path, e))?,
        ))
    } else {
        Box::new(std::fs::File::open(path).map_err(|e| IoError::io(path, e))?)
    };
    let mut head = [0u8; 4];
    if reader.read_exact(&mut head).is_err() {
        return Ok(None);
    }
    if i32::from_le_bytes(head) != 540 && i32::from_be_bytes(head) != 540 {
        return Ok(None);
    }
    bytes.extend_from_slice(&head);
    bytes.resize(540, 0);
    reader.read_exact(&mut bytes[4..]).map_err(|e| {
        IoError::format(
            path,
            format!("NIfTI-2 header: unreadable ({e}; truncated?)"),
        )
    })?;
    // The sizes are checked against the limits before the data is read, and no more than
    // the header's data is inflated.
    let f = Fields {
        bytes: &bytes,
        big: i32::from_le_bytes(head) != 540,
    };
    let rank = f.i64(16).clamp(0, 7) as usize;
    let dims: Vec<usize> = (1..=rank)
        .map(|k| f.i64(16 + 8 * k).max(0) as usize)
        .collect();
    let element = (f.i16(14).max(0) as usize / 8).max(1);
    let data = crate::limits::volume_size(path, "dim", &dims, element)?;
    let offset = usize::try_from(f.i64(168).max(540)).unwrap_or(usize::MAX);
    let to_read = offset.saturating_add(data.bytes) - 540;
    let rest = crate::limits::read_at_most(reader, to_read, path, "NIfTI-2 data")?;
    bytes.extend_from_slice(&rest);
    Ok(Some(bytes))
}

/// Decodes the element at a byte offset of a NIfTI-2 file.
type Nifti2Decoder = fn(&Fields, usize) -> f64;

/// Bytes per element and decoder of a NIfTI-2 `datatype`.
fn nifti2_scalar(path: &Path, datatype: i16) -> Result<(usize, Nifti2Decoder), IoError> {
    Ok(match datatype {
        2 => (1, |f, at| f.bytes[at] as f64),
        256 => (1, |f, at| f.bytes[at] as i8 as f64),
        4 => (2, |f, at| f.i16(at) as f64),
        512 => (2, |f, at| f.u16(at) as f64),
        8 => (4, |f, at| f.i32(at) as f64),
        768 => (4, |f, at| f.u32(at) as f64),
        16 => (4, |f, at| f.f32(at) as f64),
        64 => (8, |f, at| f.f64(at)),
        other => {
            return Err(IoError::unsupported(
                path,
                format!("datatype: expected an integer or float scalar type (codes 2, 4, 8, 16, 64, 256, 512, 768), got {other}"),
            ))
        }
    })
}

/// A NIfTI-2 file (header at byte 0, data at `vox_offset`).
fn read_nifti2(path: &Path, b: &[u8]) -> Result<Volume<f32>, IoError> {
    if b.len() < 540 {
        return Err(IoError::format(
            path,
            format!(
                "header: expected 540 bytes for NIfTI-2, the file has {}",
                b.len()
            ),
        ));
    }
    let big = i32::from_le_bytes(b[0..4].try_into().expect("4")) != 540;
    let f = Fields { bytes: b, big };
    let (i16_at, i64_at, f64_at) = (|at| f.i16(at), |at| f.i64(at), |at| f.f64(at));
    if &b[4..8] != b"n+2\0" {
        return Err(IoError::format(
            path,
            "magic: expected n+2 (single-file NIfTI-2); a detached .hdr/.img pair is not read",
        ));
    }
    let dim: Vec<i64> = (0..8).map(|k| i64_at(16 + 8 * k)).collect();
    let rank = dim[0];
    if !(3..=7).contains(&rank) || dim[4..=(rank as usize)].iter().any(|&d| d > 1) {
        return Err(IoError::format(
            path,
            format!(
                "dim: expected a 3D volume, got rank {rank} with sizes {:?}",
                &dim[1..]
            ),
        ));
    }
    if dim[1..4].iter().any(|&d| d < 1) {
        return Err(IoError::format(
            path,
            format!("dim: expected sizes >= 1, got {:?}", &dim[1..4]),
        ));
    }
    let dims = [dim[1] as usize, dim[2] as usize, dim[3] as usize];
    let datatype = i16_at(12);
    let (size, decode) = nifti2_scalar(path, datatype)?;
    let offset = i64_at(168);
    let count = crate::limits::volume_size(path, "dim", &dims, size)?.count;
    let end = (offset.max(0) as usize).checked_add(count * size);
    let Some(end) = end.filter(|&e| offset >= 540 && e <= b.len()) else {
        return Err(IoError::format(
            path,
            format!(
                "vox_offset {offset}: expected {} data bytes from there, the file has {} in all (truncated?)",
                count * size,
                b.len()
            ),
        ));
    };
    let (slope, inter) = (f64_at(176), f64_at(184));
    if !(slope.is_finite() && inter.is_finite()) {
        return Err(IoError::format(
            path,
            format!("scl_slope/scl_inter: expected finite values, got {slope} / {inter}"),
        ));
    }
    let (slope, inter) = if slope != 0.0 {
        (slope, inter)
    } else {
        (1.0, 0.0)
    };
    let data: Vec<f32> = (offset as usize..end)
        .step_by(size)
        .map(|at| (slope * decode(&f, at) + inter) as f32)
        .collect();
    volume_from(path, dims, &Geometry::of_nifti2(&f), data)
}

/// Write a volume as single-file NIfTI-1 float32 (`.nii`, or gzip-compressed when the name
/// ends in `.gz`), atomically. The grid goes into the sform (code 1, scanner) as a RAS affine
/// (LPS x and y negated) and into pixdim; the values are written as they are (no scaling).
pub fn write_nifti(path: &Path, volume: &Volume<f32>) -> Result<(), IoError> {
    let g = &volume.grid;
    let mut h = vec![0u8; 352];
    let put_i16 =
        |h: &mut Vec<u8>, at: usize, v: i16| h[at..at + 2].copy_from_slice(&v.to_le_bytes());
    let put_f32 =
        |h: &mut Vec<u8>, at: usize, v: f32| h[at..at + 4].copy_from_slice(&v.to_le_bytes());
    if g.dims.iter().any(|&d| d > i16::MAX as usize) {
        return Err(IoError::Encode {
            path: path.to_path_buf(),
            message: format!("dim: NIfTI-1 sizes stop at {}, got {:?}", i16::MAX, g.dims),
        });
    }
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    put_i16(&mut h, 40, 3);
    for k in 0..7 {
        put_i16(&mut h, 42 + 2 * k, if k < 3 { g.dims[k] as i16 } else { 1 });
    }
    put_i16(&mut h, 70, 16); // float32
    put_i16(&mut h, 72, 32);
    put_f32(&mut h, 76, 1.0);
    for k in 0..3 {
        put_f32(&mut h, 80 + 4 * k, g.spacing_mm[k] as f32);
    }
    put_f32(&mut h, 108, 352.0);
    put_f32(&mut h, 112, 1.0);
    h[123] = 2; // xyzt_units: mm
    put_i16(&mut h, 254, 1);
    let lps_from_index = g.direction * Matrix3::from_diagonal(&g.spacing_mm);
    for r in 0..3 {
        let sign = if r < 2 { -1.0 } else { 1.0 };
        for c in 0..3 {
            put_f32(
                &mut h,
                280 + 16 * r + 4 * c,
                (sign * lps_from_index[(r, c)]) as f32,
            );
        }
        put_f32(&mut h, 280 + 16 * r + 12, (sign * g.origin_mm[r]) as f32);
    }
    h[344..348].copy_from_slice(b"n+1\0");
    let gz = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gz"));
    crate::atomic_write(path, |w| {
        let body = |w: &mut dyn std::io::Write| -> std::io::Result<()> {
            w.write_all(&h)?;
            for v in &volume.data {
                w.write_all(&v.to_le_bytes())?;
            }
            Ok(())
        };
        if gz {
            let mut z = flate2::write::GzEncoder::new(w, flate2::Compression::fast());
            body(&mut z)?;
            z.finish()?;
            Ok(())
        } else {
            body(w)
        }
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The parts of a NIfTI-1 header the tests set.
    pub struct Header {
        pub dims: [u16; 3],
        pub datatype: i16,
        pub bitpix: i16,
        pub pixdim: [f32; 4],
        pub slope: f32,
        pub inter: f32,
        pub qform: Option<([f32; 3], [f32; 3])>,
        pub sform: Option<[[f32; 4]; 3]>,
    }

    /// A single-file NIfTI-1 (`n+1`) with the header fields above and `data` as its bytes.
    pub fn nifti_bytes(h: &Header, data: &[u8]) -> Vec<u8> {
        let mut b = vec![0u8; 352];
        let put_i16 =
            |b: &mut Vec<u8>, at: usize, v: i16| b[at..at + 2].copy_from_slice(&v.to_le_bytes());
        let put_f32 =
            |b: &mut Vec<u8>, at: usize, v: f32| b[at..at + 4].copy_from_slice(&v.to_le_bytes());
        b[0..4].copy_from_slice(&348i32.to_le_bytes());
        put_i16(&mut b, 40, 3);
        for (k, d) in h.dims.iter().enumerate() {
            put_i16(&mut b, 42 + 2 * k, *d as i16);
        }
        for k in 3..7 {
            put_i16(&mut b, 42 + 2 * k, 1);
        }
        put_i16(&mut b, 70, h.datatype);
        put_i16(&mut b, 72, h.bitpix);
        for (k, p) in h.pixdim.iter().enumerate() {
            put_f32(&mut b, 76 + 4 * k, *p);
        }
        put_f32(&mut b, 108, 352.0);
        put_f32(&mut b, 112, h.slope);
        put_f32(&mut b, 116, h.inter);
        if let Some((q, offset)) = h.qform {
            put_i16(&mut b, 252, 1);
            for k in 0..3 {
                put_f32(&mut b, 256 + 4 * k, q[k]);
                put_f32(&mut b, 268 + 4 * k, offset[k]);
            }
        }
        if let Some(rows) = h.sform {
            put_i16(&mut b, 254, 1);
            for (r, row) in rows.iter().enumerate() {
                for (c, v) in row.iter().enumerate() {
                    put_f32(&mut b, 280 + 16 * r + 4 * c, *v);
                }
            }
        }
        b[344..348].copy_from_slice(b"n+1\0");
        b.extend_from_slice(data);
        b
    }

    fn int16_header() -> Header {
        Header {
            dims: [3, 2, 2],
            datatype: 4,
            bitpix: 16,
            pixdim: [1.0, 0.5, 0.75, 2.0],
            slope: 1.0,
            inter: -1024.0,
            qform: None,
            sform: None,
        }
    }

    fn ramp_i16(n: usize) -> Vec<u8> {
        (0..n as i16)
            .flat_map(|v| (v * 100).to_le_bytes())
            .collect()
    }

    fn read(bytes: &[u8], name: &str) -> Result<Volume<f32>, IoError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        read_nifti(&path)
    }

    #[test]
    fn scaling_and_the_pixdim_fallback() {
        let v = read(&nifti_bytes(&int16_header(), &ramp_i16(12)), "a.nii").unwrap();
        assert_eq!(v.grid.dims, [3, 2, 2]);
        assert_eq!(v.data[0], -1024.0);
        assert_eq!(v.data[11], 1100.0 - 1024.0);
        // pixdim only: RAS diag(0.5, 0.75, 2) becomes LPS diag(-1, -1, 1) directions.
        assert!((v.grid.spacing_mm - Vector3::new(0.5, 0.75, 2.0)).norm() < 1e-6);
        let expected = Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0));
        assert!((v.grid.direction - expected).abs().max() < 1e-9);
    }

    #[test]
    fn the_sform_wins_and_ras_becomes_lps() {
        let mut h = int16_header();
        // RAS: i runs to the patient's left (-x), j anterior (+y), k superior; origin (10, 20, 30).
        h.sform = Some([
            [-0.5, 0.0, 0.0, 10.0],
            [0.0, 0.75, 0.0, 20.0],
            [0.0, 0.0, 2.0, 30.0],
        ]);
        h.qform = Some(([0.0, 0.0, 1.0], [1.0, 2.0, 3.0]));
        let v = read(&nifti_bytes(&h, &ramp_i16(12)), "s.nii").unwrap();
        // LPS: i runs +x (left), j runs -y (anterior); the origin flips its x and y.
        let expected = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
        assert!((v.grid.direction - expected).abs().max() < 1e-9);
        assert!((v.grid.origin_mm - Vector3::new(-10.0, -20.0, 30.0)).norm() < 1e-6);
        let corner = v.grid.point_from_index(&Vector3::new(2.0, 1.0, 1.0));
        assert!((corner.coords - Vector3::new(-9.0, -20.75, 32.0)).norm() < 1e-6);
    }

    #[test]
    fn the_qform_quaternion_is_applied() {
        let mut h = int16_header();
        // 180 degrees about z (b, c, d) = (0, 0, 1): RAS i -> -x, j -> -y. qfac -1 flips k.
        h.qform = Some(([0.0, 0.0, 1.0], [5.0, 6.0, 7.0]));
        h.pixdim[0] = -1.0;
        let v = read(&nifti_bytes(&h, &ramp_i16(12)), "q.nii").unwrap();
        // RAS columns (-0.5, 0, 0), (0, -0.75, 0), (0, 0, -2) -> LPS (+, +, -).
        let expected = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        assert!(
            (v.grid.direction - expected).abs().max() < 1e-6,
            "{}",
            v.grid.direction
        );
        assert!((v.grid.origin_mm - Vector3::new(-5.0, -6.0, 7.0)).norm() < 1e-6);
    }

    #[test]
    fn gzip_files_read_the_same() {
        use std::io::Write;
        let bytes = nifti_bytes(&int16_header(), &ramp_i16(12));
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(&bytes).unwrap();
        let v = read(&gz.finish().unwrap(), "g.nii.gz").unwrap();
        assert_eq!(v, read(&bytes, "p.nii").unwrap());
    }

    #[test]
    fn bad_files_are_errors_that_name_the_file_and_field() {
        let h = int16_header();
        let full = nifti_bytes(&h, &ramp_i16(12));
        let e = read(&full[..full.len() - 5], "truncated.nii")
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated.nii"), "{e}");
        let mut zero = int16_header();
        zero.pixdim = [1.0, 0.0, 1.0, 1.0];
        let e = read(&nifti_bytes(&zero, &ramp_i16(12)), "zero.nii")
            .unwrap_err()
            .to_string();
        assert!(e.contains("zero.nii") && e.contains("spacing"), "{e}");
        let mut complex = int16_header();
        complex.datatype = 32;
        complex.bitpix = 64;
        let e = read(&nifti_bytes(&complex, &[0u8; 12 * 8]), "complex.nii")
            .unwrap_err()
            .to_string();
        assert!(e.contains("complex.nii") && e.contains("datatype"), "{e}");
        let mut sheared = int16_header();
        sheared.sform = Some([
            [1.0, 0.5, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]);
        let e = read(&nifti_bytes(&sheared, &ramp_i16(12)), "shear.nii")
            .unwrap_err()
            .to_string();
        assert!(e.contains("shear.nii") && e.contains("affine"), "{e}");
        let mut nan = int16_header();
        nan.datatype = 16;
        nan.bitpix = 32;
        nan.slope = 0.0;
        let mut data: Vec<u8> = (0..12).flat_map(|v| (v as f32).to_le_bytes()).collect();
        data[20..24].copy_from_slice(&f32::NAN.to_le_bytes());
        let e = read(&nifti_bytes(&nan, &data), "nan.nii")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("nan.nii") && e.contains("voxel (2, 1, 0)"),
            "{e}"
        );
        let mut huge = int16_header();
        huge.dims = [30_000, 30_000, 30_000];
        let e = read(&nifti_bytes(&huge, &ramp_i16(12)), "huge.nii")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("huge.nii") && e.contains("voxels fluoreg accepts"),
            "{e}"
        );
        // Within the limits but more than the file holds: refused before any allocation.
        huge.dims = [500, 500, 500];
        let e = read(&nifti_bytes(&huge, &ramp_i16(12)), "big.nii")
            .unwrap_err()
            .to_string();
        assert!(e.contains("big.nii") && e.contains("truncated"), "{e}");
        let e = read(b"not a nifti file at all", "text.nii")
            .unwrap_err()
            .to_string();
        assert!(e.contains("text.nii"), "{e}");
    }

    /// A grid with a rotation, anisotropic spacing and an offset origin.
    fn rotated_volume() -> Volume<f32> {
        let r = nalgebra::Rotation3::from_euler_angles(0.2, -0.4, 0.7).into_inner();
        let grid = Grid3::new(
            [4, 3, 2],
            Vector3::new(0.7, 0.9, 2.5),
            Vector3::new(12.0, -30.0, 4.0),
            r,
        )
        .unwrap();
        Volume::new(grid, (0..24).map(|v| v as f32 * 1.5 - 7.0).collect()).unwrap()
    }

    fn assert_same_grid(a: &Volume<f32>, b: &Volume<f32>) {
        assert_eq!(a.data, b.data);
        assert_eq!(a.grid.dims, b.grid.dims);
        for index in [
            Vector3::zeros(),
            Vector3::new(3.0, 2.0, 1.0),
            Vector3::new(1.0, 0.0, 1.0),
        ] {
            let (p, q) = (
                a.grid.point_from_index(&index),
                b.grid.point_from_index(&index),
            );
            assert!((p - q).norm() < 1e-4, "{p} {q}");
        }
    }

    #[test]
    fn written_volumes_read_back_with_their_grid_plain_and_gzip() {
        let dir = tempfile::tempdir().unwrap();
        let v = rotated_volume();
        for name in ["v.nii", "v.nii.gz"] {
            let path = dir.path().join(name);
            write_nifti(&path, &v).unwrap();
            assert_same_grid(&read_nifti(&path).unwrap(), &v);
        }
        let gz = std::fs::read(dir.path().join("v.nii.gz")).unwrap();
        assert_eq!(gz[..2], [0x1f, 0x8b]);
    }

    /// A NIfTI-2 file of `v`'s grid (sform) and values as float64, little or big endian.
    fn nifti2_file(v: &Volume<f32>, big: bool) -> Vec<u8> {
        let mut b = vec![0u8; 544];
        let put_i16 = |b: &mut Vec<u8>, at: usize, x: i16| {
            b[at..at + 2].copy_from_slice(&if big {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            })
        };
        let put_i32 = |b: &mut Vec<u8>, at: usize, x: i32| {
            b[at..at + 4].copy_from_slice(&if big {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            })
        };
        let put_i64 = |b: &mut Vec<u8>, at: usize, x: i64| {
            b[at..at + 8].copy_from_slice(&if big {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            })
        };
        let put_f64 = |b: &mut Vec<u8>, at: usize, x: f64| {
            b[at..at + 8].copy_from_slice(&if big {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            })
        };
        put_i32(&mut b, 0, 540);
        b[4..12].copy_from_slice(b"n+2\0\r\n\x1a\n");
        put_i16(&mut b, 12, 64);
        put_i16(&mut b, 14, 64);
        put_i64(&mut b, 16, 3);
        for k in 0..7 {
            put_i64(
                &mut b,
                24 + 8 * k,
                if k < 3 { v.grid.dims[k] as i64 } else { 1 },
            );
        }
        put_i64(&mut b, 168, 544);
        put_f64(&mut b, 176, 2.0);
        put_f64(&mut b, 184, 1.0);
        put_i32(&mut b, 348, 1);
        let m = v.grid.direction * Matrix3::from_diagonal(&v.grid.spacing_mm);
        for r in 0..3 {
            let sign = if r < 2 { -1.0 } else { 1.0 };
            for c in 0..3 {
                put_f64(&mut b, 400 + 32 * r + 8 * c, sign * m[(r, c)]);
            }
            put_f64(&mut b, 400 + 32 * r + 24, sign * v.grid.origin_mm[r]);
        }
        for x in &v.data {
            // Stored so that 2 * stored + 1 is the value.
            let stored = (*x as f64 - 1.0) / 2.0;
            b.extend_from_slice(&if big {
                stored.to_be_bytes()
            } else {
                stored.to_le_bytes()
            });
        }
        b
    }

    #[test]
    fn nifti2_files_read_like_nifti1_in_either_byte_order_and_gzip() {
        let v = rotated_volume();
        for big in [false, true] {
            let bytes = nifti2_file(&v, big);
            assert_same_grid(&read(&bytes, "v2.nii").unwrap(), &v);
            let mut z = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
            std::io::Write::write_all(&mut z, &bytes).unwrap();
            assert_same_grid(&read(&z.finish().unwrap(), "v2.nii.gz").unwrap(), &v);
        }
        let bytes = nifti2_file(&v, false);
        let e = read(&bytes[..bytes.len() - 8], "short2.nii")
            .unwrap_err()
            .to_string();
        assert!(e.contains("short2.nii") && e.contains("truncated"), "{e}");
        let mut odd = bytes.clone();
        odd[12..14].copy_from_slice(&1792i16.to_le_bytes());
        let e = read(&odd, "complex2.nii").unwrap_err().to_string();
        assert!(e.contains("datatype"), "{e}");
    }

    #[test]
    fn a_truncated_gzip_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.nii.gz");
        write_nifti(&path, &rotated_volume()).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_nifti(&path).unwrap_err().to_string();
        assert!(e.contains("t.nii.gz"), "{e}");
    }

    #[test]
    fn a_gzip_file_with_a_bad_crc_or_a_corrupt_byte_is_refused() {
        use std::io::Write;
        let bytes = nifti_bytes(&int16_header(), &ramp_i16(12));
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::none());
        gz.write_all(&bytes).unwrap();
        let good = gz.finish().unwrap();
        assert!(read(&good, "good.nii.gz").is_ok());
        // The trailer's CRC32 (8 bytes from the end), then one stored data byte: with stored
        // (uncompressed) deflate blocks the stream still inflates, only the CRC tells.
        for at in [good.len() - 8, good.len() - 20] {
            let mut bad = good.clone();
            bad[at] ^= 0x5a;
            let e = read(&bad, "bad.nii.gz").unwrap_err().to_string();
            assert!(
                e.contains("bad.nii.gz") && e.contains("corrupt"),
                "byte {at}: {e}"
            );
        }
        // A truncated stream says so in words, not `Kind(UnexpectedEof)`.
        let e = read(&good[..good.len() - 30], "short.nii.gz")
            .unwrap_err()
            .to_string();
        assert!(!e.contains("Kind("), "{e}");
    }
}
