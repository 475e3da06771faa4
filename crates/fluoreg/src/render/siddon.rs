//! Exact radiological path: Siddon's algorithm in the incremental form of Jacobs et al.

use nalgebra::Vector3;

use super::empty_space::{block_distances, empty_reach, occupied_blocks, BLOCK, BLOCK_SHIFT};
use super::lanes::{walk_packet_on, InnerLoop, WalkPacket, WALK_LANES, WALK_UNITS};
use super::{ceil, floor, Renderer, ViewRays};
use crate::error::Result;
use crate::geometry::clip_to_box;
use crate::grid::Grid3;
use crate::volume::Volume;

/// The exact line integral of the piecewise-constant volume (each voxel a uniform cube):
/// `sum over voxels crossed of mu_voxel * length of the ray inside it`.
///
/// Siddon, "Fast calculation of the exact radiological path for a three-dimensional CT array",
/// Med. Phys. 12(2), 1985, in the incremental form of Jacobs, Sundermann, De Sutter,
/// Christiaens and Lemahieu, "A fast algorithm to calculate the exact radiological path
/// through a pixel or voxel space", J. Comput. Inf. Technol. 6(1), 1998: after clipping the ray
/// to the volume box (voxel faces at index +-0.5), it keeps for each axis the parameter of the
/// next face crossing and steps to the nearest one, so each voxel visit costs a comparison
/// and an addition. Rays are first clipped to the box of the non-zero voxels (exact: the rest
/// adds 0).
#[derive(Clone, Debug)]
pub struct Siddon {
    grid: Grid3,
    data: Vec<f32>,
    /// Face-coordinate box (index + 0.5) of the non-zero voxels: `[lo, hi + 1]`.
    content_lo: Vector3<f64>,
    content_hi: Vector3<f64>,
    /// Per block of `BLOCK^3` voxels: all zero, so the walk jumps over it.
    empty_blocks: Vec<bool>,
    /// Per block, the Chebyshev distance in blocks to the nearest non-empty one (see
    /// [`block_distances`]): the packet walk starts and ends each ray within a
    /// block of the content.
    block_distance: Vec<u8>,
    block_dims: [usize; 3],
    /// How rays are walked: 16 at a time with AVX-512 or AVX2 (far-empty ends trimmed, no
    /// skipping inside), or one at a time (the scalar walk, with skipping).
    path: InnerLoop,
}

/// A walk's state where it starts (see [`Siddon::walk_start`]).
struct WalkStart {
    /// The parameter the walk starts at.
    t: f64,
    index: [isize; 3],
    step: [isize; 3],
    t_next: [f64; 3],
    t_delta: [f64; 3],
    n: isize,
    left: [isize; 3],
}

