//! Trilinear ray marching: the midpoint rule along each ray clipped to the volume box.

use nalgebra::Vector3;

use super::Renderer;
use crate::error::{Error, Result};
use crate::geometry::clip_to_box;
use crate::grid::Grid3;
use crate::volume::Volume;

/// Renders by sampling mu with trilinear interpolation at equal steps along each ray.
///
/// For a ray clipped to the volume box `[-0.5, n - 0.5]` (index space) with length `L` mm, it
/// takes `N = ceil(L / step)` samples at the midpoints of `N` equal segments and returns
/// `L / N * sum(mu)`. Values between the outermost voxel centres and the box face take the
/// edge voxel's value (edge replication), so a uniform volume integrates exactly to `mu * L`.
///
/// Two exact shortcuts: rays are first clipped to the box around the non-zero voxels (air
/// outside it adds nothing), and positions advance in 32.32 fixed point, so the voxel index
/// of a sample is a shift and its interpolation weight a mask (no float-to-integer
/// conversion in the loop; the position error stays below 1e-6 voxel over any ray).
#[derive(Clone, Debug)]
pub struct RayMarcher {
    grid: Grid3,
    /// The volume with one replicated voxel on every side: no bounds logic in the inner loop.
    padded: Vec<f32>,
    padded_dims: [usize; 3],
    /// The box (index space) outside which every sample is 0: the non-zero voxels' bounding
    /// box grown by one voxel (the reach of trilinear interpolation), within the volume box.
    content_lo: Vector3<f64>,
    content_hi: Vector3<f64>,
    step_mm: f64,
    /// Per block of `BLOCK^3` padded voxels: every sample whose base voxel lies in the block
    /// reads only zeros (the block and its one-voxel reach are all 0), so it can be skipped.
    empty_blocks: Vec<bool>,
    block_dims: [usize; 3],
}

/// log2 of the block side of the empty-space map (8 voxels).
const BLOCK_SHIFT: u32 = 3;
const BLOCK: usize = 1 << BLOCK_SHIFT;

/// One in 32.32 fixed point.
const FIXED_ONE: f64 = 4_294_967_296.0;

impl RayMarcher {
    /// A marcher over `volume` (mu in 1/mm) with the given step in mm, or by default half the
    /// smallest voxel size. Fails on non-finite voxels or a step that is not > 0.
    pub fn new(volume: &Volume<f32>, step_mm: Option<f64>) -> Result<Self> {
        volume.check_finite()?;
        let step_mm = step_mm.unwrap_or(0.5 * volume.grid.min_spacing_mm());
        if !(step_mm.is_finite() && step_mm > 0.0) {
            return Err(Error::invalid("step_mm", "a finite step > 0 mm", step_mm));
        }
        let [nx, ny, nz] = volume.grid.dims;
        let padded_dims = [nx + 2, ny + 2, nz + 2];
        let mut padded = Vec::with_capacity(padded_dims.iter().product());
        for k in 0..nz + 2 {
            let kk = k.saturating_sub(1).min(nz - 1);
            for j in 0..ny + 2 {
                let jj = j.saturating_sub(1).min(ny - 1);
                let row = volume.grid.linear_index(0, jj, kk);
                padded.push(volume.data[row]);
                padded.extend_from_slice(&volume.data[row..row + nx]);
                padded.push(volume.data[row + nx - 1]);
            }
        }
        let (content_lo, content_hi) = content_box(volume);
        let (empty_blocks, block_dims) = empty_blocks(&padded, padded_dims);
        Ok(Self {
            grid: volume.grid.clone(),
            padded,
            padded_dims,
            content_lo,
            content_hi,
            step_mm,
            empty_blocks,
            block_dims,
        })
    }

    /// The sampling step along rays, mm.
    pub fn step_mm(&self) -> f64 {
        self.step_mm
    }

