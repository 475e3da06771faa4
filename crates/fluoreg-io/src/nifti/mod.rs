//! NIfTI-1 and NIfTI-2 volumes (`.nii`, `.nii.gz`) into the library's types, in the LPS
//! patient frame, and NIfTI-1 volumes out.
//!
//! NIfTI-1 is read by the `nifti` crate; it has no NIfTI-2 (540-byte header, 64-bit sizes
//! and double-precision geometry), whose header is parsed here. The writer is ours too (the
//! crate's needs ndarray): a 348-byte header and float32 data.
//!
//! One file per concept: this one reads NIfTI-1 (through the crate, with the size and CRC
//! checks the crate lacks) and builds the volume; `geometry.rs` chooses and builds the
//! voxel-to-world affine; `nifti2.rs` parses NIfTI-2; `write.rs` writes NIfTI-1.

mod geometry;
mod nifti2;
mod write;

#[cfg(test)]
pub(crate) mod tests;

use std::io::Read;
use std::path::Path;

use fluoreg::{Grid3, Volume};
use nalgebra::{Matrix3, Matrix4, Vector3};
use nifti::{NiftiObject, NiftiType, ReaderOptions};

use crate::bytes::Fields;
use crate::IoError;
use geometry::{affine, Geometry};
use nifti2::{nifti2_bytes, read_nifti2};
pub use write::write_nifti;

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
