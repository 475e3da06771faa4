//! A procedural head-like phantom, made in memory from a seed: the built-in default data.
//!
//! Values are linear attenuation coefficients mu in 1/mm (water 0.02), in a CT frame whose
//! origin is the grid centre (LPS axes: +x patient left, +y posterior, +z superior).
//! Structures: scalp, a skull shell with an occipital ridge, brain, two unequal ventricles,
//! a facial bone block and a nose (anterior, inferior), two dense petrous ridges, a one-sided
//! skull thickening and burr-hole plate, two small fiducial beads placed off every symmetry
//! plane, and two branching contrast-filled vessel
//! trees grown from the seed. The face, beads and vessels break every mirror and rotational
//! symmetry, so all six pose parameters are observable.

use nalgebra::{Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::volume::Volume;

/// Phantom settings.
#[derive(Clone, Debug, PartialEq)]
pub struct PhantomOptions {
    /// Seed of the vessel trees and the small shape variations.
    pub seed: u64,
    /// Voxels per axis.
    pub dims: [usize; 3],
    /// Isotropic voxel size, mm.
    pub voxel_mm: f64,
}

impl Default for PhantomOptions {
    /// 128^3 voxels of 1.5 mm: a 192 mm cube.
    fn default() -> Self {
        Self {
            seed: 0,
            dims: [128, 128, 128],
            voxel_mm: 1.5,
        }
    }
}

/// Attenuation of the phantom's tissues, 1/mm (mu_water = 0.02).
mod mu {
    pub const SOFT: f32 = 0.0205; // scalp, nose: ~25 HU
    pub const BRAIN: f32 = 0.0208; // ~40 HU
    pub const CSF: f32 = 0.0200; // ~0 HU
    pub const BONE: f32 = 0.05; // cortical skull: ~1500 HU
    pub const DENSE_BONE: f32 = 0.06; // petrous ridges: ~2000 HU
    pub const FACE_BONE: f32 = 0.034; // ~700 HU
    pub const CONTRAST: f32 = 0.15; // undiluted iodinated contrast in vessels: ~6500 HU
    pub const BEAD: f32 = 0.2; // a metal-like fiducial
}

/// A solid ellipsoid painted with a value.
struct Ellipsoid {
    centre: Vector3<f64>,
    semi_axes: Vector3<f64>,
    value: f32,
}

impl Ellipsoid {
    fn new(c: [f64; 3], a: [f64; 3], value: f32) -> Self {
        Self {
            centre: Vector3::from(c),
            semi_axes: Vector3::from(a),
            value,
        }
    }

    /// Approximate signed distance (mm, negative inside): `(rho - 1) / |grad rho|` with
    /// `rho = |(x - c) / a|`, exact to first order at the surface.
    fn signed_distance(&self, p: &Vector3<f64>) -> f64 {
        let q = (p - self.centre).component_div(&self.semi_axes);
        let rho = q.norm();
        if rho < 1e-9 {
            return -self.semi_axes.min();
        }
        let grad = q.component_div(&self.semi_axes).norm() / rho;
        (rho - 1.0) / grad
    }
}

/// A vessel segment: a capsule between two points.
struct Capsule {
    a: Vector3<f64>,
    b: Vector3<f64>,
    radius: f64,
}

impl Capsule {
    fn signed_distance(&self, p: &Vector3<f64>) -> f64 {
        let ab = self.b - self.a;
        let t = ((p - self.a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
        (p - (self.a + ab * t)).norm() - self.radius
    }
}

/// Fraction of a voxel of size `h` inside a surface at signed distance `sd` (a linear ramp over
/// one voxel: a simple partial-volume model that keeps edges free of staircase aliasing).
fn coverage(sd: f64, h: f64) -> f32 {
    (0.5 - sd / h).clamp(0.0, 1.0) as f32
}

/// One vessel branch still to grow.
struct Branch {
    start: Vector3<f64>,
    dir: Vector3<f64>,
    length: f64,
    radius: f64,
    /// Splits left below this branch.
    depth: usize,
}

/// Grow a branching tree: each branch is a wiggly chain of capsules; branches split in two
/// until they are thin or deep, and stop where they leave `inside`.
fn grow_tree(rng: &mut impl Rng, branch: Branch, inside: &Ellipsoid, out: &mut Vec<Capsule>) {
    let pieces = 4;
    let mut p = branch.start;
    let mut d = branch.dir.normalize();
    for _ in 0..pieces {
        let jitter = Vector3::new(
            rng.gen_range(-0.35..0.35),
            rng.gen_range(-0.35..0.35),
            rng.gen_range(-0.35..0.35),
        );
        d = (d + jitter).normalize();
        let q = p + d * (branch.length / pieces as f64);
        if inside.signed_distance(&q) > -3.0 {
            return;
        }
        out.push(Capsule {
            a: p,
            b: q,
            radius: branch.radius,
        });
        p = q;
    }
    if branch.depth == 0 || branch.radius < 0.6 {
        return;
    }
    let axis = Unit::new_normalize(d.cross(&Vector3::new(
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    )));
    for sign in [-1.0, 1.0] {
        let angle = sign * rng.gen_range(20.0f64..45.0).to_radians();
        let child = Branch {
            start: p,
            dir: Rotation3::from_axis_angle(&axis, angle) * d,
            length: branch.length * rng.gen_range(0.65..0.85),
            radius: branch.radius * rng.gen_range(0.68..0.8),
            depth: branch.depth - 1,
        };
        grow_tree(rng, child, inside, out);
    }
}

/// Every voxel's value from the layers painted in order (each replaces the earlier ones by
/// its partial coverage of the voxel).
fn paint_layers(grid: &Grid3, layers: &[Ellipsoid], h: f64) -> Vec<f32> {
    let [nx, ny, _] = grid.dims;
    let mut data = vec![0.0f32; grid.len()];
    data.par_chunks_mut(nx * ny)
        .enumerate()
        .for_each(|(k, slice)| {
            for j in 0..ny {
                for i in 0..nx {
                    let p = grid
                        .point_from_index(&Vector3::new(i as f64, j as f64, k as f64))
                        .coords;
                    let mut v = 0.0f32;
                    for e in layers {
                        let w = coverage(e.signed_distance(&p), h);
                        if w > 0.0 {
                            v += w * (e.value - v);
                        }
                    }
                    slice[j * nx + i] = v;
                }
            }
        });
    data
}

/// Contrast-filled vessels painted over `data`: only the voxels near each capsule.
fn paint_vessels(grid: &Grid3, vessels: &[Capsule], h: f64, data: &mut [f32]) {
    for c in vessels {
        let lo = c.a.inf(&c.b) - Vector3::repeat(c.radius + h);
        let hi = c.a.sup(&c.b) + Vector3::repeat(c.radius + h);
        let to_index = |p: Vector3<f64>| (p - grid.origin_mm) / h;
        let (il, ih) = (to_index(lo), to_index(hi));
        let range = |axis: usize| {
            let a = il[axis].floor().max(0.0) as usize;
            let b = (ih[axis].ceil().max(0.0) as usize).min(grid.dims[axis] - 1);
            a..=b
        };
        for k in range(2) {
            for j in range(1) {
                for i in range(0) {
                    let p = grid
                        .point_from_index(&Vector3::new(i as f64, j as f64, k as f64))
                        .coords;
                    let w = coverage(c.signed_distance(&p), h);
                    if w > 0.0 {
                        let n = grid.linear_index(i, j, k);
                        data[n] += w * (mu::CONTRAST - data[n]);
                    }
                }
            }
        }
    }
}

/// Make the phantom. Its physical size is the grid's (`dims * voxel_mm`); structures are laid
/// out for a 192 mm field and scale with the smallest side.
pub fn head_phantom(options: &PhantomOptions) -> Result<Volume<f32>> {
    if !(options.voxel_mm.is_finite() && options.voxel_mm > 0.0) {
        return Err(Error::invalid(
            "voxel_mm",
            "a finite voxel size > 0 mm",
            options.voxel_mm,
        ));
    }
    let h = options.voxel_mm;
    let grid = Grid3::centred(options.dims, Vector3::repeat(h))?;
    let field = options.dims.iter().min().copied().unwrap_or(0) as f64 * h;
    let s = field / 192.0;
    let sc = |v: [f64; 3]| v.map(|x| x * s);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(options.seed);
    let mut wobble = |x: f64| x * rng.gen_range(0.97..1.03);

    let head = [wobble(72.0), wobble(88.0), wobble(82.0)];
    let skin = Ellipsoid::new(sc([0.0, 0.0, -4.0]), sc(head), mu::SOFT);
    let skull_outer = Ellipsoid::new(skin.centre.into(), sc(head.map(|a| a * 0.95)), mu::BONE);
    let brain = Ellipsoid::new(skin.centre.into(), sc(head.map(|a| a * 0.88)), mu::BRAIN);
    // Painted in order: later structures replace earlier ones where they cover a voxel.
    let layers = vec![
        skin,
        Ellipsoid::new(sc([0.0, -80.0, -25.0]), sc([9.0, 14.0, 16.0]), mu::SOFT),
        skull_outer,
        Ellipsoid::new(sc([0.0, 70.0, -28.0]), sc([22.0, 12.0, 9.0]), mu::BONE),
        Ellipsoid::new(brain.centre.into(), brain.semi_axes.into(), mu::BRAIN),
        Ellipsoid::new(sc([-11.0, -2.0, 12.0]), sc([6.0, 24.0, 11.0]), mu::CSF),
        Ellipsoid::new(sc([12.0, 4.0, 10.0]), sc([5.0, 19.0, 9.0]), mu::CSF),
        Ellipsoid::new(
            sc([0.0, -58.0, -50.0]),
            sc([34.0, 18.0, 13.0]),
            mu::FACE_BONE,
        ),
        Ellipsoid::new(
            sc([-48.0, 12.0, -32.0]),
            sc([16.0, 7.0, 6.0]),
            mu::DENSE_BONE,
        ),
        Ellipsoid::new(
            sc([46.0, 15.0, -30.0]),
            sc([15.0, 7.0, 6.0]),
            mu::DENSE_BONE,
        ),
        // A unilateral skull thickening (right, frontal) and a titanium-like burr-hole plate
        // (left, parietal): real skulls are rarely mirror images.
        Ellipsoid::new(sc([-52.0, -30.0, 32.0]), sc([7.0, 22.0, 16.0]), mu::BONE),
        Ellipsoid::new(sc([40.0, 30.0, 58.0]), sc([9.0, 9.0, 2.5]), mu::BEAD),
        Ellipsoid::new(sc([31.0, -22.0, 41.0]), sc([3.0, 3.0, 3.0]), mu::BEAD),
        Ellipsoid::new(sc([-24.0, 33.0, -9.0]), sc([2.2, 2.2, 2.2]), mu::BEAD),
    ];

    let mut vessels = Vec::new();
    for (x, tilt) in [(-16.0, -0.35), (14.0, 0.3)] {
        let start = Vector3::from(sc([x, 8.0, -52.0]));
        let dir = Vector3::new(tilt, rng.gen_range(-0.3..0.1), 1.0);
        let root = Branch {
            start,
            dir,
            length: 34.0 * s,
            radius: 2.4 * s.max(0.5),
            depth: 5,
        };
        grow_tree(&mut rng, root, &brain, &mut vessels);
    }

    let mut data = paint_layers(&grid, &layers, h);
    paint_vessels(&grid, &vessels, h, &mut data);
    Volume::new(grid, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(seed: u64) -> Volume<f32> {
        head_phantom(&PhantomOptions {
            seed,
            dims: [48, 48, 48],
            voxel_mm: 4.0,
        })
        .unwrap()
    }

    #[test]
    fn has_air_outside_tissue_bone_and_contrast_inside() {
        let v = small(1);
        assert_eq!(v.get(0, 0, 0), 0.0, "corner is air");
        let centre = v.get(24, 24, 24);
        assert!((centre - mu::BRAIN).abs() < 2e-3 || (centre - mu::CSF).abs() < 2e-3);
        let max = v.data.iter().cloned().fold(0.0f32, f32::max);
        assert!(max > mu::DENSE_BONE, "beads or contrast present: {max}");
        assert!(v.data.iter().all(|x| x.is_finite() && *x >= 0.0));
        // Skull: along +x from the centre the values pass through bone.
        let profile: Vec<f32> = (24..48).map(|i| v.get(i, 24, 25)).collect();
        assert!(profile.iter().any(|&x| x > 0.03), "{profile:?}");
    }

    #[test]
    fn is_reproducible_from_its_seed_and_differs_between_seeds() {
        assert_eq!(small(5).data, small(5).data);
        assert_ne!(small(5).data, small(6).data);
    }

    #[test]
    fn is_not_mirror_symmetric() {
        let v = small(2);
        let n = 48;
        let diff = |f: &dyn Fn(usize, usize, usize) -> (usize, usize, usize)| -> f32 {
            let mut d = 0.0;
            for k in 0..n {
                for j in 0..n {
                    for i in 0..n {
                        let (a, b, c) = f(i, j, k);
                        d += (v.get(i, j, k) - v.get(a, b, c)).abs();
                    }
                }
            }
            d
        };
        let total: f32 = v.data.iter().sum();
        for mirror in [
            &|i, j, k| (n - 1 - i, j, k) as (usize, usize, usize),
            &|i, j, k| (i, n - 1 - j, k),
            &|i, j, k| (i, j, n - 1 - k),
        ] as [&dyn Fn(usize, usize, usize) -> (usize, usize, usize); 3]
        {
            // A mirror-symmetric phantom gives 0 here.
            let d = diff(mirror);
            assert!(d > 0.02 * total, "mirror difference {d} of total {total}");
        }
    }
}