    /// Bytes held: the padded volume and the empty-space map.
    pub fn bytes_held(&self) -> usize {
        self.padded.len() * std::mem::size_of::<f32>() + self.empty_blocks.len()
    }

    /// The same marcher without empty-space skipping (every sample visited), to measure what
    /// the skipping gains; the results are identical.
    pub fn without_empty_space_skipping(mut self) -> Self {
        self.empty_blocks.iter_mut().for_each(|e| *e = false);
        self
    }

    /// The fraction of blocks of the empty-space map that are skipped (all zero).
    pub fn empty_fraction(&self) -> f64 {
        self.empty_blocks.iter().filter(|&&e| e).count() as f64
            / self.empty_blocks.len().max(1) as f64
    }

    /// The samples of one ray `source + t d` (`t` in `[0, 1]`, `|d| = d_len_mm` mm) that
    /// fall in the content box: `(first, last, t0, dt, weight)` where the samples are
    /// `t0 + (s + 0.5) dt` for `s` in `first..=last` and each adds `mu * weight`.
    #[inline]
    fn samples(
        &self,
        source: &Vector3<f64>,
        d: &Vector3<f64>,
        d_len_mm: f64,
    ) -> Option<(f64, f64, f64, f64, f64)> {
        let [nx, ny, nz] = self.grid.dims;
        let box_lo = Vector3::repeat(-0.5);
        let box_hi = Vector3::new(nx as f64 - 0.5, ny as f64 - 0.5, nz as f64 - 0.5);
        let (t0, t1) = clip_to_box(source, d, &box_lo, &box_hi, 0.0, 1.0)?;
        let length_mm = (t1 - t0) * d_len_mm;
        let n = (length_mm / self.step_mm).ceil().max(1.0);
        let dt = (t1 - t0) / n;
        // The samples are fixed by the whole clipped ray (so results do not depend on the
        // content box); only those inside the content box are visited.
        let (c0, c1) = clip_to_box(source, d, &self.content_lo, &self.content_hi, t0, t1)?;
        let first = ((c0 - t0) / dt - 0.5).ceil().max(0.0);
        let last = ((c1 - t0) / dt - 0.5).floor().min(n - 1.0);
        (last >= first).then_some((first, last, t0, dt, length_mm / n))
    }

    /// Samples per DRR: `(along the clipped rays, inside the content box)`, for benchmarks'
    /// samples-per-second figures.
    pub fn sample_counts(
        &self,
        camera: &crate::geometry::Camera,
        world_from_ct: &nalgebra::Isometry3<f64>,
    ) -> (u64, u64) {
        let rays = super::ViewRays::new(camera, world_from_ct, &self.grid);
        let [nx, ny, nz] = self.grid.dims;
        let box_hi = Vector3::new(nx as f64 - 0.5, ny as f64 - 0.5, nz as f64 - 0.5);
        let (mut all, mut visited) = (0u64, 0u64);
        for v in 0..camera.height() {
            for u in 0..camera.width() {
                let (d, len) = rays.direction(u as f64, v as f64);
                if let Some((t0, t1)) =
                    clip_to_box(&rays.source, &d, &Vector3::repeat(-0.5), &box_hi, 0.0, 1.0)
                {
                    all += ((t1 - t0) * len / self.step_mm).ceil().max(1.0) as u64;
                }
                if let Some((first, last, ..)) = self.samples(&rays.source, &d, len) {
                    visited += (last - first) as u64 + 1;
                }
            }
        }
        (all, visited)
    }

