//! Scoring a found pose against the true one: the one definition used by the demo,
//! `register` (when the case gives a truth), the experiments and the tests.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::{mean_projection_error, mean_tre, target_points};
use crate::geometry::{Camera, Pose};
use crate::grid::Grid3;

/// Side of the cube of target points, mm (van de Kraats et al. 2005 evaluate a region of
/// interest around the anatomy; the paper's figures use the volume's extent).
pub const TARGET_CUBE_MM: f64 = 200.0;
/// Spacing of the target points, mm (21^3 = 9261 points in the default cube).
pub const TARGET_STEP_MM: f64 = 10.0;

/// The default target points of a volume: a regular grid of [`TARGET_STEP_MM`] filling a
/// cube of side [`TARGET_CUBE_MM`] about the grid centre, CT coordinates.
pub fn default_target_points(grid: &Grid3) -> Vec<Point3<f64>> {
    target_points(&grid.centre_in_ct(), TARGET_CUBE_MM, TARGET_STEP_MM)
}

/// How far a found pose is from the truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Mean target registration error over the points, mm.
    pub tre_mm: f64,
    /// Mean projection error per view (the cameras' order), pixels.
    pub pe_px: Vec<f64>,
    /// Angle of the residual rotation `R_true^T R_found`, degrees.
    pub rotation_error_deg: f64,
    /// Distance between the rotation centre mapped by both poses, mm.
    pub translation_error_mm: f64,
}

impl Score {
    /// The mean projection error over views, pixels (0 without views).
    pub fn mean_pe_px(&self) -> f64 {
        self.pe_px.iter().sum::<f64>() / self.pe_px.len().max(1) as f64
    }
}

/// Score `found` against `truth` on the target points, with the projection error in each
/// camera. Both poses must share the rotation centre (they do within one registration).
pub fn score<'a>(
    truth: &Pose,
    found: &Pose,
    cameras: impl IntoIterator<Item = &'a Camera>,
    points_in_ct: &[Point3<f64>],
) -> Score {
    let t = truth.world_from_ct();
    let f = found.world_from_ct();
    let residual = t.rotation.inverse() * f.rotation;
    let c = truth.centre_in_ct;
    Score {
        tre_mm: mean_tre(&t, &f, points_in_ct),
        pe_px: cameras
            .into_iter()
            .map(|camera| mean_projection_error(camera, &t, &f, points_in_ct))
            .collect(),
        rotation_error_deg: residual.angle().to_degrees(),
        translation_error_mm: (t * c - f * c).norm(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::CArm;

    #[test]
    fn a_pure_translation_scores_its_length_everywhere_and_the_identity_zero() {
        let grid = Grid3::new(
            [10, 10, 10],
            nalgebra::Vector3::repeat(2.0),
            nalgebra::Vector3::zeros(),
            nalgebra::Matrix3::identity(),
        )
        .unwrap();
        let points = default_target_points(&grid);
        assert_eq!(points.len(), 21 * 21 * 21);
        let c = grid.centre_in_ct();
        let truth = Pose::new([0.0; 6], c);
        let camera = CArm::reference(64, 64, 4.0).camera().unwrap();
        let same = score(&truth, &truth, [&camera], &points);
        assert_eq!((same.tre_mm, same.rotation_error_deg), (0.0, 0.0));
        assert_eq!(same.pe_px, vec![0.0]);
        let moved = Pose::new([3.0, 0.0, 4.0, 0.0, 0.0, 0.0], c);
        let s = score(&truth, &moved, [&camera], &points);
        assert!((s.tre_mm - 5.0).abs() < 1e-9 && (s.translation_error_mm - 5.0).abs() < 1e-9);
        let turned = Pose::new([0.0, 0.0, 0.0, 0.0, 0.0, 7.0], c);
        let s = score(&truth, &turned, [&camera], &points);
        assert!((s.rotation_error_deg - 7.0).abs() < 1e-9, "{s:?}");
        assert!(s.translation_error_mm < 1e-9);
    }
}
