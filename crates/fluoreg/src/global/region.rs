//! The region a global search explores: a set of poses of the CT in the world frame.
//!
//! A rotation `R` (the CT's `world_from_ct` rotation) is described by where it sends the CT's
//! superior axis `s = R e_z` (the CT frame is LPS, so `+z` is the head) and by its roll about
//! that axis. Head-first poses keep `s` near the world's superior axis `+z`, feet-first ones
//! near `-z`; the *tilt* is the angle between `s` and that axis. Every rotation is written
//! `R = A(d) F Rz(roll)`: `F` the identity head-first, `Ry(180)` feet-first (the patient turned
//! end for end about the anterior-posterior axis, still supine); `d = F`-corrected `s` on the
//! upper hemisphere, and `A(d)` the smallest rotation taking `+z` to `d`. Roll 0 is supine as
//! in the CT, 180 prone, +90 and -90 on either side. The translation is where the CT's grid
//! centre lies in the world, relative to the isocentre (the world origin), per world axis.

use nalgebra::{Matrix3, Point3, Rotation3, Unit, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::geometry::{angles_deg_from_rotation, rotation_from_angles_deg, Camera, Pose};

crate::closed_choice! {
    /// Which way along the table the CT may lie (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum Orientation as "orientation" {
        /// Head-first or feet-first. The default.
        #[default]
        Either = "either",
        /// The CT's superior axis near the world's.
        HeadFirst = "head-first",
        /// The CT's superior axis near the opposite of the world's.
        FeetFirst = "feet-first",
    }
}

impl Orientation {
    /// The flips `F` this orientation allows: `false` head-first, `true` feet-first.
    pub(crate) fn flips(self) -> &'static [bool] {
        match self {
            Orientation::Either => &[false, true],
            Orientation::HeadFirst => &[false],
            Orientation::FeetFirst => &[true],
        }
    }
}

/// A set of poses of the CT in the world (see the module documentation for the terms): the
/// `[start]` of a case file with `search = "global"`, `fluoreg register --start global`. The
/// defaults are the region: any roll, the superior axis within 45 degrees of the
/// table's axis either way, the grid centre within 100 mm of the isocentre per world axis.
/// Every pose of the region also puts the grid centre's projection inside every detector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchRegion {
    /// Head-first, feet-first or either. Default either.
    pub orientation: Orientation,
    /// Largest angle between the CT's superior axis and the world's (or its opposite),
    /// degrees, 0 to 90. Default 45.
    pub tilt_deg: f64,
    /// The roll about the CT's superior axis, `[from, to]` degrees (0 supine, 180 prone);
    /// `from < to`, at most 360 apart; angles are read modulo 360. Default `[-180, 180]`.
    pub roll_deg: [f64; 2],
    /// Half-widths of the box of grid-centre positions about the isocentre, per world axis
    /// `[x, y, z]`, mm. Default 100 each.
    pub translation_mm: [f64; 3],
}

impl Default for SearchRegion {
    fn default() -> Self {
        Self {
            orientation: Orientation::Either,
            tilt_deg: 45.0,
            roll_deg: [-180.0, 180.0],
            translation_mm: [100.0; 3],
        }
    }
}

/// A rotation in the region's terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegionAngles {
    /// Feet-first (`F = Ry(180)`).
    pub feet_first: bool,
    /// Angle between the superior axis and the table's axis, degrees.
    pub tilt_deg: f64,
    /// Roll about the superior axis, degrees in (-180, 180].
    pub roll_deg: f64,
}

/// The smallest rotation taking `+z` to the unit vector `d` (`d` not `-z`).
fn from_z_to(d: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::rotation_between(&Vector3::z(), d)
        .unwrap_or_else(Rotation3::identity)
        .into_inner()
}

/// `F` of a flip: the identity, or `Ry(180)`.
fn flip(feet_first: bool) -> Matrix3<f64> {
    if feet_first {
        Matrix3::new(-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0)
    } else {
        Matrix3::identity()
    }
}

