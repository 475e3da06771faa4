//! The marcher's packets: [`LANES`] rays' trilinear samples, positions in 32.32 fixed point,
//! summed by 16-lane AVX-512 or 8-lane AVX2 gathers (with a software prefetch ahead) or one
//! lane at a time.

use super::InnerLoop;

/// Rays per packet: one AVX-512 register of f32, two AVX2 registers.
pub(crate) const LANES: usize = 16;

/// The padded volume of the marcher as 16-bit values (a scale turns them into mu, outside
/// this module), `i` fastest, with the strides of `j` and `k` in elements.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Voxels<'a> {
    /// The values; sample bases are clamped to `0 ..= last_base()`.
    pub data: &'a [u16],
    /// Elements per row (the padded x size).
    pub sy: usize,
    /// Elements per slice.
    pub sz: usize,
}

impl Voxels<'_> {
    /// The largest base index whose eight trilinear corners are all in `data`
    /// (`base + sy + sz + 1 < len`); 0 for a slice too small to hold one cell.
    fn last_base(&self) -> usize {
        self.data.len().saturating_sub(self.sy + self.sz + 2)
    }
}

/// A position on one axis in voxels, fixed point: `value / 2^32` (32 bits of fraction,
/// a signed 32-bit whole part). Sample `s` of a ray is `start + s * inc`, exact in integers
/// on every path, and its cell and weight come from the two halves of the number: fewer
/// instructions per sample than in f64, and exact, unlike f32 (an f32 position a few hundred
/// voxels in is off by up to 3e-5 voxel, which makes the DRR move in steps as the pose moves
/// smoothly, enough to stall the simplex's last steps; here a step's rounding, 2^-32 voxel,
/// moves sample 1000 by 2e-7 voxel).
pub(crate) type Fixed = i64;

/// `x` voxels as [`Fixed`], truncated; NaN gives 0, |x| >= 2^31 saturates (such a lane's
/// samples are clamped into the volume by every path).
#[inline]
pub(crate) fn to_fixed(x: f64) -> Fixed {
    (x * FIXED_ONE) as i64
}

/// A [`Fixed`] position in voxels (exact).
#[cfg(test)]
pub(crate) fn from_fixed(p: Fixed) -> f64 {
    p as f64 / FIXED_ONE
}

/// Sample `s` of the axis `start + s * inc` (wrapping, as the SIMD paths' integer adds).
#[inline]
pub(crate) fn fixed_at(start: Fixed, inc: Fixed, s: i64) -> Fixed {
    start.wrapping_add(s.wrapping_mul(inc))
}

/// One voxel in [`Fixed`] units.
const FIXED_ONE: f64 = 4294967296.0;

/// The interpolation weight of a [`Fixed`] position: its fraction truncated to 24 bits (every
/// path converts the same 24-bit integer to f32 exactly, then scales it by `2^-24`).
#[inline]
fn fixed_weight(p: Fixed) -> f32 {
    ((p as u32) >> 8) as f32 * WEIGHT_UNIT
}

/// `2^-24`: one unit of [`fixed_weight`]'s integer.
const WEIGHT_UNIT: f32 = 1.0 / 16777216.0;

/// The samples of [`LANES`] rays: lane `l`'s sample `s` (for `s` from `begin[l]` while
/// `s < end[l]`, whole numbers held as f32) lies at `start + s * inc` in the padded volume's
/// index space, in [`Fixed`] point. A lane with `begin == end` has no samples.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Packet {
    /// Per axis, per lane: the position of sample 0.
    pub start: [[Fixed; LANES]; 3],
    /// Per axis, per lane: the step between samples.
    pub inc: [[Fixed; LANES]; 3],
    /// Per lane: the first sample.
    pub begin: [f32; LANES],
    /// Per lane: one past the last sample.
    pub end: [f32; LANES],
    /// An axis on which every lane's positions are whole numbers (`Some(1)` for `j`,
    /// `Some(2)` for `k`), so that its interpolation weight is 0 and the SIMD loops skip
    /// the four corners across it: the same sums, half the gathers.
    pub flat_axis: Option<usize>,
}

/// The most packets [`sum_packets_on`] traces together: the rows of a tile of the batch
/// renderer (8 rows of 16 pixels).
pub(crate) const MAX_GROUP: usize = crate::render::TILE_ROWS;