    /// The line integral along one ray `source + t d`, `t` in `[0, 1]`, `d_len_mm = |d|` in mm.
    #[inline]
    fn march(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> f32 {
        let Some((first, last, t0, dt, weight)) = self.samples(source, d, d_len_mm) else {
            return 0.0;
        };
        // +1: index space of the padded volume, where every sample lies in [0.5, n + 0.5].
        let start = source + d * (t0 + (first + 0.5) * dt) + Vector3::repeat(1.0);
        let inc = d * dt;
        let fixed = |x: f64| (x * FIXED_ONE).round() as i64;
        let (mut x, mut y, mut z) = (fixed(start.x), fixed(start.y), fixed(start.z));
        let (ix, iy, iz) = (fixed(inc.x), fixed(inc.y), fixed(inc.z));
        let [px, py, pz] = self.padded_dims;
        let (sy, sz) = (px, px * py);
        let data = &self.padded[..];
        const FRAC: f32 = 1.0 / 4_294_967_296.0;
        let [bx, by, _] = self.block_dims;
        let empty = &self.empty_blocks[..];
        let mut sum = 0.0f32;
        let mut left = (last - first) as u64 + 1;
        // Per axis, 1 / increment, for the samples left in a block (0 when not moving).
        let inv = |inc: i64| if inc != 0 { 1.0 / inc as f64 } else { 0.0 };
        let (vx, vy, vz) = (inv(ix), inv(iy), inv(iz));
        while left > 0 {
            let (i, j, k) = ((x >> 32) as usize, (y >> 32) as usize, (z >> 32) as usize);
            let block = (i >> BLOCK_SHIFT) + bx * ((j >> BLOCK_SHIFT) + by * (k >> BLOCK_SHIFT));
            // The samples from here that stay in this block: a tight loop without checks.
            let run = samples_in_block(x, ix, vx)
                .min(samples_in_block(y, iy, vy))
                .min(samples_in_block(z, iz, vz))
                .min(left);
            left -= run;
            if empty[block] {
                // They all add exactly 0: jump past them.
                x += ix * run as i64;
                y += iy * run as i64;
                z += iz * run as i64;
                continue;
            }
            for _ in 0..run {
                let (i, j, k) = ((x >> 32) as usize, (y >> 32) as usize, (z >> 32) as usize);
                debug_assert!(x >= 0 && y >= 0 && z >= 0 && i + 1 < px && j + 1 < py && k + 1 < pz);
                let fx = (x & 0xFFFF_FFFF) as f32 * FRAC;
                let fy = (y & 0xFFFF_FFFF) as f32 * FRAC;
                let fz = (z & 0xFFFF_FFFF) as f32 * FRAC;
                let b = i + j * sy + k * sz;
                let c00 = data[b] + fx * (data[b + 1] - data[b]);
                let c10 = data[b + sy] + fx * (data[b + sy + 1] - data[b + sy]);
                let c01 = data[b + sz] + fx * (data[b + sz + 1] - data[b + sz]);
                let c11 = data[b + sy + sz] + fx * (data[b + sy + sz + 1] - data[b + sy + sz]);
                let c0 = c00 + fy * (c10 - c00);
                let c1 = c01 + fy * (c11 - c01);
                sum += c0 + fz * (c1 - c0);
                x += ix;
                y += iy;
                z += iz;
            }
        }
        sum * weight as f32
    }
}

/// How many samples, starting at fixed-point coordinate `x` and stepping by `inc` (`inv` =
/// `1 / inc`), stay in the current block along this axis: at least 1, never more than the
/// exact count (so a run never leaves its block), unbounded when the axis does not move.
#[inline]
fn samples_in_block(x: i64, inc: i64, inv: f64) -> u64 {
    let shift = 32 + BLOCK_SHIFT;
    // The exact count is ceil(distance / |inc|) to the face ahead; computed in f64 with a
    // margin of 1e-6 below, it can only come out one short, which is safe.
    let distance = if inc > 0 {
        (((x >> shift) + 1) << shift) - x
    } else if inc < 0 {
        x - ((x >> shift) << shift) + 1
    } else {
        return u64::MAX;
    };
    // ceil by hand: baseline x86-64 has no rounding instruction, and libm's ceil is a call.
    let c = distance as f64 * inv.abs() - 1e-6;
    let whole = c as u64;
    (whole + u64::from((whole as f64) < c)).max(1)
}

/// The empty-space map of a padded volume: block `b` is empty when every voxel a sample based
/// in it can read (the block grown by one voxel on its high sides) is 0.
fn empty_blocks(padded: &[f32], dims: [usize; 3]) -> (Vec<bool>, [usize; 3]) {
    let block_dims = dims.map(|d| d.div_ceil(BLOCK));
    let [bx, by, bz] = block_dims;
    let mut nonzero = vec![false; bx * by * bz];
    let [px, py, pz] = dims;
    for k in 0..pz {
        for j in 0..py {
            let row = &padded[(k * py + j) * px..][..px];
            for (i, &v) in row.iter().enumerate() {
                if v != 0.0 {
                    // A non-zero voxel is read by samples based in its own block and, as the
                    // "+1" corner, by those based in the blocks just below it on each axis.
                    // Only a voxel on a block's low face is read from the block below too.
                    let low = |c: usize| if c & (BLOCK - 1) == 0 && c > 0 { 2 } else { 1 };
                    for dk in 0..low(k) {
                        for dj in 0..low(j) {
                            for di in 0..low(i) {
                                let b = ((i - di) >> BLOCK_SHIFT)
                                    + bx * (((j - dj) >> BLOCK_SHIFT)
                                        + by * ((k - dk) >> BLOCK_SHIFT));
                                nonzero[b] = true;
                            }
                        }
                    }
                }
            }
        }
    }
    (nonzero.into_iter().map(|n| !n).collect(), block_dims)
}

/// The index-space box outside which trilinear samples of `volume` are 0 (see
/// [`RayMarcher`]); an empty volume gets an empty box.
fn content_box(volume: &Volume<f32>) -> (Vector3<f64>, Vector3<f64>) {
    let Some((lo, hi)) = super::nonzero_bounds(volume) else {
        return (Vector3::zeros(), Vector3::zeros());
    };
    let dims = volume.grid.dims;
    let grow = |a: usize| {
        (
            (lo[a] as f64 - 1.0).max(-0.5),
            (hi[a] as f64 + 1.0).min(dims[a] as f64 - 0.5),
        )
    };
    let (x, y, z) = (grow(0), grow(1), grow(2));
    (Vector3::new(x.0, y.0, z.0), Vector3::new(x.1, y.1, z.1))
}

impl Renderer for RayMarcher {
    fn grid(&self) -> &Grid3 {
        &self.grid
    }