/// An angle in degrees brought into (-180, 180].
pub(crate) fn wrap_deg(a: f64) -> f64 {
    let w = a.rem_euclid(360.0);
    if w > 180.0 {
        w - 360.0
    } else {
        w
    }
}

/// The rotation `A(d) F Rz(roll)` of a superior-axis direction `d` (upper hemisphere, unit),
/// a flip and a roll.
pub(crate) fn rotation_of(d: &Vector3<f64>, feet_first: bool, roll_deg: f64) -> Matrix3<f64> {
    from_z_to(d) * flip(feet_first) * rotation_from_angles_deg([0.0, 0.0, roll_deg])
}

/// The region's terms of a rotation.
pub fn region_angles(r: &Matrix3<f64>) -> RegionAngles {
    let s = r * Vector3::z();
    let feet_first = s.z < 0.0;
    let d = if feet_first { -s } else { s };
    let tilt_deg = d.z.clamp(-1.0, 1.0).acos().to_degrees();
    let roll = flip(feet_first).transpose() * from_z_to(&d).transpose() * r;
    let roll_deg = roll[(1, 0)].atan2(roll[(0, 0)]).to_degrees();
    RegionAngles {
        feet_first,
        tilt_deg,
        roll_deg: wrap_deg(roll_deg),
    }
}

impl SearchRegion {
    /// Fails with the field named when a value is out of range.
    pub fn validate(&self) -> Result<()> {
        if !(self.tilt_deg.is_finite() && (0.0..=90.0).contains(&self.tilt_deg)) {
            return Err(Error::invalid(
                "region tilt_deg",
                "0 to 90 degrees",
                self.tilt_deg,
            ));
        }
        let [from, to] = self.roll_deg;
        if !(from.is_finite() && to.is_finite() && from < to && to - from <= 360.0) {
            return Err(Error::invalid(
                "region roll_deg",
                "[from, to] degrees with from < to, at most 360 apart",
                format!("{:?}", self.roll_deg),
            ));
        }
        if let Some(i) = (0..3).find(|&i| {
            let h = self.translation_mm[i];
            !(h.is_finite() && (0.0..=1000.0).contains(&h))
        }) {
            return Err(Error::invalid(
                format!("region translation_mm[{i}]"),
                "a half-width from 0 to 1000 mm",
                self.translation_mm[i],
            ));
        }
        Ok(())
    }

    /// Whether a roll (degrees, any turn) lies in the region's roll range.
    pub fn roll_allowed(&self, roll_deg: f64) -> bool {
        let [from, to] = self.roll_deg;
        to - from >= 360.0 || (roll_deg - from).rem_euclid(360.0) <= to - from
    }

    /// Whether the rotation part lies in the region.
    pub fn contains_rotation(&self, r: &Matrix3<f64>) -> bool {
        let a = region_angles(r);
        self.orientation.flips().contains(&a.feet_first)
            && a.tilt_deg <= self.tilt_deg
            && self.roll_allowed(a.roll_deg)
    }

    /// The grid centre's world position at `pose` (`c + t`), mm.
    pub fn centre_in_world(pose: &Pose) -> Point3<f64> {
        pose.world_from_ct() * pose.centre_in_ct
    }

