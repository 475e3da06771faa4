//! What a camera sees of a CT at a pose, before anything is rendered: whether its source lies
//! inside the CT's box (a geometry no X-ray has: refused), and the share of its pixels whose
//! rays cross the box (a DRR that shows no CT is worth a warning, a simulated case that shows
//! none cannot register).

use nalgebra::{Isometry3, Vector3};

use super::camera::Camera;
use super::ray::clip_to_box;
use crate::error::{Error, Result};
use crate::grid::Grid3;

/// The CT's box in index space: voxel centres at integers, faces half a voxel beyond.
fn index_box(grid: &Grid3) -> (Vector3<f64>, Vector3<f64>) {
    let lo = Vector3::repeat(-0.5);
    let hi = Vector3::new(
        grid.dims[0] as f64 - 0.5,
        grid.dims[1] as f64 - 0.5,
        grid.dims[2] as f64 - 0.5,
    );
    (lo, hi)
}

/// The camera's source in the CT's index space at `world_from_ct`.
fn source_in_index(grid: &Grid3, camera: &Camera, world_from_ct: &Isometry3<f64>) -> Vector3<f64> {
    let in_ct = world_from_ct.inverse() * camera.source_in_world();
    (grid.index_from_ct() * in_ct.to_homogeneous()).xyz()
}

/// An error when the camera's source lies inside the CT's box at `world_from_ct` (`what`
/// names the pose for the message, e.g. `--pose` or `start pose`).
pub fn check_source_outside_ct(
    grid: &Grid3,
    camera: &Camera,
    world_from_ct: &Isometry3<f64>,
    what: &str,
) -> Result<()> {
    let s = source_in_index(grid, camera, world_from_ct);
    let (lo, hi) = index_box(grid);
    if (0..3).all(|a| s[a] > lo[a] && s[a] < hi[a]) {
        let mm = world_from_ct.inverse() * camera.source_in_world();
        return Err(Error::invalid(
            what,
            "a pose that puts the X-ray source outside the CT (no X-ray is taken from inside \
             the patient: check the pose's units, mm, and the source distance)",
            format!(
                "the source at ({:.1}, {:.1}, {:.1}) mm in the CT's frame, inside its box",
                mm.x, mm.y, mm.z
            ),
        ));
    }
    Ok(())
}

/// The share (0..1) of the camera's pixels whose rays cross the CT's box at `world_from_ct`,
/// from at most 32 x 32 pixels spread over the detector.
pub fn ct_coverage(grid: &Grid3, camera: &Camera, world_from_ct: &Isometry3<f64>) -> f64 {
    let index_from_world = grid.index_from_ct() * world_from_ct.inverse().to_homogeneous();
    let (lo, hi) = index_box(grid);
    let (w, h) = (camera.width(), camera.height());
    let (nu, nv) = (w.min(32), h.min(32));
    let mut hits = 0usize;
    for j in 0..nv {
        for i in 0..nu {
            let u = (i as f64 + 0.5) * w as f64 / nu as f64 - 0.5;
            let v = (j as f64 + 0.5) * h as f64 / nv as f64 - 0.5;
            let (origin, direction) = camera.ray_through_pixel(u, v);
            let o = (index_from_world * origin.to_homogeneous()).xyz();
            let d = (index_from_world * direction.to_homogeneous()).xyz();
            if clip_to_box(&o, &d, &lo, &hi, 0.0, f64::INFINITY).is_some() {
                hits += 1;
            }
        }
    }
    hits as f64 / (nu * nv) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CArm, Pose};

    #[test]
    fn a_source_inside_the_ct_is_refused_and_coverage_falls_to_zero_far_away() {
        let grid = Grid3::centred([100, 100, 100], Vector3::repeat(2.0)).unwrap();
        let camera = CArm::new(850.0, 1020.0, 64, 64, 2.0).camera().unwrap();
        let centre = grid.centre_in_ct();
        let at = |t: [f64; 3]| Pose::new([t[0], t[1], t[2], 0.0, 0.0, 0.0], centre).world_from_ct();
        assert!(check_source_outside_ct(&grid, &camera, &at([0.0; 3]), "pose").is_ok());
        // The AP source sits 850 mm posterior of the isocentre: a CT moved there holds it.
        let source = camera.source_in_world();
        let e = check_source_outside_ct(
            &grid,
            &camera,
            &at([source.x, source.y, source.z]),
            "--pose",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("--pose") && e.contains("inside its box"), "{e}");
        // A 200 mm cube at the isocentre fills this 128 mm field; a million mm away it is gone.
        assert!((ct_coverage(&grid, &camera, &at([0.0; 3])) - 1.0).abs() < 1e-12);
        assert_eq!(ct_coverage(&grid, &camera, &at([1e6, 0.0, 0.0])), 0.0);
        // Half the field: the cube's edge on the central ray.
        let half = ct_coverage(&grid, &camera, &at([100.0 * 850.0 / 850.0, 0.0, 0.0]));
        assert!(half > 0.3 && half < 0.7, "{half}");
    }
}