    fn trace(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> f32 {
        self.march(source, d, d_len_mm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CArm, Pose};
    use crate::render::{render, render_batch, DrrValue};
    use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Vector3};

    const MU: f32 = 0.02;

    /// A ball of radius `r` mm, partial-volume edges, in a grid of 1 mm voxels.
    fn ball(n: usize, r: f64) -> Volume<f32> {
        let g = Grid3::centred([n; 3], Vector3::repeat(1.0)).unwrap();
        let mut data = vec![0.0; g.len()];
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let p = g.point_from_index(&Vector3::new(i as f64, j as f64, k as f64));
                    let w = (0.5 - (p.coords.norm() - r)).clamp(0.0, 1.0);
                    data[g.linear_index(i, j, k)] = MU * w as f32;
                }
            }
        }
        Volume::new(g, data).unwrap()
    }

    fn uniform_box(dims: [usize; 3], direction: Matrix3<f64>) -> Volume<f32> {
        let mut g = Grid3::centred(dims, Vector3::repeat(1.0)).unwrap();
        g.direction = direction;
        g.origin_mm = -(direction
            * Vector3::new(
                (dims[0] - 1) as f64 * 0.5,
                (dims[1] - 1) as f64 * 0.5,
                (dims[2] - 1) as f64 * 0.5,
            ));
        Volume::new(g.clone(), vec![MU; g.len()]).unwrap()
    }

    #[test]
    fn ball_chords_central_and_oblique_within_one_percent() {
        let r = 25.0;
        let vol = ball(64, r);
        let marcher = RayMarcher::new(&vol, None).unwrap();
        // Magnification 1020 / 850 = 1.2: pixel offset k (1 mm pixels) is k / 1.2 mm at the
        // isocentre; the ray passes the ball's centre at about that distance.
        // Straight (AP) and tilted views: the tilted one crosses the voxel grid diagonally.
        // Rays stay within 0.8 r of the centre: grazing rays within a voxel or two of the
        // surface see the voxelised surface itself and differ by a few percent.
        for (primary, secondary) in [(0.0, 0.0), (35.0, 20.0), (-60.0, -45.0)] {
            let cam = CArm::new(850.0, 1020.0, 81, 81, 1.0)
                .with_angles(primary, secondary)
                .camera()
                .unwrap();
            let drr = render(
                &marcher,
                &cam,
                &Isometry3::identity(),
                DrrValue::LineIntegral,
            );
            for (u, v) in [(40, 40), (55, 40), (40, 62), (52, 52), (25, 30), (60, 47)] {
                let (o, d) = cam.ray_through_pixel(u as f64, v as f64);
                let dist = (Point3::origin() - o).cross(&d).norm() / d.norm();
                assert!(dist < 0.8 * r, "test ray too close to the surface");
                let expected = MU as f64 * 2.0 * (r * r - dist * dist).sqrt();
                let got = drr.get(u, v) as f64;
                assert!(
                    (got - expected).abs() <= 0.01 * expected,
                    "view ({primary}, {secondary}) pixel ({u}, {v}): {got} vs {expected}"
                );
            }
        }
        let cam = CArm::new(850.0, 1020.0, 81, 81, 1.0).camera().unwrap();
        let drr = render(
            &marcher,
            &cam,
            &Isometry3::identity(),
            DrrValue::LineIntegral,
        );
        // A ray that misses the ball (but crosses the volume) gives 0; one outside the box too.
        assert!(drr.get(0, 0) < 1e-6);
        let wide = CArm::new(850.0, 1020.0, 400, 3, 1.0).camera().unwrap();
        let drr = render(
            &marcher,
            &wide,
            &Isometry3::identity(),
            DrrValue::LineIntegral,
        );
        assert_eq!(drr.get(0, 1), 0.0);
    }

    #[test]
    fn box_chords_are_exact_for_oblique_rays_poses_and_directions() {
        let vol = uniform_box([40, 30, 20], Matrix3::identity());
        let marcher = RayMarcher::new(&vol, Some(0.7)).unwrap();
        let cam = CArm::new(850.0, 1020.0, 41, 41, 0.5).camera().unwrap();
        let drr = render(
            &marcher,
            &cam,
            &Isometry3::identity(),
            DrrValue::LineIntegral,
        );
        for (u, v) in [(20, 20), (0, 0), (40, 13), (33, 40)] {
            // The ray crosses the two y faces (y = -15, 15) with x, z inside the box.
            let (_, d) = cam.ray_through_pixel(u as f64, v as f64);
            let expected = MU as f64 * 30.0 * d.norm() / d.y.abs();
            let got = drr.get(u, v) as f64;
            assert!(
                (got - expected).abs() < 1e-5 * expected,
                "{got} vs {expected}"
            );
        }
        // Rotated 30 degrees about z: the central ray crosses the 40 x 30 rectangle obliquely,
        // chord = min(40 / sin 30, 30 / cos 30) = 34.641 mm.
        let pose = Pose::new([0.0, 0.0, 0.0, 0.0, 0.0, 30.0], Point3::origin());
        let centre_px = |m: &RayMarcher, p: &Isometry3<f64>| {
            render(m, &cam, p, DrrValue::LineIntegral).get(20, 20) as f64
        };
        let got = centre_px(&marcher, &pose.world_from_ct());
        let expected = MU as f64 * 30.0 / 30f64.to_radians().cos();
        assert!(
            (got - expected).abs() < 1e-5 * expected,
            "{got} vs {expected}"
        );
        // The same box written with a rotated direction matrix renders like the rotated pose.
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians());
        let tilted =
            RayMarcher::new(&uniform_box([40, 30, 20], rot.into_inner()), Some(0.7)).unwrap();
        let a = render(
            &tilted,
            &cam,
            &Isometry3::identity(),
            DrrValue::LineIntegral,
        );
        let b = render(
            &marcher,
            &cam,
            &pose.world_from_ct(),
            DrrValue::LineIntegral,
        );
        let max_diff = a
            .data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(max_diff < 1e-4, "{max_diff}");
    }

    #[test]
    fn batch_matches_single_renders_and_intensity_is_beer_lambert() {
        let vol = ball(32, 12.0);
        let marcher = RayMarcher::new(&vol, None).unwrap();
        let cam = CArm::new(850.0, 1020.0, 24, 20, 2.0).camera().unwrap();
        let poses: Vec<Isometry3<f64>> = (0..5)
            .map(|i| {
                Pose::new(
                    [i as f64, 0.0, -(i as f64), 0.0, 3.0 * i as f64, 0.0],
                    Point3::origin(),
                )
                .world_from_ct()
            })
            .collect();
        let batch = render_batch(&marcher, &cam, &poses, DrrValue::LineIntegral);
        for (p, img) in poses.iter().zip(&batch) {
            assert_eq!(img, &render(&marcher, &cam, p, DrrValue::LineIntegral));
        }
        let intensity = render(
            &marcher,
            &cam,
            &poses[0],
            DrrValue::Intensity { i0: 1000.0 },
        );
        for (i, l) in intensity.data.iter().zip(&batch[0].data) {
            assert!((i - 1000.0 * (-l).exp()).abs() < 1e-3);
        }
    }

    #[test]
    fn empty_space_skipping_changes_no_pixel() {
        let v = crate::render::testing::thresholded_phantom(1);
        let fast = RayMarcher::new(&v, None).unwrap();
        assert!(fast.empty_fraction() > 0.2, "{}", fast.empty_fraction());
        let slow = fast.clone().without_empty_space_skipping();
        crate::render::testing::assert_same_drrs(&fast, &slow, &v, 1e-6);
    }

    #[test]
    fn samples_in_block_counts_to_the_block_face() {
        let one = 1i64 << 32;
        let count = |x: i64, inc: i64| samples_in_block(x, inc, 1.0 / inc as f64);
        // From 2.5 voxels by +0.5: 11 samples up to 7.5 (the margin may count one fewer).
        assert!((10..=11).contains(&count(5 * one / 2, one / 2)));
        assert!((5..=6).contains(&count(5 * one / 2, one)));
        // Downwards from 9.0 by 1: 9.0 and 8.0 are in block 1.
        assert!((1..=2).contains(&count(9 * one, -one)));
        assert_eq!(samples_in_block(9 * one, 0, 0.0), u64::MAX);
        // Against the definition, for awkward increments: the count never exceeds the samples
        // really in the block, and misses at most one.
        for (x, inc) in [
            (3 * one + 12345, 987_654_321),
            (one * 15 - 1, -(one / 3)),
            (7, one),
        ] {
            let mut exact = 0;
            let mut p = x;
            while (p >> 35) == (x >> 35) {
                exact += 1;
                p += inc;
            }
            let c = count(x, inc);
            assert!(c <= exact && c + 1 >= exact, "{x} {inc}: {c} vs {exact}");
        }
    }

    #[test]
    fn bad_volumes_and_steps_are_refused() {
        let mut vol = ball(8, 2.0);
        assert!(RayMarcher::new(&vol, Some(0.0)).is_err());
        vol.data[3] = f32::NAN;
        assert!(RayMarcher::new(&vol, None).is_err());
    }
}