    /// Whether `pose` (about the grid centre) lies in the region for these cameras: its
    /// rotation, its grid centre within the box, and that centre projecting inside every
    /// detector.
    pub fn contains<'a>(&self, pose: &Pose, cameras: impl IntoIterator<Item = &'a Camera>) -> bool {
        let r = rotation_from_angles_deg([pose.params[3], pose.params[4], pose.params[5]]);
        let centre = Self::centre_in_world(pose);
        self.contains_rotation(&r)
            && (0..3).all(|i| centre[i].abs() <= self.translation_mm[i])
            && cameras.into_iter().all(|c| projects_inside(c, &centre))
    }

    /// How close `pose` lies to the region's boundary, as the smallest margin: degrees of tilt
    /// or roll, or mm of translation (0 on the boundary). Cameras are not considered.
    pub fn margin(&self, pose: &Pose) -> f64 {
        let r = rotation_from_angles_deg([pose.params[3], pose.params[4], pose.params[5]]);
        let a = region_angles(&r);
        let centre = Self::centre_in_world(pose);
        let mut margin = self.tilt_deg - a.tilt_deg;
        let [from, to] = self.roll_deg;
        if to - from < 360.0 {
            let into = (a.roll_deg - from).rem_euclid(360.0);
            margin = margin.min(into.min(to - from - into));
        }
        for i in 0..3 {
            margin = margin.min(self.translation_mm[i] - centre[i].abs());
        }
        margin
    }

    /// A pose uniform over the region's rotations (Haar measure restricted to the region)
    /// and translations (uniform over the box, redrawn until the grid centre projects inside
    /// every camera), about `centre_in_ct`. `None` when 10 000 draws found none.
    ///
    /// The rotation is drawn in the region's own terms, which is exact and works for any
    /// narrow region: the Haar measure is the uniform superior-axis direction on the sphere
    /// (uniform `cos(tilt)` over the cap, uniform azimuth) times a uniform roll about it
    /// (the rotations taking `+z` to `d` are `A(d) Rz(roll)`), and each allowed orientation
    /// is equally likely.
    pub fn sample(
        &self,
        rng: &mut impl Rng,
        centre_in_ct: Point3<f64>,
        cameras: &[&Camera],
    ) -> Option<Pose> {
        let flips = self.orientation.flips();
        let cos_max = self.tilt_deg.to_radians().cos();
        let [from, to] = self.roll_deg;
        let h = self.translation_mm;
        for _ in 0..10_000 {
            let feet = flips[rng.gen_range(0..flips.len())];
            let cos_tilt = rng.gen_range(cos_max..=1.0);
            let sin_tilt = (1.0 - cos_tilt * cos_tilt).max(0.0).sqrt();
            let azimuth = rng.gen_range(0.0..std::f64::consts::TAU);
            let d = Vector3::new(sin_tilt * azimuth.cos(), sin_tilt * azimuth.sin(), cos_tilt);
            let r = rotation_of(&d, feet, rng.gen_range(from..=to));
            let world: [f64; 3] = std::array::from_fn(|i| rng.gen_range(-h[i]..=h[i]));
            let world = Point3::from(world);
            if cameras.iter().all(|c| projects_inside(c, &world)) {
                return Some(pose_of(&r, &world, centre_in_ct));
            }
        }
        None
    }

    /// A pose just outside the region: drawn uniformly (rotations over SO(3), translations
    /// over the box) within 20 degrees of tilt and half the translations more than the
    /// region, kept when it is not in the region (its grid centre still projecting inside
    /// every detector).
    pub fn sample_outside(
        &self,
        rng: &mut impl Rng,
        centre_in_ct: Point3<f64>,
        cameras: &[&Camera],
    ) -> Option<Pose> {
        let wider = SearchRegion {
            orientation: Orientation::Either,
            tilt_deg: (self.tilt_deg + 20.0).min(90.0),
            roll_deg: [-180.0, 180.0],
            translation_mm: self.translation_mm.map(|h| 1.5 * h + 10.0),
        };
        self.sample_where(rng, centre_in_ct, cameras, |pose| {
            wider.contains(pose, cameras.iter().copied())
                && !self.contains(pose, cameras.iter().copied())
        })
    }

    fn sample_where(
        &self,
        rng: &mut impl Rng,
        centre_in_ct: Point3<f64>,
        cameras: &[&Camera],
        keep: impl Fn(&Pose) -> bool,
    ) -> Option<Pose> {
        let wide = self.translation_mm.map(|h| 1.5 * h + 10.0);
        for _ in 0..10_000 {
            let r = random_rotation(rng);
            let world: [f64; 3] = std::array::from_fn(|i| rng.gen_range(-wide[i]..=wide[i]));
            let pose = pose_of(&r, &Point3::from(world), centre_in_ct);
            if keep(&pose)
                && cameras
                    .iter()
                    .all(|c| projects_inside(c, &Point3::from(world)))
            {
                return Some(pose);
            }
        }
        None
    }
}

