//! Rigid poses from six parameters, `R = Rx Ry Rz` about a rotation centre.

use crate::error::{Error, Result};

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

/// Six rigid parameters `[tx, ty, tz, rx, ry, rz]`: translations in mm, rotations in degrees.
///
/// They act about a rotation centre `c` (in CT coordinates, see [`Pose`]):
/// `world_from_ct(x) = R(rx, ry, rz) (x - c) + c + t`, with `R = Rx(rx) Ry(ry) Rz(rz)` as in
/// Zikic et al. (2010). Updates add in parameter space: `p_new = p + dp`.
pub type PoseParams = [f64; 6];

/// The largest rotation parameter a user pose may give, degrees: one turn. A larger angle
/// names no pose that a smaller one does not, and far beyond it (1e308 degrees) the angle's
/// remainder after whole turns is lost to rounding, so the pose is whatever the rounding gives.
pub const MAX_ROTATION_DEG: f64 = 360.0;

/// Check six pose parameters a user gave: all finite, each rotation within
/// +-[`MAX_ROTATION_DEG`].
pub fn check_pose_params(params: &PoseParams) -> Result<()> {
    const NAMES: [&str; 6] = ["tx", "ty", "tz", "rx", "ry", "rz"];
    for (k, &v) in params.iter().enumerate() {
        if !v.is_finite() {
            return Err(Error::invalid(NAMES[k], "a finite number", v));
        }
        if k >= 3 && v.abs() > MAX_ROTATION_DEG {
            return Err(Error::invalid(
                NAMES[k],
                format!("an angle within +-{MAX_ROTATION_DEG} degrees (one turn)"),
                v,
            ));
        }
    }
    Ok(())
}

/// The rotation `Rx(rx) Ry(ry) Rz(rz)`, angles in degrees (right-handed, counter-clockwise
/// when looking down the positive axis).
pub fn rotation_from_angles_deg(angles_deg: [f64; 3]) -> Matrix3<f64> {
    let [rx, ry, rz] = angles_deg.map(f64::to_radians);
    let x = Rotation3::from_axis_angle(&Vector3::x_axis(), rx);
    let y = Rotation3::from_axis_angle(&Vector3::y_axis(), ry);
    let z = Rotation3::from_axis_angle(&Vector3::z_axis(), rz);
    (x * y * z).into_inner()
}

/// The angles `[rx, ry, rz]` in degrees with `R = Rx(rx) Ry(ry) Rz(rz)`, `ry` in [-90, 90].
///
/// From `R = Rx Ry Rz`: `R[0][2] = sin ry`, `R[1][2] = -sin rx cos ry`, `R[2][2] = cos rx cos ry`,
/// `R[0][1] = -cos ry sin rz`, `R[0][0] = cos ry cos rz`. At gimbal lock (`cos ry = 0`) only
/// `rx ± rz` is defined; `rz = 0` is chosen.
pub fn angles_deg_from_rotation(r: &Matrix3<f64>) -> [f64; 3] {
    let sy = r[(0, 2)].clamp(-1.0, 1.0);
    let ry = sy.asin();
    let cy = (r[(0, 0)].powi(2) + r[(0, 1)].powi(2)).sqrt();
    let (rx, rz) = if cy > 1e-9 {
        ((-r[(1, 2)]).atan2(r[(2, 2)]), (-r[(0, 1)]).atan2(r[(0, 0)]))
    } else {
        (r[(2, 1)].atan2(r[(1, 1)]), 0.0)
    };
    [rx.to_degrees(), ry.to_degrees(), rz.to_degrees()]
}

/// A rigid pose of the CT in the world: six parameters about a fixed rotation centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// `[tx, ty, tz]` mm, `[rx, ry, rz]` degrees.
    pub params: PoseParams,
    /// The rotation centre in CT coordinates, mm (default: the volume's grid centre).
    pub centre_in_ct: Point3<f64>,
}

impl Pose {
    /// A pose from its parameters and rotation centre.
    pub fn new(params: PoseParams, centre_in_ct: Point3<f64>) -> Self {
        Self {
            params,
            centre_in_ct,
        }
    }

    /// The rigid transform `world_from_ct(x) = R (x - c) + c + t`.
    pub fn world_from_ct(&self) -> Isometry3<f64> {
        let p = &self.params;
        let r = rotation_from_angles_deg([p[3], p[4], p[5]]);
        let c = self.centre_in_ct.coords;
        let t = Vector3::new(p[0], p[1], p[2]);
        let rotation = UnitQuaternion::from_matrix(&r);
        let translation = c + t - r * c;
        Isometry3::from_parts(Translation3::from(translation), rotation)
    }

    /// `world_from_ct` as a 4x4 homogeneous matrix.
    pub fn world_from_ct_matrix(&self) -> Matrix4<f64> {
        self.world_from_ct().to_homogeneous()
    }

    /// The parameters of a rigid transform about the given centre: the inverse of
    /// [`Pose::world_from_ct`], `t = t' + R c - c` where `t'` is the transform's translation.
    pub fn from_world_from_ct(world_from_ct: &Isometry3<f64>, centre_in_ct: Point3<f64>) -> Self {
        let r = world_from_ct.rotation.to_rotation_matrix().into_inner();
        let [rx, ry, rz] = angles_deg_from_rotation(&r);
        let c = centre_in_ct.coords;
        let t = world_from_ct.translation.vector + r * c - c;
        Self::new([t.x, t.y, t.z, rx, ry, rz], centre_in_ct)
    }

