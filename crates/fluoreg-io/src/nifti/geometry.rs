//! The voxel-to-world affine of a NIfTI header: sform, else qform, else pixdim.

use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};

use crate::bytes::Fields;

/// The geometry fields of a NIfTI-1 or NIfTI-2 header, in double precision.
pub(super) struct Geometry {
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
    pub(super) fn of_nifti2(f: &Fields) -> Self {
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

    pub(super) fn of_nifti1(h: &nifti::NiftiHeader) -> Self {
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
pub(super) fn affine(h: &Geometry) -> Result<Matrix4<f64>, String> {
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