/// Steps a packet takes in its turn when several are traced together. The packets of a
/// tile's rows read much the same cache lines plane after plane (rows a voxel or less apart);
/// taking turns of a few planes each, the lines one packet fetched are still in the L1 cache
/// when the others read them, where one packet after another found them in L2 at best (a
/// packet's whole walk, 64-128 KB, outgrows L1). On the chest CT's 256^2 DRR turns of 4 to 16
/// steps were within the noise of each other, 1 step was slower (the turns' loads and stores
/// of the loop state) and whole walks as slow as single packets (BENCHMARKS.md, "Packets of
/// a tile in turns").
const TURN_STEPS: usize = 8;

/// [`sum_packets_on`] for one packet.
#[cfg(test)]
pub(crate) fn sum_packet_on(path: InnerLoop, voxels: &Voxels, packet: &Packet) -> [f32; LANES] {
    let mut out = [[0.0f32; LANES]];
    sum_packets_on(path, voxels, std::slice::from_ref(packet), &mut out);
    out[0]
}

/// Per packet, per lane, the sum of the trilinear samples of `packets` (up to [`MAX_GROUP`],
/// all of the same flat axis) in `voxels` (in the voxels' 16-bit units), into `out` (one per
/// packet), by `path` when this CPU runs it for `voxels`, else by the scalar path. Each
/// packet's sums are the same whichever packets it is traced with.
pub(crate) fn sum_packets_on(
    path: InnerLoop,
    voxels: &Voxels,
    packets: &[Packet],
    out: &mut [[f32; LANES]],
) {
    assert!(packets.len() <= MAX_GROUP && out.len() == packets.len());
    if packets.is_empty() {
        return;
    }
    let path = if path.runs_here(voxels) {
        path
    } else {
        InnerLoop::Scalar
    };
    match path {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512F (`InnerLoop::detect`), the only requirement of a
        // `#[target_feature(enable = "avx512f")]` function beyond its own arguments.
        InnerLoop::Avx512 => unsafe {
            let starts = LoopStart::of(voxels, packets);
            let starts = &starts[..packets.len()];
            match packets[0].flat_axis {
                Some(1) => avx512::sum_packets::<1>(voxels, packets, starts, out),
                Some(2) => avx512::sum_packets::<2>(voxels, packets, starts, out),
                _ => avx512::sum_packets::<0>(voxels, packets, starts, out),
            }
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX2 and FMA (`InnerLoop::detect`).
        InnerLoop::Avx2 => unsafe { sum_packets_avx2::<false>(voxels, packets, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as for `InnerLoop::Avx2`.
        InnerLoop::Avx2Loads => unsafe { sum_packets_avx2::<true>(voxels, packets, out) },
        InnerLoop::Scalar => {
            for (packet, out) in packets.iter().zip(out) {
                *out = sum_packet_scalar(voxels, packet);
            }
        }
    }
}

/// [`sum_packets_on`] by the AVX2 loop for the packets' flat axis, reading by scalar loads
/// (`LOADS`) or gathers.
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
unsafe fn sum_packets_avx2<const LOADS: bool>(
    voxels: &Voxels,
    packets: &[Packet],
    out: &mut [[f32; LANES]],
) {
    let starts = LoopStart::of(voxels, packets);
    let starts = &starts[..packets.len()];
    // SAFETY: the caller's contract, the requirement of the `#[target_feature(enable =
    // "avx2,fma")]` loop beyond its own arguments.
    unsafe {
        match packets[0].flat_axis {
            Some(1) => avx2::sum_packets::<1, LOADS>(voxels, packets, starts, out),
            Some(2) => avx2::sum_packets::<2, LOADS>(voxels, packets, starts, out),
            _ => avx2::sum_packets::<0, LOADS>(voxels, packets, starts, out),
        }
    }
}

/// [`sum_packets_on`] for one packet, one lane at a time, without SIMD (every architecture).
pub(crate) fn sum_packet_scalar(voxels: &Voxels, packet: &Packet) -> [f32; LANES] {
    let mut sums = [0.0f32; LANES];
    for (l, sum) in sums.iter_mut().enumerate() {
        let mut s = packet.begin[l];
        while s < packet.end[l] {
            let p =
                std::array::from_fn(|a| fixed_at(packet.start[a][l], packet.inc[a][l], s as i64));
            *sum += trilinear_sample(voxels, p);
            s += 1.0;
        }
    }
    sums
}

/// The trilinear interpolation of `voxels` at `p` (padded index space, [`Fixed`]), in the
/// voxels' units, with the packet loops' formula and order; a position outside reads some
/// voxel inside.
pub(crate) fn trilinear_sample(voxels: &Voxels, p: [Fixed; 3]) -> f32 {
    let last = voxels.last_base() as i64;
    let (sy, sz) = (voxels.sy, voxels.sz);
    let data = voxels.data;
    let pair = |b: usize| (data[b] as f32, data[b + 1] as f32);
    let lerp = |(a, b): (f32, f32), w: f32| a + w * (b - a);
    let w = p.map(fixed_weight);
    let b = base_index(p.map(|x| x >> 32), sy, sz).clamp(0, last) as usize;
    // A weight of 0 leaves the lower corner exactly (`a + 0 (b - a)` is `a`): the corners
    // across a whole plane (a flat packet's, a slab's cut sample) need not be read.
    let across_j = |b: usize| {
        let c = lerp(pair(b), w[0]);
        if w[1] == 0.0 {
            c
        } else {
            lerp((c, lerp(pair(b + sy), w[0])), w[1])
        }
    };
    let c0 = across_j(b);
    if w[2] == 0.0 {
        c0
    } else {
        lerp((c0, across_j(b + sz)), w[2])
    }
}

/// `i + j sy + k sz` for a sample's cell (whole coordinates), saturating. For positions
/// inside the volume it is the SIMD paths' index; outside it every path clamps to some index
/// inside the slice (not always the same one).
fn base_index(cell: [i64; 3], sy: usize, sz: usize) -> i64 {
    let [i, j, k] = cell;
    i.saturating_add(j.saturating_mul(sy as i64))
        .saturating_add(k.saturating_mul(sz as i64))
}

/// Where the SIMD loops start a packet, per lane: the first sample's position on each axis,
/// and the base index there with its change per sample. Computed once per packet by
/// [`sum_packets_on`] (the AVX2 path's two halves share it).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug, Default)]
struct LoopStart {
    /// Per axis, per lane: `start + begin * inc`.
    first: [[Fixed; LANES]; 3],
    /// Per axis, per lane: the fraction (low 32 bits) of `first` and of the step `inc`, which
    /// the SIMD loops step for packets with a flat axis (a carry out adds the axis's stride
    /// to `base`).
    fraction: [[i32; LANES]; 3],
    fraction_step: [[i32; LANES]; 3],
    /// Per lane: the base index of the first sample, `i + j sy + k sz` of its cell (wrapping,
    /// as the SIMD paths' 32-bit arithmetic); the SIMD loops', for packets with a flat axis.
    base: [i32; LANES],
    /// Per lane: the change of `base` per sample from the whole parts of the steps; each axis
    /// whose fraction carries adds its stride once more. So the SIMD loops step the index
    /// of a packet with a flat axis instead of computing it from the positions each sample
    /// (the same index: the same whole parts, added modulo 2^32).
    base_step: [i32; LANES],
}

#[cfg(target_arch = "x86_64")]
impl LoopStart {
    /// The starts of `packets` (up to [`MAX_GROUP`]), the rest of the array default.
    fn of(voxels: &Voxels, packets: &[Packet]) -> [Self; MAX_GROUP] {
        let mut starts = [Self::default(); MAX_GROUP];
        for (start, packet) in starts.iter_mut().zip(packets) {
            *start = Self::new(voxels, packet);
        }
        starts
    }

    /// The start of `packet`.
    fn new(voxels: &Voxels, packet: &Packet) -> Self {
        let first = std::array::from_fn(|a| {
            std::array::from_fn(|l| {
                fixed_at(packet.start[a][l], packet.inc[a][l], packet.begin[l] as i64)
            })
        });
        let strides = [1, voxels.sy, voxels.sz].map(|s| s as i32);
        // `i + j sy + k sz` of the whole parts of `x`'s three axes, lane `l`.
        let index = |x: &[[Fixed; LANES]; 3], l: usize| {
            (0..3).fold(0i32, |sum, a| {
                sum.wrapping_add(((x[a][l] >> 32) as i32).wrapping_mul(strides[a]))
            })
        };
        let low = |x: &[[Fixed; LANES]; 3]| x.map(|axis| axis.map(|v| v as i32));
        Self {
            fraction: low(&first),
            fraction_step: low(&packet.inc),
            base: std::array::from_fn(|l| index(&first, l)),
            base_step: std::array::from_fn(|l| index(&packet.inc, l)),
            first,
        }
    }
}

/// The two axes other than `flat` (1 or 2), whose fractions a flat packet's loop steps;
/// `[0, 0]` for no flat axis (0), where the loops step positions instead.
#[cfg(target_arch = "x86_64")]
const fn axes_across(flat: usize) -> [usize; 2] {
    match flat {
        1 => [0, 2],
        2 => [0, 1],
        _ => [0, 0],
    }
}

/// Runs loops in turns of [`TURN_STEPS`] steps until each has taken its `steps`:
/// `run(c, n)` takes `n` steps of loop `c`.
#[inline(always)]
fn take_turns(steps: &mut [usize], mut run: impl FnMut(usize, usize)) {
    loop {
        let mut left = false;
        for (c, steps) in steps.iter_mut().enumerate() {
            let turn = (*steps).min(TURN_STEPS);
            if turn > 0 {
                *steps -= turn;
                left |= *steps > 0;
                run(c, turn);
            }
        }
        if !left {
            break;
        }
    }
}

/// The packet loop's steps over `lanes`: the longest lane's sample count.
fn step_count(packet: &Packet, lanes: std::ops::Range<usize>) -> usize {
    lanes
        .map(|l| (packet.end[l] - packet.begin[l]).max(0.0))
        .fold(0.0f32, f32::max) as usize
}

/// Samples ahead that the packet loops prefetch. A packet's samples on consecutive planes
/// are a row or a slice apart in memory, further than the hardware prefetchers look, so
/// each sample waited for its cache lines (about 70 cycles per gather, most of the loop's
/// time); fetching the lines of the sample this far ahead overlaps those waits. On the
/// chest CT distances of 4 to 24 were within the noise of each other, all about 1.3 x
/// faster than none (BENCHMARKS.md, "Fixed-point positions and prefetching").
const PREFETCH_STEPS: isize = 8;

/// Where a packet with a flat axis will read [`PREFETCH_STEPS`] samples on: the flat axis's
/// stride times its step (lane 0's; the lanes of a packet go the same way in practice, and
/// a wrong guess only costs a useless fetch), and the other corner row's offset.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
struct Prefetch {
    ahead: isize,
    across: isize,
}

#[cfg(target_arch = "x86_64")]
impl Prefetch {
    fn new<const FLAT: usize>(voxels: &Voxels, packet: &Packet) -> Self {
        let (along, across) = match FLAT {
            1 => (voxels.sy, voxels.sz),
            2 => (voxels.sz, voxels.sy),
            _ => {
                return Self {
                    ahead: 0,
                    across: 0,
                }
            }
        };
        let step = (packet.inc[FLAT][0] >> 32) as isize;
        Self {
            ahead: PREFETCH_STEPS * step * along as isize,
            across: across as isize,
        }
    }

    /// Asks for the cache lines of the two corner rows that the sample based at `base` will
    /// read [`PREFETCH_STEPS`] on.
    #[inline]
    fn fetch(self, voxels: &Voxels, base: i32) {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // `wrapping_offset`: the address may lie outside the slice; it is never dereferenced.
        let at = voxels
            .data
            .as_ptr()
            .wrapping_offset(base as isize + self.ahead);
        for p in [at, at.wrapping_offset(self.across)] {
            // SAFETY: a prefetch is a hint that reads nothing into the program and cannot
            // fault, whatever the address.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(p.cast()) };
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2;

#[cfg(target_arch = "x86_64")]
mod avx512;

#[cfg(test)]
#[allow(
    clippy::needless_range_loop,
    reason = "the tests index lanes and axes into several arrays at once"
)]
mod tests;
