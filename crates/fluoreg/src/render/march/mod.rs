//! Trilinear ray marching: one sample per slab of voxels along each ray (Joseph's scheme).

use nalgebra::Vector3;

use super::empty_space::{block_distances, empty_reach, occupied_blocks, BLOCK, BLOCK_SHIFT};
use super::lanes::{
    fixed_at, sum_packets_on, to_fixed, trilinear_sample, Fixed, InnerLoop, Packet, Voxels, LANES,
    MAX_GROUP,
};
use super::{ceil, floor, Renderer, ViewRays};
use crate::error::{Error, Result};
use crate::geometry::clip_to_box;
use crate::grid::Grid3;
use crate::volume::Volume;

mod copies;
#[cfg(test)]
use copies::{pair_copy, pair_planes};

/// Renders by sampling mu with trilinear interpolation where each ray crosses the planes of
/// voxel centres across the axis it moves fastest along (Joseph, "An improved algorithm for
/// reprojecting rays through pixel images", IEEE TMI 1982).
///
/// For a ray `source + t d`, the axis `a` with the largest `|d_a|` (index space) cuts the
/// volume box `[-0.5, n - 0.5]` into slabs `slab_voxels` voxels thick, tiled from its face
/// (slab `c` is `[-0.5 + c s, -0.5 + (c + 1) s]` for `s = slab_voxels`; slabs of one voxel
/// are centred on the planes of voxel centres, slabs of two on the midway planes between
/// voxels `2 c` and `2 c + 1`). The ray's integral is the midpoint rule over the slabs:
/// `sum_c mu(p_c) * len_c`, `p_c` where the ray meets plane `c`, `len_c` the ray's length in
/// slab `c` within the box (the same for every slab, `slab_voxels * |d| / |d_a|` mm, but
/// at the ray's two ends). With the default one-voxel slabs every sample lies on a plane of
/// voxel centres, where trilinear interpolation is bilinear: half the voxel reads. With
/// two-voxel slabs a sample lies midway between its slab's two planes, where trilinear
/// interpolation is the mean of the two planes' bilinear ones (no plane is skipped), and it
/// is read as one bilinear sample of a copy of the volume with each slab's planes averaged
/// (one copy per slab axis, made on first use: 1 more byte per voxel each; see
/// `RayMarcher::trace_packets_paired`): half the samples of one-voxel slabs at the cost of
/// one each.
/// The samples are fixed to the volume, so they move smoothly as the pose moves (equal steps
/// along each ray would add or drop a sample, and shift all of them, as its length changes).
/// Values between the outermost voxel centres and the box face take the edge voxel's value
/// (edge replication), so a uniform volume integrates exactly to `mu * L`.
///
/// The volume is held as 16-bit values with a scale (`mu = scale * (q - q_zero)`, `q_zero`
/// the value of mu = 0; 0 unless the volume has negative values): half the memory, and half
/// the memory traffic, of f32. The rounding is at most half a step of `(max - min(0, min))
/// / 65535` per voxel (a relative error below 1e-5 of the largest mu).
///
/// Rays are traced 16 at a time (16-lane AVX-512 or 8-lane AVX2 gathers where the CPU has
/// them, chosen at run time; a scalar loop elsewhere, see [`RayMarcher::inner_loops`]), the
/// packets of up to 8 rows of a tile together, taking turns (their rays share cache lines);
/// sample `s` of a ray lies at `start + s * inc` in 32.32 fixed point, the same on every
/// path; packets whose rays share the slabs' axis skip the corners across it (those of a
/// lateral view, whose slabs cut `i`, in a copy of the volume with `i` and `j` swapped, made
/// on first use: 2 more bytes per voxel).
/// Two exact shortcuts: rays are first clipped to the box around the non-zero voxels (air
/// outside it adds nothing), then each ray's leading and trailing samples in empty 8^3
/// blocks more than a block away from the content are dropped (they read only zeros).
#[derive(Clone, Debug)]
pub struct RayMarcher {
    grid: Grid3,
    /// The quantised volume with one replicated voxel on every side: no bounds logic in the
    /// inner loop.
    padded: Vec<u16>,
    padded_dims: [usize; 3],
    /// mu per unit of `padded`.
    scale: f64,
    /// The value of `padded` that stands for mu = 0.
    q_zero: u16,
    /// The box (index space) outside which every sample is 0: the non-zero voxels' bounding
    /// box grown by one voxel (the reach of trilinear interpolation), within the volume box.
    content_lo: Vector3<f64>,
    content_hi: Vector3<f64>,
    /// The slab thickness per axis, voxels (the step fraction on every axis).
    plane_step: [f64; 3],
    /// Per block of `BLOCK^3` padded voxels, the Chebyshev distance in blocks to the nearest
    /// block that is not empty (at most `MAX_BLOCK_DISTANCE`); 0 for a non-empty block. In an
    /// empty block every sample whose base voxel lies there reads only zeros (the block and
    /// its one-voxel reach are all 0), so it can be skipped, and so can every sample within
    /// `(distance - 1) * BLOCK` voxels of it on every axis.
    block_distance: Vec<u8>,
    block_dims: [usize; 3],
    /// The inner loop (SIMD or scalar) that traces the packets.
    path: InnerLoop,
    /// `padded` with its first two axes swapped (`j` fastest), made the first time a SIMD
    /// loop traces a packet whose slabs cut the `i` axis (a lateral view): see
    /// [`Self::trace_lanes`].
    swapped: std::sync::OnceLock<Vec<u16>>,
    /// With two-voxel slabs, per slab axis, the volume with each slab's two planes averaged
    /// into one ([`copies::pair_copy`]), made on first use; empty when it could not be made.
    paired: [std::sync::OnceLock<Vec<u16>>; 3],
}

