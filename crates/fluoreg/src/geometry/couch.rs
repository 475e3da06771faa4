//! The correction a radiotherapy user applies: IEC 61217 table top translations and rotations
//! that move the patient from where the registration found them to where the plan has them
//! (docs/couch-correction.md has a worked example).
//!
//! Frames. The world is the patient's LPS frame at the time of the X-ray with the imaging
//! isocentre at the origin (docs/carm-geometry.md); for a couch correction it must also be the
//! treatment room's at the machine isocentre (the imaging system calibrated to it). The plan
//! puts the CT's planned isocentre `p` (CT mm) on the machine isocentre with the CT's axes
//! the world's: `planned(x) = x - p`. The registration found `found(x) = R (x - c) + c + t`.
//! The correction is the rigid motion `T = planned . found^-1` of the world, written
//! `T(y) = Q y + u`: the couch turns by `Q` about the isocentre, then translates by `u`.
//!
//! IEC 61217 table top axes (couch at 0 degrees): `X_t` to the right of an observer at the
//! foot of the couch facing the gantry (lateral), `Y_t` towards the gantry (longitudinal),
//! `Z_t` up (vertical). How they lie in the patient's LPS frame depends on the patient
//! position ([`PatientPosition::table_from_lps`]). Rotations: pitch about `X_t`, roll about
//! `Y_t`, yaw about `Z_t`, each positive counter-clockwise seen from the axis' positive end
//! looking at the isocentre (the right-hand rule, as IEC 61217's rotations), degrees in
//! (-180, 180]; `Q_t = Rz(yaw) Ry(roll) Rx(pitch)` (pitch applied first).

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Vector3};
use serde::Serialize;

crate::closed_choice! {
    /// How the patient lies on the couch (DICOM PatientPosition, 0018,5100): head or feet
    /// first towards the gantry, supine or prone (a closed choice).
    #[non_exhaustive]
    pub enum PatientPosition as "patient position" {
        /// Head first, supine.
        Hfs = "HFS",
        /// Head first, prone.
        Hfp = "HFP",
        /// Feet first, supine.
        Ffs = "FFS",
        /// Feet first, prone.
        Ffp = "FFP",
    }
}

impl PatientPosition {
    /// The rotation from the patient's LPS axes to the table top axes: rows `X_t`, `Y_t`, `Z_t`
    /// in LPS. HFS: `X_t` the patient's left, `Y_t` the head, `Z_t` anterior (IEC 61217's
    /// patient system coincides with the table's); prone turns 180 degrees about `Y_t`
    /// (`X_t` the right, `Z_t` posterior); feet first turns 180 degrees about `Z_t`.
    pub fn table_from_lps(self) -> Matrix3<f64> {
        let (lateral, longitudinal, vertical) = match self {
            PatientPosition::Hfs => ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]),
            PatientPosition::Hfp => ([-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
            PatientPosition::Ffs => ([-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]),
            PatientPosition::Ffp => ([1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]),
        };
        Matrix3::from_rows(&[
            Vector3::from(lateral).transpose(),
            Vector3::from(longitudinal).transpose(),
            Vector3::from(vertical).transpose(),
        ])
    }
}

/// The couch correction in IEC 61217 table top terms (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CouchCorrection {
    /// The patient position it was computed for.
    pub patient_position: PatientPosition,
    /// Translation along `X_t` (+ to the right of an observer facing the gantry), mm.
    pub lateral_mm: f64,
    /// Translation along `Y_t` (+ towards the gantry), mm.
    pub longitudinal_mm: f64,
    /// Translation along `Z_t` (+ up), mm.
    pub vertical_mm: f64,
    /// Rotation about `X_t`, degrees (right-hand rule).
    pub pitch_deg: f64,
    /// Rotation about `Y_t`, degrees (right-hand rule).
    pub roll_deg: f64,
    /// Rotation about `Z_t` (the couch's isocentric rotation), degrees (right-hand rule).
    pub yaw_deg: f64,
}

