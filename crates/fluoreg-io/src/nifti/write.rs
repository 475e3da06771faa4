//! NIfTI-1 float32 volumes out (the `nifti` crate's writer needs ndarray).

use std::path::Path;

use fluoreg::Volume;
use nalgebra::Matrix3;

use crate::IoError;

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