impl Siddon {
    /// A Siddon renderer over `volume` (mu in 1/mm). Fails on non-finite voxels.
    pub fn new(volume: &Volume<f32>) -> Result<Self> {
        volume.check_finite()?;
        let (content_lo, content_hi) = match super::nonzero_bounds(volume) {
            None => (Vector3::zeros(), Vector3::zeros()),
            Some((lo, hi)) => (
                Vector3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64),
                Vector3::new(hi[0] as f64 + 1.0, hi[1] as f64 + 1.0, hi[2] as f64 + 1.0),
            ),
        };
        let block_dims = volume.grid.dims.map(|d| d.div_ceil(BLOCK));
        let empty: Vec<bool> = occupied_blocks(&volume.data, volume.grid.dims, 0.0, 0)
            .into_iter()
            .map(|n| !n)
            .collect();
        Ok(Self {
            grid: volume.grid.clone(),
            data: crate::limits::try_copy(&volume.data, "Siddon's volume")?,
            content_lo,
            content_hi,
            block_distance: block_distances(&empty, block_dims),
            empty_blocks: empty,
            block_dims,
            path: InnerLoop::Scalar,
        }
        .with_fastest_inner_loop())
    }

    fn with_fastest_inner_loop(mut self) -> Self {
        self.path = *self.paths().first().expect("the scalar walk");
        self
    }

    fn paths(&self) -> Vec<InnerLoop> {
        InnerLoop::walks_available(self.data.len())
    }

    /// The walks this CPU runs, fastest first: `avx512` (16 rays at a time in fixed point,
    /// x86-64 CPUs with AVX-512F), `avx2` (twice 8 rays) and `scalar` (one ray at a time in
    /// f64, with empty-space skipping; every CPU).
    pub fn inner_loops(&self) -> Vec<&'static str> {
        self.paths().into_iter().map(InnerLoop::name).collect()
    }

    /// The walk in use (the first of [`Self::inner_loops`] unless chosen).
    pub fn inner_loop(&self) -> &'static str {
        self.path.name()
    }

    /// The same renderer with the walk `name`, one of [`Self::inner_loops`] (else `None`);
    /// they agree to rounding.
    pub fn with_inner_loop(mut self, name: &str) -> Option<Self> {
        self.path = *self.paths().iter().find(|p| p.name() == name)?;
        Some(self)
    }

    /// Line integrals of up to [`WALK_LANES`] rays `(source, d, |d| in mm)` by the packet
    /// walk, into `out`.
    fn walk_lanes(&self, rays: &[(Vector3<f64>, Vector3<f64>, f64)], out: &mut [f32]) {
        if self.data.len() >= i32::MAX as usize {
            // Too many voxels for the packets' 32-bit indices: one ray at a time.
            for ((source, d, len), x) in rays.iter().zip(out.iter_mut()) {
                *x = self.walk(source, d, *len);
            }
            return;
        }
        let mut packet = WalkPacket::default();
        let mut mm_per_unit = [0.0; WALK_LANES];
        // Each ray clipped to the content box, then its far-empty ends dropped.
        let mut clipped = [None; WALK_LANES];
        for (l, (source, d, _)) in rays.iter().enumerate() {
            let s = source + Vector3::repeat(0.5);
            clipped[l] =
                clip_to_box(&s, d, &self.content_lo, &self.content_hi, 0.0, 1.0).map(|(t0, t1)| {
                    ClippedRay {
                        start: s,
                        direction: *d,
                        t0,
                        t1,
                    }
                });
        }
        let skipped = self.skip_far_blocks(&clipped);
        for (l, (ray, (t0, t1))) in clipped.iter().zip(skipped).enumerate() {
            let Some(ray) = ray else {
                continue;
            };
            if t0 >= t1 {
                continue;
            }
            let start = self.walk_start(&ray.start, &ray.direction, t0, t1);
            let per_unit = self.set_up_lane(&mut packet, l, &start, t1 - t0);
            mm_per_unit[l] = rays[l].2 * per_unit;
        }
        let sums = walk_packet_on(self.path, &self.data, &packet);
        for (l, x) in out.iter_mut().enumerate() {
            *x = (f64::from(sums[l]) * mm_per_unit[l]) as f32;
        }
    }

    /// Lane `l` of `packet` set to the walk `w` over a parameter span of `span` (its start to
    /// its end), in the packet's fixed point (see [`WalkPacket`]): `WALK_UNITS` units for the
    /// span, the end lowered to the first crossing that would leave the volume. Returns the
    /// ray parameter per unit.
    fn set_up_lane(&self, packet: &mut WalkPacket, l: usize, w: &WalkStart, span: f64) -> f64 {
        let dims = self.grid.dims;
        let stride = [1, dims[0], dims[0] * dims[1]].map(|s| s as i64);
        let scale = f64::from(WALK_UNITS) / span;
        // Rounded to the nearest unit within 0 ..= WALK_UNITS (+0.5, then truncated: the
        // value is >= 0), without libm's round; infinity (no crossing) becomes WALK_UNITS.
        let units = |x: f64| (x.clamp(0.0, f64::from(WALK_UNITS)) + 0.5) as i32;
        let t_start = w.t;
        let mut end = i64::from(WALK_UNITS);
        for (a, stride) in stride.iter().enumerate() {
            let next = units((w.t_next[a] - t_start) * scale);
            let delta = units(w.t_delta[a] * scale).max(1);
            packet.u_next[a][l] = next;
            packet.u_delta[a][l] = delta;
            packet.stride[a][l] = (w.step[a] as i64 * stride) as i32;
            end = end.min(i64::from(next) + w.left[a] as i64 * i64::from(delta));
        }
        packet.end[l] = end as i32;
        packet.n[l] = w.n as i32;
        span / f64::from(WALK_UNITS)
    }

    /// For each clipped ray, the part `(t0', t1')`
    /// left when its ends far from any content are dropped: from each end, the first
    /// parameter within a block of a non-empty block (the other end when there is none),
    /// jumping by the distance map (a block at distance `D` has only empty blocks within
    /// `D - 1` blocks of it on every axis). The rays' walks take a step each in turn: every
    /// step waits for a load from the map, and the walks are independent, so the processor
    /// overlaps them.
    fn skip_far_blocks(&self, rays: &[Option<ClippedRay>; WALK_LANES]) -> [(f64, f64); WALK_LANES] {
        let [bx, by, _] = self.block_dims;
        let dims = self.grid.dims;
        let mut ends = [(0.0, 0.0); WALK_LANES];
        // Per ray, the parameter per voxel moved on its fastest axis: a jump's length per
        // voxel of empty reach (a multiply per jump, not a division).
        let mut per_voxel = [0.0; WALK_LANES];
        for (l, ray) in rays.iter().enumerate() {
            if let Some(ray) = ray {
                ends[l] = (ray.t0, ray.t1);
                per_voxel[l] = 1.0 / ray.direction.abs().max();
            }
        }
        for direction in [1.0, -1.0] {
            let mut walking = rays.map(|r| r.is_some());
            while walking.contains(&true) {
                for (l, ray) in rays.iter().enumerate() {
                    let Some(ClippedRay {
                        start: s,
                        direction: d,
                        t0,
                        t1,
                    }) = ray
                    else {
                        continue;
                    };
                    if !walking[l] {
                        continue;
                    }
                    let (t, to) = if direction > 0.0 {
                        (&mut ends[l].0, *t1)
                    } else {
                        (&mut ends[l].1, *t0)
                    };
                    if (to - *t) * direction <= 0.0 {
                        *t = to;
                        walking[l] = false;
                        continue;
                    }
                    let block: [usize; 3] = std::array::from_fn(|a| {
                        ((s[a] + d[a] * *t).max(0.0) as usize).min(dims[a] - 1) >> BLOCK_SHIFT
                    });
                    let distance = self.block_distance[block[0] + bx * (block[1] + by * block[2])];
                    if distance <= 1 {
                        walking[l] = false;
                    } else {
                        *t += direction * empty_reach(distance) * per_voxel[l];
                    }
                }
            }
        }
        ends
    }

    /// Voxel visits per DRR (face crossings plus one per ray, within the content box):
    /// the nominal work of one DRR, for benchmarks' visits-per-second figures.
    pub fn visit_count(
        &self,
        camera: &crate::geometry::Camera,
        world_from_ct: &nalgebra::Isometry3<f64>,
    ) -> u64 {
        let rays = ViewRays::new(camera, world_from_ct, &self.grid);
        let s = rays.source + Vector3::repeat(0.5);
        let mut visits = 0u64;
        for v in 0..camera.height() {
            for u in 0..camera.width() {
                let (d, _) = rays.direction(u as f64, v as f64);
                if let Some((t0, t1)) =
                    clip_to_box(&s, &d, &self.content_lo, &self.content_hi, 0.0, 1.0)
                {
                    let crossings: f64 = (0..3)
                        .map(|a| ((s[a] + d[a] * t1).floor() - (s[a] + d[a] * t0).floor()).abs())
                        .sum();
                    visits += crossings as u64 + 1;
                }
            }
        }
        visits
    }

    /// The same renderer without empty-space skipping (every voxel on a ray visited), to
    /// measure what the skipping gains; the results agree to rounding.
    pub fn without_empty_space_skipping(mut self) -> Self {
        self.empty_blocks.iter_mut().for_each(|e| *e = false);
        self.block_distance.iter_mut().for_each(|e| *e = 0);
        self
    }

    fn block_of(&self, index: &[isize; 3]) -> usize {
        let [bx, by, _] = self.block_dims;
        (index[0] as usize >> BLOCK_SHIFT)
            + bx * ((index[1] as usize >> BLOCK_SHIFT) + by * (index[2] as usize >> BLOCK_SHIFT))
    }

    /// Bytes held: the volume and the empty-space map.
    pub fn bytes_held(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>() + self.empty_blocks.len()
    }

    /// Where a walk starting at `t` (the entry, or where the ray leaves an empty block) is:
    /// the voxel the ray is in just after `t`, and per axis the next crossing, the crossing
    /// step, the voxel step and the voxels left.
    fn walk_start(&self, s: &Vector3<f64>, d: &Vector3<f64>, t: f64, t1: f64) -> WalkStart {
        let dims = self.grid.dims;
        let stride = [1isize, dims[0] as isize, (dims[0] * dims[1]) as isize];
        let mut index = [0isize; 3];
        let mut step = [0isize; 3];
        let mut t_next = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        // The voxel the ray is in just after `t`: evaluated between `t` and the first
        // face crossing, so that a ray starting on a face starts in the right voxel; the
        // next crossings are then derived from that voxel, so that rounding at a face can
        // only cost a zero-length visit, never put the walk a voxel off.
        let mut first = t1;
        // One division per axis instead of three: 1 / d (infinite where a component is 0,
        // and then never used).
        let inv = d.map(|x| 1.0 / x);
        for a in 0..3 {
            let p = s[a] + d[a] * t;
            if d[a] > 0.0 {
                first = first.min((floor(p) + 1.0 - s[a]) * inv[a]);
            } else if d[a] < 0.0 {
                first = first.min((ceil(p) - 1.0 - s[a]) * inv[a]);
            }
        }
        let mid = 0.5 * (t + first);
        for a in 0..3 {
            index[a] = (floor(s[a] + d[a] * mid) as isize).clamp(0, dims[a] as isize - 1);
            if d[a] > 0.0 {
                step[a] = 1;
                t_delta[a] = inv[a];
                t_next[a] = ((index[a] + 1) as f64 - s[a]) * inv[a];
            } else if d[a] < 0.0 {
                step[a] = -1;
                t_delta[a] = -inv[a];
                t_next[a] = (index[a] as f64 - s[a]) * inv[a];
            }
        }
        // The linear index and the voxels left along each axis step incrementally, so a
        // visit is a comparison, an addition and a load.
        let n = index[0] * stride[0] + index[1] * stride[1] + index[2] * stride[2];
        let mut left = [0isize; 3];
        for a in 0..3 {
            left[a] = if step[a] > 0 {
                dims[a] as isize - 1 - index[a]
            } else {
                index[a]
            };
        }
        WalkStart {
            t,
            index,
            step,
            t_next,
            t_delta,
            n,
            left,
        }
    }

    /// The exact line integral along `source + t d`, `t` in `[0, 1]`; `d_len_mm = |d|` in mm.
    #[allow(
        clippy::too_many_lines,
        reason = "the scalar Siddon kernel: one walk whose state stays in registers (ARCHITECTURE.md)"
    )]
    fn walk(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> f32 {
        // Face coordinates: voxel i spans [i, i + 1].
        let s = source + Vector3::repeat(0.5);
        let Some((t0, t1)) = clip_to_box(&s, d, &self.content_lo, &self.content_hi, 0.0, 1.0)
        else {
            return 0.0;
        };
        let dims = self.grid.dims;
        let stride = [1isize, dims[0] as isize, (dims[0] * dims[1]) as isize];
        let mut sum = 0.0f64;
        let mut t = t0;
        // The empty block the last jump left, if any: rounding can put the restart back in
        // it, and it must then be walked (its zeros add nothing) rather than jumped again.
        let mut left_block = usize::MAX;
        // Each pass starts the walk at `t` (the entry, or where the ray leaves an empty
        // block) and walks voxel by voxel until the exit or the next empty block.
        'walk: while t < t1 {
            let WalkStart {
                index,
                step,
                t_next,
                t_delta,
                mut n,
                left,
                ..
            } = self.walk_start(&s, d, t, t1);
            // The hot loop keeps every per-axis quantity in its own variable (registers, not
            // an indexed array on the stack).
            let [mut tx, mut ty, mut tz] = t_next;
            let [dtx, dty, dtz] = t_delta;
            let [mut lx, mut ly, mut lz] = left;
            let [mut ix, mut iy, mut iz] = index;
            let (sx, sy, sz) = (step[0], step[1], step[2]);
            let (nsx, nsy, nsz) = (sx * stride[0], sy * stride[1], sz * stride[2]);
            let mask = BLOCK as isize - 1;
            let mut check_block = true;
            loop {
                if check_block {
                    let block = self.block_of(&[ix, iy, iz]);
                    if block != left_block && self.empty_blocks[block] {
                        // Jump to where the ray leaves this block of zeros: per axis, the
                        // next crossing plus the faces left to the block's far face.
                        let faces = |i: isize, s: isize| {
                            (if s > 0 { mask - (i & mask) } else { i & mask }) as f64
                        };
                        let mut exit = t1;
                        if sx != 0 {
                            exit = exit.min(tx + dtx * faces(ix, sx));
                        }
                        if sy != 0 {
                            exit = exit.min(ty + dty * faces(iy, sy));
                        }
                        if sz != 0 {
                            exit = exit.min(tz + dtz * faces(iz, sz));
                        }
                        t = exit;
                        left_block = block;
                        continue 'walk;
                    }
                }
                // The nearest face crossing (ties: x, then y, then z), or the exit.
                let value = self.data[n as usize] as f64;
                if tx <= ty && tx <= tz {
                    if tx >= t1 || lx == 0 {
                        sum += value * (t1.min(tx) - t);
                        break 'walk;
                    }
                    sum += value * (tx - t);
                    t = tx;
                    lx -= 1;
                    ix += sx;
                    n += nsx;
                    tx += dtx;
                    check_block = ix & mask == if sx > 0 { 0 } else { mask };
                } else if ty <= tz {
                    if ty >= t1 || ly == 0 {
                        sum += value * (t1.min(ty) - t);
                        break 'walk;
                    }
                    sum += value * (ty - t);
                    t = ty;
                    ly -= 1;
                    iy += sy;
                    n += nsy;
                    ty += dty;
                    check_block = iy & mask == if sy > 0 { 0 } else { mask };
                } else {
                    if tz >= t1 || lz == 0 {
                        sum += value * (t1.min(tz) - t);
                        break 'walk;
                    }
                    sum += value * (tz - t);
                    t = tz;
                    lz -= 1;
                    iz += sz;
                    n += nsz;
                    tz += dtz;
                    check_block = iz & mask == if sz > 0 { 0 } else { mask };
                }
            }
        }
        (sum * d_len_mm) as f32
    }
}