/// The default slab thickness, voxels: one, so that every sample lies on a plane of voxel
/// centres (bilinear interpolation there, half the reads of a trilinear sample). The step
/// study of BENCHMARKS.md ("One sample per voxel slab") found the chest CT's DRR as close to
/// plastimatch's exact one at one voxel as at a quarter (6.35e-3 relative RMS). Two-voxel
/// slabs, since they are sampled midway between their planes from a copy of the volume with
/// the planes averaged ("Two-voxel slabs from pair copies"), are as close on that AP view
/// (6.35e-3) and 1.5 x faster, but on a ball's chords seen obliquely they are off by up to
/// 1.4 % against 0.04 % (the two planes are read where the ray crosses their midway plane,
/// not where it crosses each), so they stay a choice, not the default.
pub const DEFAULT_SLAB_VOXELS: f64 = 1.0;

/// The largest 16-bit value.
const Q_MAX: f64 = 65535.0;

/// One ray set up for a packet: its samples are `start + s * inc` for `s` in `begin..end`
/// (padded index space), each adding `mu * weight`, except the samples of slabs cut by the
/// volume box (`partial`: sample, fraction of the slab crossed; `u32::MAX` for none), which
/// add `mu * weight * fraction`.
#[derive(Clone, Copy, Debug)]
struct Lane {
    start: [Fixed; 3],
    inc: [Fixed; 3],
    begin: u32,
    end: u32,
    weight: f64,
    partial: [(u32, f64); 2],
    /// The axis the slabs cut.
    axis: usize,
    /// Samples per voxel moved on the axis the ray moves fastest along: how many samples a
    /// jump of the empty-space walk may skip per voxel of empty reach.
    samples_per_voxel: f64,
}

impl Default for Lane {
    fn default() -> Self {
        Self {
            start: [0; 3],
            inc: [0; 3],
            begin: 0,
            end: 0,
            weight: 0.0,
            partial: [(u32::MAX, 0.0); 2],
            axis: 0,
            samples_per_voxel: 0.0,
        }
    }
}