    /// The pose of a 4x4 `world_from_ct` matrix (row `r`, column `c` at `m[(r, c)]`), checked:
    /// finite, last row `0 0 0 1`, the upper 3x3 block a rotation (orthonormal to 1e-6,
    /// determinant +1). The rotation centre is kept as given.
    pub fn from_world_from_ct_matrix(m: &Matrix4<f64>, centre_in_ct: Point3<f64>) -> Result<Self> {
        let rows =
            || -> Vec<Vec<f64>> { m.row_iter().map(|r| r.iter().copied().collect()).collect() };
        let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        if !m.iter().all(|v| v.is_finite()) || last != [0.0, 0.0, 0.0, 1.0] {
            return Err(Error::invalid(
                "world_from_ct",
                "a finite 4x4 rigid transform with last row 0 0 0 1",
                rows(),
            ));
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let off = (r.transpose() * r - Matrix3::identity()).abs().max();
        if off > 1e-6 || r.determinant() <= 0.0 {
            return Err(Error::invalid(
                "world_from_ct",
                "a rotation in the upper 3x3 block (orthonormal, determinant +1: no scaling, shear or mirroring)",
                rows(),
            ));
        }
        let rotation = Rotation3::from_matrix_unchecked(r);
        let translation = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
        let iso = Isometry3::from_parts(translation, rotation.into());
        Ok(Self::from_world_from_ct(&iso, centre_in_ct))
    }

    /// The same pose with `dp` added to its parameters.
    pub fn offset(&self, dp: &PoseParams) -> Self {
        let mut params = self.params;
        for (p, d) in params.iter_mut().zip(dp) {
            *p += d;
        }
        Self::new(params, self.centre_in_ct)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn user_poses_within_one_turn_pass_and_others_are_refused() {
        assert!(check_pose_params(&[1e4, -3.0, 0.0, 360.0, -360.0, 0.0]).is_ok());
        for bad in [
            [0.0, 0.0, 0.0, 0.0, 0.0, 360.5],
            [0.0, 0.0, 0.0, -1e308, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0],
        ] {
            assert!(check_pose_params(&bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_rigid_matrix_gives_back_its_pose_and_others_are_refused() {
        let pose = Pose::new(
            [5.0, -3.0, 12.0, 20.0, -35.0, 8.0],
            Point3::new(1.0, -2.0, 4.0),
        );
        let m = pose.world_from_ct_matrix();
        let back = Pose::from_world_from_ct_matrix(&m, pose.centre_in_ct).unwrap();
        assert!((back.world_from_ct_matrix() - m).abs().max() < 1e-12);
        for (r, c, v) in [(0, 0, 1.01), (3, 0, 0.1), (1, 3, f64::NAN)] {
            let mut bad = m;
            bad[(r, c)] = v;
            let e = Pose::from_world_from_ct_matrix(&bad, pose.centre_in_ct).unwrap_err();
            assert!(e.to_string().contains("world_from_ct"), "{e}");
        }
        let mirrored = m * Matrix4::from_diagonal(&nalgebra::Vector4::new(-1.0, 1.0, 1.0, 1.0));
        assert!(Pose::from_world_from_ct_matrix(&mirrored, pose.centre_in_ct).is_err());
    }

    use super::*;
    use proptest::prelude::*;

    #[test]
    fn rotation_order_is_rx_ry_rz_on_a_hand_computed_case() {
        // rz = 90 first maps x to y; ry = 90 then maps y to y; rx = 90 maps y to z.
        // So R x = z. Likewise R z: Rz leaves z, Ry(90) maps z to x, Rx leaves x: R z = x.
        let r = rotation_from_angles_deg([90.0, 90.0, 90.0]);
        let rx = r * Vector3::x();
        let rz = r * Vector3::z();
        assert!((rx - Vector3::z()).norm() < 1e-12, "{rx}");
        assert!((rz - Vector3::x()).norm() < 1e-12, "{rz}");
        // A single small case written out: Rx(30) alone.
        let r = rotation_from_angles_deg([30.0, 0.0, 0.0]);
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let expected = Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c);
        assert!((r - expected).abs().max() < 1e-12);
    }

    #[test]
    fn rotation_is_about_the_centre() {
        let c = Point3::new(10.0, 20.0, 30.0);
        let pose = Pose::new([1.0, 2.0, 3.0, 40.0, -20.0, 15.0], c);
        let moved = pose.world_from_ct() * c;
        assert!((moved - Point3::new(11.0, 22.0, 33.0)).norm() < 1e-12);
    }

    #[test]
    fn gimbal_lock_still_gives_the_same_rotation() {
        let r = rotation_from_angles_deg([25.0, 90.0, 10.0]);
        let back = rotation_from_angles_deg(angles_deg_from_rotation(&r));
        assert!((r - back).abs().max() < 1e-9);
    }

    proptest! {
        #[test]
        fn params_matrix_params_round_trip(
            t in prop::array::uniform3(-200.0f64..200.0),
            r in prop::array::uniform3(-89.0f64..89.0),
            c in prop::array::uniform3(-300.0f64..300.0),
        ) {
            let centre = Point3::new(c[0], c[1], c[2]);
            let pose = Pose::new([t[0], t[1], t[2], r[0], r[1], r[2]], centre);
            let back = Pose::from_world_from_ct(&pose.world_from_ct(), centre);
            for i in 0..6 {
                prop_assert!((back.params[i] - pose.params[i]).abs() < 1e-7,
                    "param {} {} vs {}", i, back.params[i], pose.params[i]);
            }
        }
    }
}
