//! Tests of the NIfTI reader and writer, with a NIfTI-1 header builder other tests use.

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