/// The correction that moves the patient from `found` (the registration's `world_from_ct`) to
/// the plan (`isocentre_in_ct` on the world's origin, the CT's axes the world's), for a patient
/// lying as `position` says.
pub fn couch_correction(
    found: &Isometry3<f64>,
    isocentre_in_ct: &Point3<f64>,
    position: PatientPosition,
) -> CouchCorrection {
    let planned =
        Isometry3::translation(-isocentre_in_ct.x, -isocentre_in_ct.y, -isocentre_in_ct.z);
    let motion = planned * found.inverse();
    let m = position.table_from_lps();
    let u = m * motion.translation.vector;
    let q = Rotation3::from_matrix_unchecked(
        m * motion.rotation.to_rotation_matrix().matrix() * m.transpose(),
    );
    // Q = Rz(yaw) Ry(roll) Rx(pitch): nalgebra's Euler angles are (roll about x, pitch about
    // y, yaw about z) in that composition, named here by the table's axes.
    let (about_x, about_y, about_z) = q.euler_angles();
    CouchCorrection {
        patient_position: position,
        lateral_mm: u.x,
        longitudinal_mm: u.y,
        vertical_mm: u.z,
        pitch_deg: about_x.to_degrees(),
        roll_deg: about_y.to_degrees(),
        yaw_deg: about_z.to_degrees(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Pose, PoseParams};

    /// The found pose of a CT whose planned isocentre is `iso`, shifted by `shift_lps` (world
    /// mm) and turned by `turn_deg` about the patient's long axis (LPS z) about the isocentre.
    fn found(iso: Point3<f64>, shift_lps: [f64; 3], turn_deg: f64) -> Isometry3<f64> {
        // Planned: x - iso. Found: turned about the isocentre (the world's origin), shifted.
        let params: PoseParams = [
            shift_lps[0] - iso.x,
            shift_lps[1] - iso.y,
            shift_lps[2] - iso.z,
            0.0,
            0.0,
            turn_deg,
        ];
        Pose::new(params, iso).world_from_ct()
    }

    /// For each position, by hand from the module's words: a CT found 5 mm towards the
    /// patient's left needs the patient moved 5 mm to their right; on the table axis that
    /// holds the patient's left-right, with the sign of where their right lies. A turn of 3
    /// degrees about the long axis (the head's direction, LPS +z, right-hand rule) needs -3
    /// degrees about it; the long axis is `Y_t` head first, `-Y_t` feet first.
    #[test]
    fn a_shift_to_the_left_and_a_turn_about_the_long_axis_land_on_the_right_table_axes() {
        let iso = Point3::new(12.0, -30.0, 140.0);
        // (position, lateral mm for the shift, roll degrees for the turn)
        let expected = [
            // HFS: X_t is the patient's left, so the correction to their right is -X_t.
            (PatientPosition::Hfs, -5.0, -3.0),
            // HFP: X_t is the patient's right.
            (PatientPosition::Hfp, 5.0, -3.0),
            // FFS: X_t is the patient's right; the head points along -Y_t, so a turn about the
            // head's direction is the opposite turn about Y_t.
            (PatientPosition::Ffs, 5.0, 3.0),
            // FFP: X_t is the patient's left; the head along -Y_t.
            (PatientPosition::Ffp, -5.0, 3.0),
        ];
        for (position, lateral, roll) in expected {
            let c = couch_correction(&found(iso, [5.0, 0.0, 0.0], 0.0), &iso, position);
            let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
            assert!(
                close(c.lateral_mm, lateral)
                    && close(c.longitudinal_mm, 0.0)
                    && close(c.vertical_mm, 0.0),
                "{position}: {c:?}"
            );
            assert!(close(c.pitch_deg, 0.0) && close(c.roll_deg, 0.0) && close(c.yaw_deg, 0.0));
            let c = couch_correction(&found(iso, [0.0, 0.0, 0.0], 3.0), &iso, position);
            assert!(close(c.roll_deg, roll), "{position}: {c:?}");
            assert!(
                close(c.pitch_deg, 0.0) && close(c.yaw_deg, 0.0),
                "{position}: {c:?}"
            );
            // A turn about the isocentre moves nothing that lies on it.
            assert!(
                close(c.lateral_mm, 0.0) && close(c.vertical_mm, 0.0),
                "{position}: {c:?}"
            );
        }
        // Supine: a CT found 4 mm posterior (LPS +y) needs the patient raised towards
        // anterior, which is up (+Z_t); prone: anterior is down.
        let c = couch_correction(
            &found(iso, [0.0, 4.0, 0.0], 0.0),
            &iso,
            PatientPosition::Hfs,
        );
        assert!((c.vertical_mm - 4.0).abs() < 1e-9, "{c:?}");
        let c = couch_correction(
            &found(iso, [0.0, 4.0, 0.0], 0.0),
            &iso,
            PatientPosition::Hfp,
        );
        assert!((c.vertical_mm + 4.0).abs() < 1e-9, "{c:?}");
    }

    /// docs/couch-correction.md's worked example, its numbers computed by hand there.
    #[test]
    fn the_documented_example_gives_the_hand_computed_numbers() {
        let iso = Point3::new(10.0, -20.0, 30.0);
        let c = couch_correction(
            &found(iso, [3.0, 2.0, 5.0], 2.0),
            &iso,
            PatientPosition::Hfs,
        );
        let close = |a: f64, b: f64| (a - b).abs() < 5e-4;
        assert!(close(c.lateral_mm, -3.068), "{c:?}");
        assert!(close(c.longitudinal_mm, -5.000), "{c:?}");
        assert!(close(c.vertical_mm, 1.894), "{c:?}");
        assert!(close(c.roll_deg, -2.0) && close(c.pitch_deg, 0.0) && close(c.yaw_deg, 0.0));
    }

    #[test]
    fn the_correction_applied_to_the_found_pose_gives_the_plan() {
        let iso = Point3::new(-7.0, 22.0, 95.0);
        let f = Pose::new(
            [3.0, -6.0, 11.0, 2.0, -1.5, 4.0],
            Point3::new(1.0, 2.0, 3.0),
        )
        .world_from_ct();
        for position in [
            PatientPosition::Hfs,
            PatientPosition::Hfp,
            PatientPosition::Ffs,
            PatientPosition::Ffp,
        ] {
            let c = couch_correction(&f, &iso, position);
            let m = position.table_from_lps();
            let q_t = Rotation3::from_euler_angles(
                c.pitch_deg.to_radians(),
                c.roll_deg.to_radians(),
                c.yaw_deg.to_radians(),
            );
            let q = m.transpose() * q_t.matrix() * m;
            let u = m.transpose() * Vector3::new(c.lateral_mm, c.longitudinal_mm, c.vertical_mm);
            // The isocentre of the plan, where the found pose has it, goes to the origin.
            let at = f * iso;
            let moved = q * at.coords + u;
            assert!(moved.norm() < 1e-9, "{position}: {moved:?}");
        }
    }
}