/// The slabs a ray crosses: slab `c` (for `c` in `first..=last`, whole numbers) is the part
/// of the volume whose coordinate on `axis` is within half a `spacing` of `sign * c *
/// spacing` plus `slab_centre_offset(spacing)`; `w0 .. w1` is the ray's clipped extent in slab numbers (`c` increases along the
/// ray).
#[derive(Clone, Copy, Debug)]
struct Slabs {
    axis: usize,
    sign: f64,
    spacing: f64,
    first: f64,
    last: f64,
    w0: f64,
    w1: f64,
}

impl RayMarcher {
    /// A marcher over `volume` (mu in 1/mm) whose slabs are `slab_voxels` voxels thick
    /// (by default [`DEFAULT_SLAB_VOXELS`], one voxel). Fails on non-finite voxels or a
    /// thickness that is not > 0.
    pub fn new(volume: &Volume<f32>, slab_voxels: Option<f64>) -> Result<Self> {
        volume.check_finite()?;
        let slab_voxels = slab_voxels.unwrap_or(DEFAULT_SLAB_VOXELS);
        if !(slab_voxels.is_finite() && slab_voxels > 0.0) {
            return Err(Error::invalid(
                "slab_voxels",
                "a finite slab thickness > 0 voxels",
                slab_voxels,
            ));
        }
        let (lo, hi) = volume
            .data
            .iter()
            .fold((0.0f32, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        let range = (hi as f64 - lo as f64).max(f64::MIN_POSITIVE);
        let scale = range / Q_MAX;
        let q_zero = (-(lo as f64) / scale).round().min(Q_MAX) as u16;
        // Rounded to nearest (+0.5, then truncated: the value is >= 0), without libm's round.
        let quantise = |v: f32| ((v as f64 / scale + q_zero as f64).clamp(0.0, Q_MAX) + 0.5) as u16;
        let [nx, ny, nz] = volume.grid.dims;
        let padded_dims = [nx + 2, ny + 2, nz + 2];
        let mut padded = Vec::new();
        crate::limits::reserve(
            &mut padded,
            padded_dims.iter().product(),
            "the marcher's volume",
        )?;
        for k in 0..nz + 2 {
            let kk = k.saturating_sub(1).min(nz - 1);
            for j in 0..ny + 2 {
                let jj = j.saturating_sub(1).min(ny - 1);
                let row = &volume.data[volume.grid.linear_index(0, jj, kk)..][..nx];
                padded.push(quantise(row[0]));
                padded.extend(row.iter().map(|&v| quantise(v)));
                padded.push(quantise(row[nx - 1]));
            }
        }
        let (content_lo, content_hi) = content_box(volume);
        let (empty, block_dims) = empty_blocks(&padded, padded_dims, q_zero);
        let block_distance = block_distances(&empty, block_dims);
        Ok(Self {
            grid: volume.grid.clone(),
            padded,
            padded_dims,
            scale,
            q_zero,
            content_lo,
            content_hi,
            plane_step: [slab_voxels; 3],
            block_distance,
            block_dims,
            path: InnerLoop::Scalar,
            swapped: std::sync::OnceLock::new(),
            paired: Default::default(),
        }
        .with_fastest_inner_loop())
    }

    fn with_fastest_inner_loop(mut self) -> Self {
        self.path = InnerLoop::detect(&self.voxels());
        self
    }

    /// The inner loops this CPU runs for this volume, fastest first: `avx512`, `avx2`
    /// (x86-64 CPUs that have them) and `scalar` (every CPU).
    pub fn inner_loops(&self) -> Vec<&'static str> {
        InnerLoop::available(&self.voxels())
            .into_iter()
            .map(InnerLoop::name)
            .collect()
    }

    /// The inner loop in use (the first of [`Self::inner_loops`] unless chosen).
    pub fn inner_loop(&self) -> &'static str {
        self.path.name()
    }

    /// The same marcher with the inner loop `name`, one of [`Self::inner_loops`] (else
    /// `None`), to compare them; they agree to float rounding.
    pub fn with_inner_loop(mut self, name: &str) -> Option<Self> {
        self.path = *InnerLoop::available(&self.voxels())
            .iter()
            .find(|p| p.name() == name)?;
        if self.path == InnerLoop::Scalar {
            // The scalar loop reads the volume as it is.
            self.swapped = std::sync::OnceLock::new();
        }
        Some(self)
    }

