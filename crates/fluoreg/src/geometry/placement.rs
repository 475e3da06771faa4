//! Placing a volume in the world, and the user's pose parameters.
//!
//! The library's pose parameters `p` give `world_from_ct(x) = R (x - c) + c + t` about the
//! rotation centre `c` (the grid centre). Users think of the translation as "where the grid
//! centre goes, relative to the isocentre": with the isocentre placement the library's
//! translation is the user's plus `-c`, so the identity user pose puts the grid centre on the
//! isocentre (the world origin) whatever the CT file's own coordinates. Without it (the CT
//! frame placement) the two are equal. Rotations are the same in both.

use nalgebra::Point3;

use super::{Pose, PoseParams};
use crate::grid::Grid3;
use crate::volume::Volume;

/// How a volume is put in the world at the user's zero translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Added to the user's translation to give the library's, mm (`-c` or zero).
    pub translation_mm: [f64; 3],
    /// The rotation centre of every pose, CT frame (the grid centre), mm.
    pub centre_in_ct: Point3<f64>,
}

impl Placement {
    /// The grid centre on the isocentre at zero translation (`centre_at_isocentre = true`),
    /// or the CT file's own coordinates taken as world coordinates (`false`).
    pub fn new(grid: &Grid3, centre_at_isocentre: bool) -> Self {
        let c = grid.centre_in_ct();
        let translation_mm = if centre_at_isocentre {
            [-c.x, -c.y, -c.z]
        } else {
            [0.0; 3]
        };
        Self {
            translation_mm,
            centre_in_ct: c,
        }
    }

    /// The isocentre placement: [`Placement::new`] with `true`.
    pub fn isocentre(grid: &Grid3) -> Self {
        Self::new(grid, true)
    }

    /// The library pose of user parameters `[tx, ty, tz]` mm, `[rx, ry, rz]` degrees.
    pub fn pose(&self, user: PoseParams) -> Pose {
        let mut p = user;
        for (v, placed) in p.iter_mut().zip(self.translation_mm) {
            *v += placed;
        }
        Pose::new(p, self.centre_in_ct)
    }

    /// The user parameters of a library pose (the placement removed).
    pub fn user_params(&self, pose: &Pose) -> PoseParams {
        let mut p = pose.params;
        for (v, placed) in p.iter_mut().zip(self.translation_mm) {
            *v -= placed;
        }
        p
    }
}

/// The volume moved (its grid origin shifted) so that its grid centre is the CT origin: the
/// other way to put the grid centre on the isocentre at the identity pose, used where the
/// pose parameters must be the user's (the experiments' offsets). Equivalent to
/// [`Placement::isocentre`] up to rounding.
pub fn centred_on_origin(mut volume: Volume<f32>) -> Volume<f32> {
    let centre = volume.grid.centre_in_ct();
    volume.grid.origin_mm -= centre.coords;
    volume
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn user_parameters_round_trip_and_zero_puts_the_centre_on_the_isocentre() {
        let grid = Grid3::new(
            [10, 20, 30],
            Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(5.0, -7.0, 100.0),
            nalgebra::Matrix3::identity(),
        )
        .unwrap();
        let placement = Placement::isocentre(&grid);
        let user = [1.0, -2.0, 3.0, 4.0, -5.0, 6.0];
        let pose = placement.pose(user);
        assert_eq!(placement.user_params(&pose), user);
        let at_zero = placement.pose([0.0; 6]).world_from_ct();
        let centre = at_zero * grid.centre_in_ct();
        assert!(centre.coords.norm() < 1e-12, "{centre}");
        let ct = Placement::new(&grid, false).pose([0.0; 6]).world_from_ct();
        assert!((ct * Point3::origin() - Point3::origin()).norm() < 1e-12);
        let moved = centred_on_origin(Volume::new(grid, vec![0.0f32; 6000]).unwrap());
        let c: Vector3<f64> = moved.grid.centre_in_ct().coords;
        assert!(c.norm() < 1e-12);
    }
}