impl Renderer for Siddon {
    fn grid(&self) -> &Grid3 {
        &self.grid
    }

    fn trace(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> f32 {
        self.walk(source, d, d_len_mm)
    }

    fn render_pixels(&self, rays: &ViewRays, pixels: &[(usize, usize)], out: &mut [f32]) {
        self.walk_pixels(rays, |k| pixels[k], out);
    }

    fn render_span(&self, rays: &ViewRays, v: usize, u0: usize, out: &mut [f32]) {
        self.walk_pixels(rays, |k| (u0 + k, v), out);
    }
}

impl Siddon {
    /// Line integrals of the pixels `pixel(0) .. pixel(out.len() - 1)` of a view into `out`,
    /// by the walk in use.
    fn walk_pixels(
        &self,
        rays: &ViewRays,
        pixel: impl Fn(usize) -> (usize, usize),
        out: &mut [f32],
    ) {
        let ray = |k: usize| {
            let (u, v) = pixel(k);
            let (d, len) = rays.direction(u as f64, v as f64);
            (rays.source, d, len)
        };
        if self.path == InnerLoop::Scalar {
            for (k, px) in out.iter_mut().enumerate() {
                let (source, d, len) = ray(k);
                *px = self.walk(&source, &d, len);
            }
            return;
        }
        for (c, out) in out.chunks_mut(WALK_LANES).enumerate() {
            let lanes: [_; WALK_LANES] = std::array::from_fn(|l| {
                ray((c * WALK_LANES + l).min(c * WALK_LANES + out.len() - 1))
            });
            self.walk_lanes(&lanes[..out.len()], out);
        }
    }
}

/// A ray clipped to the content box: its points `start + t direction` (face coordinates) for
/// `t` in `t0 .. t1`.
#[derive(Clone, Copy, Debug)]
struct ClippedRay {
    start: Vector3<f64>,
    direction: Vector3<f64>,
    t0: f64,
    t1: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CArm, Pose};
    use crate::phantom::{head_phantom, PhantomOptions};
    use crate::render::{render, DrrValue, RayMarcher};
    use nalgebra::{Isometry3, Point3};