    /// The slab thickness, voxels of the axis the slabs cut.
    pub fn slab_voxels(&self) -> f64 {
        self.plane_step[0]
    }

    /// Bytes held: the padded 16-bit volume, its copy with the first two axes swapped once a
    /// lateral view has been traced by a SIMD loop, with two-voxel slabs the pair copies of
    /// the slab axes traced so far (half the volume each), and the empty-space map.
    pub fn bytes_held(&self) -> usize {
        let copies = std::iter::once(&self.swapped)
            .chain(&self.paired)
            .map(|copy| copy.get().map_or(0, Vec::len))
            .sum::<usize>();
        (self.padded.len() + copies) * std::mem::size_of::<u16>() + self.block_distance.len()
    }

    /// The same marcher without empty-space skipping (every sample in the content box
    /// visited), to measure what the skipping gains; the results are identical.
    pub fn without_empty_space_skipping(mut self) -> Self {
        self.block_distance.iter_mut().for_each(|e| *e = 0);
        self
    }

    /// The fraction of blocks of the empty-space map that are skipped (all zero).
    pub fn empty_fraction(&self) -> f64 {
        self.block_distance.iter().filter(|&&e| e > 0).count() as f64
            / self.block_distance.len().max(1) as f64
    }

    /// Samples per DRR: `(along the clipped rays, visited)`, visited being those in the
    /// content box less the leading and trailing ones in empty blocks, for benchmarks'
    /// samples-per-second figures.
    pub fn sample_counts(
        &self,
        camera: &crate::geometry::Camera,
        world_from_ct: &nalgebra::Isometry3<f64>,
    ) -> (u64, u64) {
        let rays = super::ViewRays::new(camera, world_from_ct, &self.grid);
        let (mut all, mut visited) = (0u64, 0u64);
        for v in 0..camera.height() {
            for u in 0..camera.width() {
                let (d, len) = rays.direction(u as f64, v as f64);
                if let Some(slabs) = self.slabs(&rays.source, &d, &self.volume_box()) {
                    all += (slabs.last - slabs.first + 1.0) as u64;
                }
                let lane = self.skipped_lane(&rays.source, &d, len);
                visited += u64::from(lane.end - lane.begin);
            }
        }
        (all, visited)
    }

    /// The volume's box in index space, `[-0.5, n - 0.5]` on each axis.
    fn volume_box(&self) -> (Vector3<f64>, Vector3<f64>) {
        let [nx, ny, nz] = self.grid.dims;
        (
            Vector3::repeat(-0.5),
            Vector3::new(nx as f64 - 0.5, ny as f64 - 0.5, nz as f64 - 0.5),
        )
    }

