//! Voxel grids: how voxel indices map to millimetres in the CT frame.

use nalgebra::{Matrix3, Matrix4, Point3, Vector3};

use crate::error::{Error, Result};

/// A regular 3D grid of voxels placed in the CT (patient, DICOM LPS) frame.
///
/// `p_in_ct = origin + direction * diag(spacing) * index`, where `index = (i, j, k)` is
/// continuous, `i` runs fastest in memory, and an integer index is a voxel's centre. The
/// volume's box is therefore `[-0.5, dims - 0.5]` in index space.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid3 {
    /// Voxel counts along i, j, k.
    pub dims: [usize; 3],
    /// Voxel size along i, j, k in mm (all > 0).
    pub spacing_mm: Vector3<f64>,
    /// Position of voxel (0, 0, 0)'s centre in the CT frame, mm.
    pub origin_mm: Vector3<f64>,
    /// Columns are the directions of the i, j, k axes in the CT frame (orthonormal).
    pub direction: Matrix3<f64>,
}

impl Grid3 {
    /// A validated grid: dims >= 2 on each axis (trilinear interpolation needs two samples),
    /// finite positive spacing, finite origin, orthonormal direction (to 1e-4).
    pub fn new(
        dims: [usize; 3],
        spacing_mm: Vector3<f64>,
        origin_mm: Vector3<f64>,
        direction: Matrix3<f64>,
    ) -> Result<Self> {
        for (axis, &n) in dims.iter().enumerate() {
            if n < 2 {
                return Err(Error::invalid(
                    format!("dims[{axis}]"),
                    "at least 2 voxels",
                    n,
                ));
            }
        }
        // The voxel count within the limits before anyone allocates for it (overflow-safe).
        crate::limits::Limits::current().volume("dims", &dims, 4)?;
        for axis in 0..3 {
            let s = spacing_mm[axis];
            // Wide numeric bounds (inputs are held to `limits::PLAUSIBLE_SPACING_MM`; pyramid
            // levels go coarser): beyond them the renderers' f64 arithmetic loses the digits
            // of a voxel (Siddon gave negative line integrals at spacings of 1e20 mm).
            if !(s.is_finite() && (1e-6..=1e6).contains(&s)) {
                return Err(Error::invalid(
                    format!("spacing[{axis}]"),
                    "a spacing from 1e-6 to 1e6 mm",
                    s,
                ));
            }
            if !(origin_mm[axis].is_finite() && origin_mm[axis].abs() <= 1e9) {
                return Err(Error::invalid(
                    format!("origin[{axis}]"),
                    "a finite position within 1e9 mm",
                    origin_mm[axis],
                ));
            }
        }
        let gram = direction.transpose() * direction;
        if !direction.iter().all(|v| v.is_finite())
            || (gram - Matrix3::identity()).abs().max() > 1e-4
        {
            return Err(Error::invalid(
                "direction",
                "an orthonormal 3x3 matrix (columns = axis directions)",
                direction,
            ));
        }
        Ok(Self {
            dims,
            spacing_mm,
            origin_mm,
            direction,
        })
    }

    /// An axis-aligned grid (identity direction) whose voxel-grid centre sits at the CT origin.
    pub fn centred(dims: [usize; 3], spacing_mm: Vector3<f64>) -> Result<Self> {
        let half = Vector3::new(
            (dims[0] as f64 - 1.0) * 0.5,
            (dims[1] as f64 - 1.0) * 0.5,
            (dims[2] as f64 - 1.0) * 0.5,
        );
        Self::new(
            dims,
            spacing_mm,
            -half.component_mul(&spacing_mm),
            Matrix3::identity(),
        )
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// True when the grid holds no voxel (never for a validated grid).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Linear index of voxel (i, j, k) in memory (i fastest).
    pub fn linear_index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// The linear part `direction * diag(spacing)`: mm in CT per index unit.
    pub fn ct_from_index_linear(&self) -> Matrix3<f64> {
        self.direction * Matrix3::from_diagonal(&self.spacing_mm)
    }

    /// The 4x4 affine `ct_from_index`.
    pub fn ct_from_index(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.ct_from_index_linear());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.origin_mm);
        m
    }

    /// The 4x4 affine `index_from_ct` (inverse of [`Grid3::ct_from_index`]).
    pub fn index_from_ct(&self) -> Matrix4<f64> {
        let inv_linear =
            Matrix3::from_diagonal(&self.spacing_mm.map(|s| 1.0 / s)) * self.direction.transpose();
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&inv_linear);
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&(-inv_linear * self.origin_mm));
        m
    }

    /// The CT position of a continuous index.
    pub fn point_from_index(&self, index: &Vector3<f64>) -> Point3<f64> {
        Point3::from(self.origin_mm + self.ct_from_index_linear() * index)
    }

    /// The centre of the voxel grid, index `(dims - 1) / 2`, in the CT frame: the default
    /// rotation centre of the pose.
    pub fn centre_in_ct(&self) -> Point3<f64> {
        let c = Vector3::new(
            (self.dims[0] as f64 - 1.0) * 0.5,
            (self.dims[1] as f64 - 1.0) * 0.5,
            (self.dims[2] as f64 - 1.0) * 0.5,
        );
        self.point_from_index(&c)
    }

    /// The smallest voxel size, mm.
    pub fn min_spacing_mm(&self) -> f64 {
        self.spacing_mm.min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_and_ct_affines_are_inverse() {
        let dir = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.9).into_inner();
        let g = Grid3::new(
            [4, 5, 6],
            Vector3::new(0.7, 1.1, 2.5),
            Vector3::new(-10.0, 3.0, 40.0),
            dir,
        )
        .unwrap();
        let prod = g.ct_from_index() * g.index_from_ct();
        assert!((prod - Matrix4::identity()).abs().max() < 1e-12);
        let p = g.point_from_index(&Vector3::new(1.0, 2.0, 3.0));
        let expected = g.origin_mm + dir * Vector3::new(0.7, 2.2, 7.5);
        assert!((p.coords - expected).norm() < 1e-12);
    }

    #[test]
    fn centred_grid_has_its_centre_at_the_origin() {
        let g = Grid3::centred([5, 4, 3], Vector3::new(1.0, 2.0, 3.0)).unwrap();
        assert!(g.centre_in_ct().coords.norm() < 1e-12);
        assert_eq!(g.origin_mm, Vector3::new(-2.0, -3.0, -3.0));
    }

    #[test]
    fn bad_grids_are_refused_with_the_field_named() {
        let s = Vector3::new(1.0, 1.0, 1.0);
        let o = Vector3::zeros();
        let i = Matrix3::identity();
        let e = Grid3::new([4, 4, 1], s, o, i).unwrap_err();
        assert!(e.to_string().contains("dims[2]"), "{e}");
        let e = Grid3::new([4, 4, 4], Vector3::new(1.0, 0.0, 1.0), o, i).unwrap_err();
        assert!(e.to_string().contains("spacing[1]"), "{e}");
        let e = Grid3::new([4, 4, 4], Vector3::new(1.0, -2.0, 1.0), o, i).unwrap_err();
        assert!(e.to_string().contains("spacing[1]"), "{e}");
        let e = Grid3::new([4, 4, 4], s, o, i * 2.0).unwrap_err();
        assert!(e.to_string().contains("direction"), "{e}");
        let e = Grid3::new([4, 4, 4], s, Vector3::new(f64::NAN, 0.0, 0.0), i).unwrap_err();
        assert!(e.to_string().contains("origin[0]"), "{e}");
    }
}