    #[test]
    fn a_uniform_box_gives_mu_times_the_exact_chord() {
        let g = Grid3::centred([40, 30, 20], Vector3::repeat(1.0)).unwrap();
        let vol = Volume::new(g.clone(), vec![0.02; g.len()]).unwrap();
        let siddon = Siddon::new(&vol).unwrap();
        let cam = CArm::reference(41, 41, 0.5).camera().unwrap();
        let drr = render(
            &siddon,
            &cam,
            &Isometry3::identity(),
            DrrValue::LineIntegral,
        );
        for (u, v) in [(20, 20), (0, 0), (40, 13), (33, 40)] {
            let (_, d) = cam.ray_through_pixel(u as f64, v as f64);
            let expected = 0.02 * 30.0 * d.norm() / d.y.abs();
            assert!((drr.get(u, v) as f64 - expected).abs() < 1e-5 * expected);
        }
        // Rotated 30 degrees about z: the central chord is 30 / cos 30 mm.
        let pose = Pose::new([0.0, 0.0, 0.0, 0.0, 0.0, 30.0], Point3::origin());
        let c = render(&siddon, &cam, &pose.world_from_ct(), DrrValue::LineIntegral).get(20, 20);
        let expected = 0.02 * 30.0 / 30f64.to_radians().cos();
        assert!(
            (c as f64 - expected).abs() < 1e-5 * expected,
            "{c} vs {expected}"
        );
        // Outside the volume: 0.
        let wide = CArm::reference(400, 3, 1.0).camera().unwrap();
        assert_eq!(
            render(
                &siddon,
                &wide,
                &Isometry3::identity(),
                DrrValue::LineIntegral
            )
            .get(0, 1),
            0.0
        );
    }