    /// The slabs of the ray `source + t d` (`t` in `[0, 1]`) that meet `bounds` (index
    /// space), on the axis along which the ray moves fastest; `None` when it misses.
    #[inline]
    fn slabs(
        &self,
        source: &Vector3<f64>,
        d: &Vector3<f64>,
        bounds: &(Vector3<f64>, Vector3<f64>),
    ) -> Option<Slabs> {
        let (t0, t1) = clip_to_box(source, d, &bounds.0, &bounds.1, 0.0, 1.0)?;
        let axis = (0..3)
            .max_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs()))
            .unwrap_or(0);
        let sign = if d[axis] < 0.0 { -1.0 } else { 1.0 };
        let spacing = self.plane_step[axis];
        if d[axis] == 0.0 || d[axis].is_nan() {
            return None;
        }
        // The plane coordinate `w` (slab numbers, increasing along the ray) of a parameter t.
        let centre = slab_centre_offset(spacing);
        let w = |t: f64| sign * (source[axis] + t * d[axis] - centre) / spacing;
        let (w0, w1) = (w(t0), w(t1));
        let (first, last) = (floor(w0 + 0.5), ceil(w1 - 0.5));
        (last >= first).then_some(Slabs {
            axis,
            sign,
            spacing,
            first,
            last,
            w0,
            w1,
        })
    }

    /// One ray `source + t d` (`t` in `[0, 1]`, `d_len_mm = |d|` in mm) set up for a packet:
    /// its slabs in the content box.
    fn lane(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> Lane {
        // The slabs are those of the whole clipped ray (so results do not depend on the
        // content box); only those meeting the content box are visited.
        let Some(all) = self.slabs(source, d, &self.volume_box()) else {
            return Lane::default();
        };
        let Some(content) = self.slabs(source, d, &(self.content_lo, self.content_hi)) else {
            return Lane::default();
        };
        let Slabs {
            axis,
            sign,
            spacing,
            ..
        } = all;
        let first = content.first.max(all.first);
        let last = content.last.min(all.last);
        if last < first {
            return Lane::default();
        }
        // Sample s lies on the mid-plane of slab `first + s`: w = first + s. The plane's own
        // coordinate is set exactly (a whole number of voxels for odd whole spacings, a whole
        // number and a half for even ones), the others follow the ray; +1: index space of the
        // padded volume.
        let speed = d[axis].abs() / spacing;
        let plane = sign * first * spacing + slab_centre_offset(spacing);
        let t_first = (plane - source[axis]) / d[axis];
        let mut start = source + d * t_first + Vector3::repeat(1.0);
        start[axis] = plane + 1.0;
        let mut inc = d / speed;
        inc[axis] = sign * spacing;
        // A slab cut by the volume box counts the part of it the ray crosses.
        let mut partial = [(u32::MAX, 0.0); 2];
        if all.first == all.last {
            partial[0] = (0, all.w1 - all.w0);
        } else {
            if first == all.first {
                partial[0] = (0, all.first + 0.5 - all.w0);
            }
            if last == all.last {
                partial[1] = ((last - first) as u32, all.w1 - (all.last - 0.5));
            }
        }
        Lane {
            start: [start.x, start.y, start.z].map(to_fixed),
            inc: [inc.x, inc.y, inc.z].map(to_fixed),
            begin: 0,
            end: (last - first) as u32 + 1,
            weight: d_len_mm / speed,
            partial,
            axis,
            samples_per_voxel: 1.0 / inc.abs().max(),
        }
    }

    /// [`Self::lane`] less the samples at either end that lie in far-empty blocks.
    fn skipped_lane(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> Lane {
        let mut lane = [self.lane(source, d, d_len_mm)];
        self.skip_empty(&mut lane);
        lane[0]
    }

    /// Drops each lane's leading, then trailing, samples that lie in far-empty blocks (see
    /// [`Self::skip_step`]). The lanes' walks take a step each in turn: every step waits for
    /// a load from the distance map, and the walks of different lanes are independent, so
    /// the processor overlaps them (one lane's walk after another waits for each load).
    fn skip_empty(&self, lanes: &mut [Lane]) {
        for direction in [1, -1] {
            let mut at = [0i64; LANES];
            let mut to = [0i64; LANES];
            let mut walking = [false; LANES];
            for (l, lane) in lanes.iter().enumerate() {
                // Going down, the walk stops at `begin` at the latest: the walk up stopped
                // there in a non-empty block.
                (at[l], to[l]) = if direction > 0 {
                    (lane.begin.into(), lane.end.into())
                } else {
                    (i64::from(lane.end) - 1, lane.begin.into())
                };
                walking[l] = lane.begin < lane.end;
            }
            while walking.contains(&true) {
                for (l, lane) in lanes.iter().enumerate() {
                    if walking[l] {
                        match self.skip_step(lane, at[l], to[l], direction) {
                            Ok(next) => at[l] = next,
                            Err(stop) => {
                                at[l] = stop;
                                walking[l] = false;
                            }
                        }
                    }
                }
            }
            for (l, lane) in lanes.iter_mut().enumerate() {
                if direction > 0 {
                    lane.begin = at[l] as u32;
                } else if lane.begin < lane.end {
                    lane.end = at[l] as u32 + 1;
                }
            }
        }
    }

    /// The position of sample `s` of `lane` on `axis`: the packet loop's formula.
    #[inline]
    fn position(lane: &Lane, axis: usize, s: u32) -> Fixed {
        fixed_at(lane.start[axis], lane.inc[axis], s.into())
    }

    /// The empty-space block of sample `s` of `lane` (its base voxel's block).
    fn block_of(&self, lane: &Lane, s: u32) -> usize {
        let cell: [usize; 3] = std::array::from_fn(|a| {
            ((Self::position(lane, a, s) >> 32).max(0) as usize).min(self.padded_dims[a] - 1)
        });
        let [bx, by, _] = self.block_dims;
        (cell[0] >> BLOCK_SHIFT) + bx * ((cell[1] >> BLOCK_SHIFT) + by * (cell[2] >> BLOCK_SHIFT))
    }

    /// One step of the walk from sample `s` of `lane` towards `to` (`direction` +1 or -1,
    /// `to` excluded when going up): `Err(s)` if `s` is within one block of a non-empty
    /// block, `Err(to)` if the walk passes `to`, else `Ok` with the next sample to look at.
    /// Samples further from the content are jumped by the distance map, many blocks at a
    /// time; the block next to the content is left to the packet loop (its samples read
    /// zeros, and stepping it exactly would cost more per ray than tracing it does).
    #[inline]
    fn skip_step(&self, lane: &Lane, s: i64, to: i64, direction: i64) -> Result<i64, i64> {
        let done = |s: i64| if direction > 0 { s >= to } else { s < to };
        if done(s) {
            return Err(to);
        }
        let distance = self.block_distance[self.block_of(lane, s as u32)];
        if distance <= 1 {
            return Err(s);
        }
        let left = if direction > 0 { to - s } else { s - to + 1 };
        let jump = (empty_reach(distance) * lane.samples_per_voxel) as i64;
        let next = s + direction * jump.clamp(1, left);
        if done(next) {
            Err(to)
        } else {
            Ok(next)
        }
    }

    /// The packet loop's view of the volume.
    fn voxels(&self) -> Voxels<'_> {
        let [px, py, _] = self.padded_dims;
        Voxels {
            data: &self.padded,
            sy: px,
            sz: px * py,
        }
    }

    /// Line integrals of up to [`LANES`] rays set up by [`Self::lane`], into `out`.
    ///
    /// Whole slab thicknesses put every sample on a whole plane of its axis: if the rays
    /// share it, the packet loop skips the corners across it (the packet's flat axis). The
    /// SIMD loops read a sample's corners as pairs of neighbours along `i` (one 32-bit read
    /// per pair), so when the flat axis is `i` itself (a lateral view) they would read twice
    /// the corners they use, each pair across a row: such a packet is traced in the copy of
    /// the volume with `i` and `j` swapped, where its flat axis is the second and its pairs
    /// run along `j`. The interpolation does the same operations on the same values either
    /// way (the weight across the flat axis is 0), so the sums are the same.
    fn trace_lanes(&self, lanes: &[Lane], out: &mut [f32]) {
        self.trace_packets(&[lanes], out);
    }

    /// [`Self::trace_lanes`] for several packets (up to [`MAX_GROUP`]) whose lanes are
    /// `packets[c]`, into `out` (the lanes one after another): runs of packets that are
    /// traced in the same copy of the volume with the same flat axis go through the packet
    /// loop together.
    fn trace_packets(&self, packets: &[&[Lane]], out: &mut [f32]) {
        let n = packets.len();
        assert!(n <= MAX_GROUP, "at most MAX_GROUP packets");
        if self.plane_step[0] == 2.0 {
            return self.trace_packets_paired(packets, out);
        }
        let entry = self.entry_samples(packets);
        let mut set_up = [Packet::default(); MAX_GROUP];
        let mut swap = [false; MAX_GROUP];
        for (c, lanes) in packets.iter().enumerate() {
            (set_up[c], swap[c]) = self.packet_of(lanes);
        }
        let mut sums = [[0.0f32; LANES]; MAX_GROUP];
        let mut c = 0;
        while c < n {
            let key = (set_up[c].flat_axis, swap[c]);
            let run = (c..n)
                .take_while(|&d| (set_up[d].flat_axis, swap[d]) == key)
                .count();
            let swapped = if swap[c] { self.swapped_voxels() } else { None };
            let voxels = swapped.unwrap_or(self.voxels());
            sum_packets_on(
                self.path,
                &voxels,
                &set_up[c..c + run],
                &mut sums[c..c + run],
            );
            c += run;
        }
        self.finish_packets(packets, &sums, &entry, out);
    }

    /// The line integrals of `packets` from the packet loop's `sums` and their `entry`
    /// samples ([`Self::entry_samples`]), into `out` (the lanes one after another).
    fn finish_packets(
        &self,
        packets: &[&[Lane]],
        sums: &[[f32; LANES]; MAX_GROUP],
        entry: &[[f32; LANES]; MAX_GROUP],
        out: &mut [f32],
    ) {
        let mut at = 0;
        for ((lanes, sums), entry) in packets.iter().zip(sums).zip(entry) {
            self.finish_lanes(lanes, sums, entry, &mut out[at..at + lanes.len()]);
            at += lanes.len();
        }
    }

    /// Sample `s` of `lane` as the packet loop reads it: in the volume, or with two-voxel
    /// slabs in the pair copy of the lane's axis.
    fn sample_of(&self, lane: &Lane, s: u32) -> f32 {
        let p = std::array::from_fn(|a| Self::position(lane, a, s));
        if self.plane_step[0] == 2.0 {
            if let Some(voxels) = self.paired_voxels(lane.axis) {
                return trilinear_sample(&voxels, self.in_pair_copy(lane.axis, p, true));
            }
        }
        trilinear_sample(&self.voxels(), p)
    }

    /// Per packet, per lane, its sample in the slab where it enters the volume box, where the
    /// box cuts that slab (`partial[0]`) and the sample is traced; else 0. Read before the
    /// packet loop, whose first steps then find its cache lines: read after the loop (with the
    /// exit slab's, whose lines the loop has just read), it missed the cache, about 4 % of a
    /// chest-CT registration.
    fn entry_samples(&self, packets: &[&[Lane]]) -> [[f32; LANES]; MAX_GROUP] {
        let mut entry = [[0.0f32; LANES]; MAX_GROUP];
        for (lanes, entry) in packets.iter().zip(&mut entry) {
            for (lane, q) in lanes.iter().zip(entry.iter_mut()) {
                let (s, _) = lane.partial[0];
                if (lane.begin..lane.end).contains(&s) {
                    *q = self.sample_of(lane, s);
                }
            }
        }
        entry
    }

    /// The packet of `lanes`, and whether it is traced in the swapped copy.
    fn packet_of(&self, lanes: &[Lane]) -> (Packet, bool) {
        let mut axes = lanes.iter().filter(|l| l.begin < l.end).map(|l| l.axis);
        let axis = axes.next();
        let whole = slab_centre_offset(self.plane_step[0]).fract() == 0.0;
        let flat_axis = axis.filter(|&a| whole && axes.all(|b| b == a));
        let swap = flat_axis == Some(0)
            && self.path != InnerLoop::Scalar
            && self.swapped_voxels().is_some();
        let mut packet = Packet::default();
        for (l, lane) in lanes.iter().enumerate() {
            for a in 0..3 {
                let from = if swap && a < 2 { 1 - a } else { a };
                packet.start[a][l] = lane.start[from];
                packet.inc[a][l] = lane.inc[from];
            }
            packet.begin[l] = lane.begin as f32;
            packet.end[l] = lane.end as f32;
        }
        packet.flat_axis = if swap {
            Some(1)
        } else {
            flat_axis.filter(|&a| a > 0)
        };
        (packet, swap)
    }

    /// The line integrals of `lanes` from the packet loop's `sums` and their `entry` samples
    /// ([`Self::entry_samples`]), into `out`.
    fn finish_lanes(
        &self,
        lanes: &[Lane],
        sums: &[f32; LANES],
        entry: &[f32; LANES],
        out: &mut [f32],
    ) {
        for (((x, lane), &sum), &entry) in out.iter_mut().zip(lanes).zip(sums).zip(entry) {
            let mut total = sum as f64 - f64::from(lane.end - lane.begin) * self.q_zero as f64;
            // The cut slabs' samples counted once in full by the packet: take off the part of
            // the slab the ray does not cross.
            for (cut, (s, fraction)) in lane.partial.into_iter().enumerate() {
                if (lane.begin..lane.end).contains(&s) {
                    let sample = if cut == 0 {
                        entry
                    } else {
                        self.sample_of(lane, s)
                    };
                    let q = sample as f64 - self.q_zero as f64;
                    total -= (1.0 - fraction) * q;
                }
            }
            *x = (lane.weight * self.scale * total) as f32;
        }
    }
}