/// A rotation uniform over SO(3): a uniform unit quaternion (Shoemake 1992).
fn random_rotation(rng: &mut impl Rng) -> Matrix3<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.gen(), rng.gen(), rng.gen());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let q = nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    );
    Unit::new_normalize(q).to_rotation_matrix().into_inner()
}

/// The pose of rotation `r` that puts the grid centre `centre_in_ct` at `centre_in_world`.
pub(crate) fn pose_of(
    r: &Matrix3<f64>,
    centre_in_world: &Point3<f64>,
    centre_in_ct: Point3<f64>,
) -> Pose {
    let [rx, ry, rz] = angles_deg_from_rotation(r);
    let t = centre_in_world - centre_in_ct;
    Pose::new([t.x, t.y, t.z, rx, ry, rz], centre_in_ct)
}

/// Whether a world point projects inside a camera's detector.
pub(crate) fn projects_inside(camera: &Camera, point: &Point3<f64>) -> bool {
    camera.project(point).is_some_and(|p| {
        p.x >= -0.5
            && p.y >= -0.5
            && p.x <= camera.width() as f64 - 0.5
            && p.y <= camera.height() as f64 - 0.5
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn region_angles_read_back_what_made_the_rotation() {
        for &feet in &[false, true] {
            for (tilt, azimuth, roll) in [
                (0.0, 0.0, 37.0),
                (30.0, 120.0, -143.0),
                (44.0, 251.0, 180.0),
            ] {
                let (t, a) = (f64::to_radians(tilt), f64::to_radians(azimuth));
                let d = Vector3::new(t.sin() * a.cos(), t.sin() * a.sin(), t.cos());
                let r = rotation_of(&d, feet, roll);
                let back = region_angles(&r);
                assert_eq!(back.feet_first, feet);
                assert!((back.tilt_deg - tilt).abs() < 1e-9, "{back:?}");
                assert!(
                    wrap_deg(back.roll_deg - roll).abs() < 1e-9,
                    "{back:?} {roll}"
                );
            }
        }
        // Feet-first supine: the CT's head at the world's feet, its back still posterior.
        let r = rotation_of(&Vector3::z(), true, 0.0);
        assert!((r * Vector3::z() + Vector3::z()).norm() < 1e-12);
        assert!((r * Vector3::y() - Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn samples_lie_in_the_region_and_outside_samples_do_not() {
        let camera = crate::CArm::reference(64, 64, 6.0).camera().unwrap();
        let region = SearchRegion {
            roll_deg: [-60.0, 90.0],
            ..SearchRegion::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let c = Point3::new(10.0, -20.0, 30.0);
        let (mut feet, mut n) = (0, 0);
        for _ in 0..200 {
            let pose = region.sample(&mut rng, c, &[&camera]).unwrap();
            assert!(region.contains(&pose, [&camera]));
            assert!(region.margin(&pose) >= -1e-9);
            let r = rotation_from_angles_deg([pose.params[3], pose.params[4], pose.params[5]]);
            let a = region_angles(&r);
            assert!(
                a.tilt_deg <= 45.0 && (-60.0..=90.0).contains(&a.roll_deg),
                "{a:?}"
            );
            feet += a.feet_first as usize;
            n += 1;
            let out = region.sample_outside(&mut rng, c, &[&camera]).unwrap();
            assert!(!region.contains(&out, [&camera]));
        }
        // Head-first and feet-first equally likely (200 draws: 100 +- 3 sd is 57..143).
        assert!((57..=143).contains(&feet), "{feet} of {n}");
        let bad = SearchRegion {
            roll_deg: [10.0, -10.0],
            ..SearchRegion::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("roll_deg"));
    }
}