    /// The exact path through a single voxel, by hand: a ray along x through voxel (1, 1, 1)
    /// of a 3^3 grid with 2 mm voxels crosses it for 2 mm, and the empty voxels add nothing.
    #[test]
    fn one_voxel_by_hand() {
        let g = Grid3::centred([3, 3, 3], Vector3::repeat(2.0)).unwrap();
        let mut data = vec![0.0f32; 27];
        data[g.linear_index(1, 1, 1)] = 0.5;
        let s = Siddon::new(&Volume::new(g, data).unwrap()).unwrap();
        // Index space: source at (-10, 1, 1), direction (20, 0, 0) = 40 mm per unit t.
        let v = s.walk(
            &Vector3::new(-10.0, 1.0, 1.0),
            &Vector3::new(20.0, 0.0, 0.0),
            40.0,
        );
        assert!((v - 1.0).abs() < 1e-6, "{v}");
        // Diagonal in the xy plane through the centre: sqrt(2) voxel widths = 2 sqrt(2) mm.
        let v = s.walk(
            &Vector3::new(-1.5, -1.5, 1.0),
            &Vector3::new(5.0, 5.0, 0.0),
            5.0 * 2f64.sqrt() * 2.0,
        );
        assert!((v as f64 - 0.5 * 2.0 * 2f64.sqrt()).abs() < 1e-5, "{v}");
    }