/// Where slab 0's centre lies (index space) for slabs `spacing` voxels thick: the slabs tile
/// the volume box from its face at -0.5, so slab 0 is `[-0.5, spacing - 0.5]`.
fn slab_centre_offset(spacing: f64) -> f64 {
    (spacing - 1.0) / 2.0
}

/// The empty-space map of a padded volume: block `b` is empty when every voxel a sample based
/// in it can read (the block grown by one voxel on its high sides) is `zero`.
fn empty_blocks(padded: &[u16], dims: [usize; 3], zero: u16) -> (Vec<bool>, [usize; 3]) {
    let occupied = occupied_blocks(padded, dims, zero, 1);
    (
        occupied.into_iter().map(|o| !o).collect(),
        dims.map(|d| d.div_ceil(BLOCK)),
    )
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
        let mut out = [0.0];
        self.trace_lanes(&[self.skipped_lane(source, d, d_len_mm)], &mut out);
        out[0]
    }

    fn render_pixels(&self, rays: &ViewRays, pixels: &[(usize, usize)], out: &mut [f32]) {
        self.march_pixels(rays, |k| pixels[k], out);
    }

    fn render_span(&self, rays: &ViewRays, v: usize, u0: usize, out: &mut [f32]) {
        self.march_pixels(rays, |k| (u0 + k, v), out);
    }

    fn render_tile(&self, rays: &ViewRays, v0: usize, u0: usize, columns: usize, out: &mut [f32]) {
        self.march_pixels(rays, |k| (u0 + k % columns, v0 + k / columns), out);
    }
}

