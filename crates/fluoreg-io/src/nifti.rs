//! NIfTI-1 volumes (`.nii`, `.nii.gz`) into the library's types, in the LPS patient frame.

use std::path::Path;

use fluoreg::{Grid3, Volume};
use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};
use nifti::{NiftiObject, NiftiType, ReaderOptions};

use crate::IoError;

fn format_error(path: &Path, message: impl Into<String>) -> IoError {
    IoError::Format {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Read a NIfTI-1 volume, `.nii` or `.nii.gz`, as `f32` values after the file's scaling
/// (`value = scl_slope * stored + scl_inter` when `scl_slope != 0`; Hounsfield units for CT).
///
/// The voxel-to-world affine is the sform when `sform_code > 0`, else the qform when
/// `qform_code > 0` (quaternion, offsets and `qfac = pixdim[0]`), else `diag(pixdim)` (the
/// NIfTI-1 standard's order). NIfTI's world is RAS (+x right... to the left is -x); it is
/// converted to DICOM LPS by negating x and y, so that the grid's frame is the CT frame of
/// [`fluoreg::Grid3`]. Errors name the file and the field: a 4D volume, an unsupported data
/// type, a non-positive spacing, a sheared affine, non-finite voxels, a truncated file.
pub fn read_nifti(path: &Path) -> Result<Volume<f32>, IoError> {
    let object = ReaderOptions::new()
        .read_file(path)
        .map_err(|e| format_error(path, format!("not a readable NIfTI-1 file: {e}")))?;
    let header = object.header().clone();
    let dim = header.dim;
    let rank = dim[0] as usize;
    if !(3..=7).contains(&rank) || dim[4..=rank.min(7)].iter().any(|&d| d > 1) {
        return Err(format_error(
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
        .map_err(|e| format_error(path, format!("datatype: {e}")))?;
    let volume = object.into_volume();
    let (slope, inter) = (header.scl_slope as f64, header.scl_inter as f64);
    if !(slope.is_finite() && inter.is_finite()) {
        return Err(format_error(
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
            return Err(format_error(
                path,
                format!(
                    "datatype: expected an integer or float scalar type \
                     (uint8..int32, float32, float64), got {other:?}"
                ),
            ))
        }
    };

    let ras_from_index = affine(&header).map_err(|m| format_error(path, m))?;
    let lps_from_ras = Matrix4::from_diagonal(&nalgebra::Vector4::new(-1.0, -1.0, 1.0, 1.0));
    let lps_from_index = lps_from_ras * ras_from_index;
    let linear: Matrix3<f64> = lps_from_index.fixed_view::<3, 3>(0, 0).into_owned();
    let spacing = Vector3::new(
        linear.column(0).norm(),
        linear.column(1).norm(),
        linear.column(2).norm(),
    );
    if let Some(axis) = (0..3).find(|&a| !(spacing[a].is_finite() && spacing[a] > 0.0)) {
        return Err(format_error(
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
        format_error(
            path,
            format!("voxel-to-world affine: {e} (sheared or degenerate)"),
        )
    })?;
    let volume = Volume::new(grid, data).map_err(|e| format_error(path, e.to_string()))?;
    volume
        .check_finite()
        .map_err(|e| format_error(path, e.to_string()))?;
    Ok(volume)
}

/// Stored values to scaled `f32`, or the reader's error named as a data problem.
fn cast<T: Into<f64> + Copy>(
    data: nifti::Result<Vec<T>>,
    path: &Path,
    scaled: &dyn Fn(f64) -> f32,
) -> Result<Vec<f32>, IoError> {
    data.map(|v| v.into_iter().map(|x| scaled(x.into())).collect())
        .map_err(|e| format_error(path, format!("voxel data: {e} (truncated or corrupt?)")))
}

/// The RAS voxel-to-world affine of the header (sform, else qform, else pixdim).
fn affine(h: &nifti::NiftiHeader) -> Result<Matrix4<f64>, String> {
    let f = |v: f32| v as f64;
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
        let e = read(b"not a nifti file at all", "text.nii")
            .unwrap_err()
            .to_string();
        assert!(e.contains("text.nii"), "{e}");
    }
}