    /// Trilinear marching and the exact path model the volume differently (interpolated
    /// against piecewise constant), so on a phantom with sharp, barely resolved structures they
    /// differ by an amount that shrinks with the voxel size. Halving it must halve the
    /// difference (first-order convergence); at the phantom's default 1.5 mm they agree to
    /// 1 %. (On the real chest CT: `fluoreg-io`'s real-data test.)
    #[test]
    fn empty_space_skipping_changes_no_pixel_even_on_axis_aligned_rays() {
        let v = crate::render::testing::thresholded_phantom(2);
        let fast = Siddon::new(&v).unwrap();
        assert!(fast.empty_blocks.iter().filter(|&&e| e).count() * 5 > fast.empty_blocks.len());
        let slow = fast.clone().without_empty_space_skipping();
        crate::render::testing::assert_same_drrs(&fast, &slow, &v, 1e-5);
    }

    #[test]
    fn agrees_with_trilinear_marching_and_converges_with_resolution() {
        let difference = |dims: usize, voxel_mm: f64| {
            let vol = head_phantom(&PhantomOptions {
                seed: 1,
                dims: [dims; 3],
                voxel_mm,
            })
            .unwrap();
            let cam = CArm::reference(64, 64, 4.0)
                .with_angles(30.0, 10.0)
                .camera()
                .unwrap();
            let pose = Pose::new([3.0, -2.0, 1.0, 4.0, -3.0, 5.0], vol.grid.centre_in_ct())
                .world_from_ct();
            let a = render(
                &Siddon::new(&vol).unwrap(),
                &cam,
                &pose,
                DrrValue::LineIntegral,
            );
            let b = render(
                &RayMarcher::new(&vol, None).unwrap(),
                &cam,
                &pose,
                DrrValue::LineIntegral,
            );
            let num: f64 = a
                .data
                .iter()
                .zip(&b.data)
                .map(|(x, y)| ((x - y) as f64).powi(2))
                .sum();
            let den: f64 = a.data.iter().map(|x| (*x as f64).powi(2)).sum();
            (num / den).sqrt()
        };
        let (coarse, fine) = (difference(64, 3.0), difference(128, 1.5));
        assert!(fine < 0.01, "relative RMS at 1.5 mm: {fine}");
        let ratio = coarse / fine;
        assert!(
            (1.5..3.0).contains(&ratio),
            "{coarse} / {fine} = {ratio}: not first order"
        );
    }
}
#[cfg(test)]
mod random_ray_tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The line integral by brute force: the nearest voxel's value at 20,000 midpoints.
    fn brute_force(v: &Volume<f32>, s: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        let n = 20_000;
        let dims = v.grid.dims;
        let mut sum = 0.0;
        for k in 0..n {
            let p = s + d * ((k as f64 + 0.5) / n as f64);
            let idx: Vec<f64> = (0..3).map(|a| (p[a] + 0.5).floor()).collect();
            if (0..3).all(|a| idx[a] >= 0.0 && idx[a] < dims[a] as f64) {
                sum +=
                    v.data[v
                        .grid
                        .linear_index(idx[0] as usize, idx[1] as usize, idx[2] as usize)]
                        as f64;
            }
        }
        sum / n as f64
    }

    #[test]
    fn random_rays_match_brute_force_with_and_without_skipping() {
        // Sparse random voxels (most 8^3 blocks empty) and rays from anywhere to anywhere,
        // many starting on faces of the volume box: the walk must match a brute-force
        // integral, and skipping must change nothing.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let g = Grid3::centred([20, 19, 18], Vector3::repeat(1.0)).unwrap();
        let data: Vec<f32> = (0..g.len())
            .map(|_| if rng.gen_bool(0.003) { 1.0 } else { 0.0 })
            .collect();
        let v = Volume::new(g, data).unwrap();
        let fast = Siddon::new(&v).unwrap();
        let slow = fast.clone().without_empty_space_skipping();
        for k in 0..3000 {
            let mut s = Vector3::new(
                rng.gen_range(-30.0..50.0),
                rng.gen_range(-30.0..50.0),
                rng.gen_range(-30.0..50.0),
            );
            if k % 3 == 0 {
                s.x = -0.5; // on the box face
            }
            let d = Vector3::new(
                rng.gen_range(-80.0..80.0),
                rng.gen_range(-80.0..80.0),
                rng.gen_range(-80.0..80.0),
            );
            let (a, b) = (fast.walk(&s, &d, 1.0), slow.walk(&s, &d, 1.0));
            assert!((a - b).abs() <= 1e-6, "ray {k}: skipping {a}, without {b}");
            if k < 300 {
                let reference = brute_force(&v, &s, &d);
                // 20,000 samples resolve a voxel chord to about 1 / 20,000 of the ray.
                assert!(
                    (a as f64 - reference).abs() < 3e-4,
                    "ray {k}: {a} vs {reference}"
                );
            }
        }
    }

    /// Rays through voxel edges and corners (crossings on two or three axes at the same
    /// parameter, which the packet walks step at once and the f64 walk one axis at a time)
    /// and rays along an axis or in a face plane: every packet walk gives the f64 walk's
    /// integrals.
    #[test]
    fn packet_walks_cross_edges_and_corners_like_the_scalar_walk() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let g = Grid3::centred([12, 11, 10], Vector3::repeat(1.0)).unwrap();
        let data: Vec<f32> = (0..g.len()).map(|_| rng.gen_range(0.1..1.0)).collect();
        let v = Volume::new(g, data).unwrap();
        let reference = Siddon::new(&v).unwrap().with_inner_loop("scalar").unwrap();
        // Index space; a voxel's faces are at whole numbers + 0.5.
        let rays = [
            // Through the xy corners of a column of voxels (x and y crossings tie).
            (
                Vector3::new(-10.5, -10.5, 3.2),
                Vector3::new(30.0, 30.0, 0.0),
            ),
            // Through 3D corners (all three tie).
            (
                Vector3::new(-10.5, -10.5, -10.5),
                Vector3::new(30.0, 30.0, 30.0),
            ),
            // Backwards through corners.
            (
                Vector3::new(20.5, 20.5, 4.0),
                Vector3::new(-30.0, -30.0, 0.0),
            ),
            // Along x through voxel centres, and along x in the y = -0.5 face plane.
            (Vector3::new(-20.0, 5.0, 4.0), Vector3::new(40.0, 0.0, 0.0)),
            (Vector3::new(-20.0, -0.5, 4.0), Vector3::new(40.0, 0.0, 0.0)),
            // Along z on a voxel edge (x and y both on faces).
            (Vector3::new(2.5, 3.5, -20.0), Vector3::new(0.0, 0.0, 40.0)),
        ];
        let rays: Vec<_> = rays.iter().map(|&(s, d)| (s, d, d.norm())).collect();
        for name in reference.inner_loops() {
            let packed = reference.clone().with_inner_loop(name).unwrap();
            let mut out = vec![0.0f32; rays.len()];
            packed.walk_lanes(&rays, &mut out);
            for (k, ((s, d, len), got)) in rays.iter().zip(&out).enumerate() {
                let expected = reference.walk(s, d, *len);
                assert!(expected > 0.5, "ray {k} misses the volume: {expected}");
                assert!(
                    (got - expected).abs() <= 1e-5 * expected,
                    "{name}, ray {k}: {got} vs {expected}"
                );
            }
        }
    }

    /// Every walk this CPU runs, 16 rays at a time, gives the f64 scalar walk's integrals
    /// (with its empty-space skipping) to rounding, and the scalar packet walk's to the bit,
    /// on rays from anywhere to anywhere.
    #[test]
    fn packet_walks_match_the_scalar_walk() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let g = Grid3::centred([23, 17, 19], Vector3::repeat(1.0)).unwrap();
        let data: Vec<f32> = (0..g.len())
            .map(|_| {
                if rng.gen_bool(0.2) {
                    rng.gen_range(0.0..1.0)
                } else {
                    0.0
                }
            })
            .collect();
        let v = Volume::new(g, data).unwrap();
        let reference = Siddon::new(&v).unwrap().with_inner_loop("scalar").unwrap();
        let loops = reference.inner_loops();
        for name in loops {
            let packed = reference.clone().with_inner_loop(name).unwrap();
            for k in 0..200 {
                let rays: Vec<_> = (0..1 + k % 8)
                    .map(|l| {
                        let mut s = Vector3::new(
                            rng.gen_range(-30.0..50.0),
                            rng.gen_range(-30.0..50.0),
                            rng.gen_range(-30.0..50.0),
                        );
                        if l % 3 == 0 {
                            s.y = -0.5; // on the box face
                        }
                        let d = Vector3::new(
                            rng.gen_range(-80.0..80.0),
                            rng.gen_range(-80.0..80.0),
                            if l == 1 {
                                0.0
                            } else {
                                rng.gen_range(-80.0..80.0)
                            },
                        );
                        (s, d, 1.0)
                    })
                    .collect();
                let mut out = vec![0.0f32; rays.len()];
                packed.walk_lanes(&rays, &mut out);
                let mut scalar_packet = vec![0.0f32; rays.len()];
                reference.walk_lanes(&rays, &mut scalar_packet);
                for (((s, d, len), got), same) in rays.iter().zip(&out).zip(&scalar_packet) {
                    let expected = reference.walk(s, d, *len);
                    assert!(
                        (got - expected).abs() <= 1e-5 * expected.abs().max(1.0),
                        "{name}, packet {k}: {got} vs {expected}"
                    );
                    // The same integer walk and f32 sums on every path: the same bits.
                    assert_eq!(got.to_bits(), same.to_bits(), "{name}, packet {k}");
                }
            }
        }
    }
}