impl RayMarcher {
    /// Line integrals of the pixels `pixel(0) .. pixel(out.len() - 1)` of a view into `out`,
    /// [`LANES`] rays per packet.
    fn march_pixels(
        &self,
        rays: &ViewRays,
        pixel: impl Fn(usize) -> (usize, usize),
        out: &mut [f32],
    ) {
        // Up to MAX_GROUP packets at a time (a tile's rows), traced together.
        for (g, out) in out.chunks_mut(LANES * MAX_GROUP).enumerate() {
            let len = out.len();
            let count = len.div_ceil(LANES);
            let size = |c: usize| {
                if c < count {
                    (len - c * LANES).min(LANES)
                } else {
                    0
                }
            };
            let mut lanes = [[Lane::default(); LANES]; MAX_GROUP];
            for (c, lanes) in lanes.iter_mut().enumerate() {
                let lanes = &mut lanes[..size(c)];
                for (l, lane) in lanes.iter_mut().enumerate() {
                    let (u, v) = pixel((g * MAX_GROUP + c) * LANES + l);
                    let (d, len) = rays.direction(u as f64, v as f64);
                    *lane = self.lane(&rays.source, &d, len);
                }
                self.skip_empty(lanes);
            }
            let packets: [&[Lane]; MAX_GROUP] = std::array::from_fn(|c| &lanes[c][..size(c)]);
            self.trace_packets(&packets[..count], out);
        }
    }
}

#[cfg(test)]
mod tests;
