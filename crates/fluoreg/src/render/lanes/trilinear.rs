//! The marcher's packets: [`LANES`] rays' trilinear samples, positions in 32.32 fixed point,
//! summed by 16-lane AVX-512 or 8-lane AVX2 gathers (with a software prefetch ahead) or one
//! lane at a time.

use super::Path;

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
pub(crate) fn sum_packet_on(path: Path, voxels: &Voxels, packet: &Packet) -> [f32; LANES] {
    let mut out = [[0.0f32; LANES]];
    sum_packets_on(path, voxels, std::slice::from_ref(packet), &mut out);
    out[0]
}

/// Per packet, per lane, the sum of the trilinear samples of `packets` (up to [`MAX_GROUP`],
/// all of the same flat axis) in `voxels` (in the voxels' 16-bit units), into `out` (one per
/// packet), by `path` when this CPU runs it for `voxels`, else by the scalar path. Each
/// packet's sums are the same whichever packets it is traced with.
pub(crate) fn sum_packets_on(
    path: Path,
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
        Path::Scalar
    };
    match path {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512F (`Path::detect`), the only requirement of a
        // `#[target_feature(enable = "avx512f")]` function beyond its own arguments.
        Path::Avx512 => unsafe {
            let starts = LoopStart::of(voxels, packets);
            let starts = &starts[..packets.len()];
            match packets[0].flat_axis {
                Some(1) => avx512::sum_packets::<1>(voxels, packets, starts, out),
                Some(2) => avx512::sum_packets::<2>(voxels, packets, starts, out),
                _ => avx512::sum_packets::<0>(voxels, packets, starts, out),
            }
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX2 and FMA (`Path::detect`).
        Path::Avx2 => unsafe {
            let starts = LoopStart::of(voxels, packets);
            let starts = &starts[..packets.len()];
            match packets[0].flat_axis {
                Some(1) => avx2::sum_packets::<1>(voxels, packets, starts, out),
                Some(2) => avx2::sum_packets::<2>(voxels, packets, starts, out),
                _ => avx2::sum_packets::<0>(voxels, packets, starts, out),
            }
        },
        Path::Scalar => {
            for (packet, out) in packets.iter().zip(out) {
                *out = sum_packet_scalar(voxels, packet);
            }
        }
    }
}

/// The flat axis the SIMD kernels are instantiated for: 1 or 2, 0 for none.
#[cfg(target_arch = "x86_64")]
fn flat_axis(packet: &Packet) -> usize {
    packet.flat_axis.filter(|a| matches!(a, 1 | 2)).unwrap_or(0)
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
    let c00 = lerp(pair(b), w[0]);
    let c10 = lerp(pair(b + sy), w[0]);
    let c01 = lerp(pair(b + sz), w[0]);
    let c11 = lerp(pair(b + sy + sz), w[0]);
    let c0 = lerp((c00, c10), w[1]);
    let c1 = lerp((c01, c11), w[1]);
    lerp((c0, c1), w[2])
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
/// and the flat axis's part of the base index there with its change per sample. Computed once
/// per packet by [`sum_packets_on`] (the AVX2 path's two halves share it).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug, Default)]
struct LoopStart {
    /// Per axis, per lane: `start + begin * inc`.
    first: [[Fixed; LANES]; 3],
    /// Per lane: the flat axis's cell times its stride at the first sample (wrapping, as the
    /// SIMD paths' 32-bit multiplies); the AVX2 loop's.
    flat: [i32; LANES],
    /// Per lane: the change of `flat` per sample. The flat axis steps by whole voxels, so the
    /// SIMD paths add it instead of splitting and multiplying that axis's position each
    /// sample (the same index).
    flat_step: [i32; LANES],
    /// Per lane: the base index of the first sample, `i + j sy + k sz` of its cell (wrapping,
    /// as the SIMD paths' 32-bit arithmetic); the AVX-512 loop's, for packets with a flat axis.
    base: [i32; LANES],
    /// Per lane: the change of `base` per sample from the whole parts of the steps; each axis
    /// whose fraction carries adds its stride once more. So the AVX-512 loop steps the index
    /// of a packet with a flat axis instead of computing it from the positions each sample
    /// (the same index: the same whole parts, added modulo 2^32).
    base_step: [i32; LANES],
}

#[cfg(target_arch = "x86_64")]
impl LoopStart {
    /// The starts of `packets` (up to [`MAX_GROUP`], all of the first one's flat axis), the
    /// rest of the array default.
    fn of(voxels: &Voxels, packets: &[Packet]) -> [Self; MAX_GROUP] {
        let axis = flat_axis(&packets[0]);
        let mut starts = [Self::default(); MAX_GROUP];
        for (start, packet) in starts.iter_mut().zip(packets) {
            *start = Self::new(voxels, packet, axis);
        }
        starts
    }

    /// The start of `packet`, whose flat axis is `flat_axis` (1 or 2; 0 for none: then
    /// `flat` is unused).
    fn new(voxels: &Voxels, packet: &Packet, flat_axis: usize) -> Self {
        let first = std::array::from_fn(|a| {
            std::array::from_fn(|l| {
                fixed_at(packet.start[a][l], packet.inc[a][l], packet.begin[l] as i64)
            })
        });
        let strides = [1, voxels.sy, voxels.sz].map(|s| s as i32);
        let stride = strides[flat_axis];
        let whole = |x: Fixed| ((x >> 32) as i32).wrapping_mul(stride);
        // `i + j sy + k sz` of the whole parts of `x`'s three axes, lane `l`.
        let index = |x: &[[Fixed; LANES]; 3], l: usize| {
            (0..3).fold(0i32, |sum, a| {
                sum.wrapping_add(((x[a][l] >> 32) as i32).wrapping_mul(strides[a]))
            })
        };
        Self {
            flat: first[flat_axis].map(whole),
            flat_step: packet.inc[flat_axis].map(whole),
            base: std::array::from_fn(|l| index(&first, l)),
            base_step: std::array::from_fn(|l| index(&packet.inc, l)),
            first,
        }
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
mod avx2 {
    use super::{
        step_count, take_turns, Fixed, LoopStart, Packet, Prefetch, Voxels, LANES, MAX_GROUP,
        WEIGHT_UNIT,
    };
    use std::arch::x86_64::*;

    /// [`super::sum_packets_on`] with 8-lane AVX2 gathers, each packet as two halves of 8
    /// lanes (`starts` and `out` one per packet). Each trilinear sample reads its eight
    /// corners as four 32-bit gathers: a 32-bit load at a 16-bit element's address holds the
    /// element and its `+x` neighbour. The halves' loops take turns of [`super::TURN_STEPS`] steps,
    /// as in the AVX-512 path; each half's sums are those it gets alone.
    ///
    /// `FLAT` (1 or 2; 0 for none) is the packets' flat axis ([`Packet::flat_axis`]): its
    /// corners are not read (their weight is 0, and `fma(0, c - a, a)` is `a` exactly).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn sum_packets<const FLAT: usize>(
        voxels: &Voxels,
        packets: &[Packet],
        starts: &[LoopStart],
        out: &mut [[f32; LANES]],
    ) {
        #[derive(Clone, Copy)]
        struct State {
            p: [[__m256i; 2]; 3],
            inc: [[__m256i; 2]; 3],
            flat: __m256i,
            flat_step: __m256i,
            s: __m256,
            end: __m256,
            sum: __m256,
            steps: usize,
            ahead: Prefetch,
        }
        let zero = _mm256_setzero_si256();
        let mut states = [State {
            p: [[zero; 2]; 3],
            inc: [[zero; 2]; 3],
            flat: zero,
            flat_step: zero,
            s: _mm256_setzero_ps(),
            end: _mm256_setzero_ps(),
            sum: _mm256_setzero_ps(),
            steps: 0,
            ahead: Prefetch::new::<0>(voxels, &packets[0]),
        }; 2 * MAX_GROUP];
        let n = 2 * packets.len().min(MAX_GROUP);
        for (h, state) in states[..n].iter_mut().enumerate() {
            let (packet, start, half) = (&packets[h / 2], &starts[h / 2], 8 * (h % 2));
            let load = |a: &[f32]| {
                let lanes: &[f32; 8] = a[half..half + 8].try_into().expect("8 lanes");
                // SAFETY: `lanes` holds the 8 f32 an unaligned 256-bit load reads.
                unsafe { _mm256_loadu_ps(lanes.as_ptr()) }
            };
            // Positions in two registers of 4 lanes of i64 each, at each lane's first sample.
            let load_i64 = |a: &[Fixed], quarter: usize| {
                let lanes: &[Fixed; 4] = a[half + 4 * quarter..][..4].try_into().expect("4 lanes");
                // SAFETY: `lanes` holds the 4 i64 an unaligned 256-bit load reads.
                unsafe { _mm256_loadu_si256(lanes.as_ptr().cast()) }
            };
            let load_i32 = |a: &[i32; LANES]| {
                // SAFETY: lanes `half .. half + 8`: the 8 i32 an unaligned 256-bit load reads.
                unsafe { _mm256_loadu_si256(a[half..half + 8].as_ptr().cast()) }
            };
            *state = State {
                p: start
                    .first
                    .each_ref()
                    .map(|a| [0, 1].map(|q| load_i64(a, q))),
                inc: packet
                    .inc
                    .each_ref()
                    .map(|a| [0, 1].map(|q| load_i64(a, q))),
                flat: load_i32(&start.flat),
                flat_step: load_i32(&start.flat_step),
                s: load(&packet.begin),
                end: load(&packet.end),
                sum: _mm256_setzero_ps(),
                steps: step_count(packet, half..half + 8),
                ahead: Prefetch::new::<FLAT>(voxels, packet),
            };
        }
        // The high (whole part) or low (fraction) halves of 8 lanes' i64, in lane order: the
        // shuffle takes them from both registers per 128-bit half, the permute orders them.
        let halves = |[p0, p1]: [__m256i; 2], high: bool| {
            let (p0, p1) = (_mm256_castsi256_ps(p0), _mm256_castsi256_ps(p1));
            let picked = if high {
                _mm256_shuffle_ps::<0b11_01_11_01>(p0, p1)
            } else {
                _mm256_shuffle_ps::<0b10_00_10_00>(p0, p1)
            };
            _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_castps_si256(picked))
        };
        let weight_unit = _mm256_set1_ps(WEIGHT_UNIT);
        let sy = _mm256_set1_epi32(voxels.sy as i32);
        let sz = _mm256_set1_epi32(voxels.sz as i32);
        let syz = _mm256_set1_epi32((voxels.sy + voxels.sz) as i32);
        let last = _mm256_set1_epi32(voxels.last_base() as i32);
        let low16 = _mm256_set1_epi32(0xFFFF);
        let one = _mm256_set1_ps(1.0);
        let base_ptr = voxels.data.as_ptr() as *const i32;
        let mut steps: [usize; 2 * MAX_GROUP] = std::array::from_fn(|c| states[c].steps);
        take_turns(&mut steps[..n], |c, turn| {
            let state = &mut states[c];
            let State {
                mut p,
                inc,
                mut flat,
                flat_step,
                mut s,
                end,
                mut sum,
                ahead,
                ..
            } = *state;
            for _ in 0..turn {
                let active = _mm256_cmp_ps::<_CMP_LT_OQ>(s, end);
                let i = p.map(|p| halves(p, true));
                let w = p.map(|p| {
                    let top = _mm256_srli_epi32::<8>(halves(p, false));
                    _mm256_mul_ps(_mm256_cvtepi32_ps(top), weight_unit)
                });
                let b = _mm256_add_epi32(
                    i[0],
                    match FLAT {
                        1 => _mm256_add_epi32(flat, _mm256_mullo_epi32(i[2], sz)),
                        2 => _mm256_add_epi32(_mm256_mullo_epi32(i[1], sy), flat),
                        _ => _mm256_add_epi32(
                            _mm256_mullo_epi32(i[1], sy),
                            _mm256_mullo_epi32(i[2], sz),
                        ),
                    },
                );
                // Clamped to 0 ..= last_base: every corner index below is then inside
                // the slice.
                let b = _mm256_min_epi32(_mm256_max_epi32(b, _mm256_setzero_si256()), last);
                if FLAT != 0 {
                    ahead.fetch(voxels, _mm256_cvtsi256_si32(b));
                    ahead.fetch(voxels, _mm256_extract_epi32::<7>(b));
                }
                let mask = _mm256_castps_si256(active);
                // SAFETY: `b` lies in 0 ..= last_base, so `b + o` for o in {0, sy, sz,
                // sy + sz} is at most last_base + sy + sz < len - 1, and the 4 bytes read
                // at element `b + o` (scale 2: offsets in 16-bit elements) are elements
                // `b + o` and `b + o + 1` of `data`; all offsets fit in i32
                // (`Path::detect` checked the length). Inactive lanes load nothing
                // (masked gather).
                let gather = |o: __m256i| unsafe {
                    _mm256_mask_i32gather_epi32::<2>(
                        _mm256_setzero_si256(),
                        base_ptr,
                        _mm256_add_epi32(b, o),
                        mask,
                    )
                };
                let lerp_pair = |g: __m256i| {
                    let a = _mm256_cvtepi32_ps(_mm256_and_si256(g, low16));
                    let c = _mm256_cvtepi32_ps(_mm256_srli_epi32::<16>(g));
                    _mm256_fmadd_ps(w[0], _mm256_sub_ps(c, a), a)
                };
                let lerp =
                    |a: __m256, c: __m256, w: __m256| _mm256_fmadd_ps(w, _mm256_sub_ps(c, a), a);
                let c00 = lerp_pair(gather(_mm256_setzero_si256()));
                let value = match FLAT {
                    1 => lerp(c00, lerp_pair(gather(sz)), w[2]),
                    2 => lerp(c00, lerp_pair(gather(sy)), w[1]),
                    _ => {
                        let c10 = lerp_pair(gather(sy));
                        let c01 = lerp_pair(gather(sz));
                        let c11 = lerp_pair(gather(syz));
                        let c0 = lerp(c00, c10, w[1]);
                        let c1 = lerp(c01, c11, w[1]);
                        lerp(c0, c1, w[2])
                    }
                };
                sum = _mm256_add_ps(sum, _mm256_and_ps(value, active));
                s = _mm256_add_ps(s, one);
                flat = _mm256_add_epi32(flat, flat_step);
                for a in (0..3).filter(|&a| FLAT == 0 || a != FLAT) {
                    for q in 0..2 {
                        p[a][q] = _mm256_add_epi64(p[a][q], inc[a][q]);
                    }
                }
            }
            state.p = p;
            state.flat = flat;
            state.s = s;
            state.sum = sum;
        });
        for (h, state) in states[..n].iter().enumerate() {
            let lanes: &mut [f32; 8] = (&mut out[h / 2][8 * (h % 2)..][..8])
                .try_into()
                .expect("8 lanes");
            // SAFETY: `lanes` holds 8 f32, the 32 bytes an unaligned 256-bit store writes.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), state.sum) };
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{
        step_count, take_turns, Fixed, LoopStart, Packet, Prefetch, Voxels, LANES, MAX_GROUP,
        WEIGHT_UNIT,
    };
    use std::arch::x86_64::*;

    /// [`super::sum_packets_on`] with 16-lane AVX-512 gathers, the same scheme as the AVX2 path
    /// (`FLAT` as there), for several packets at once (`starts` and `out` one per packet):
    /// their loops take turns of [`super::TURN_STEPS`] steps each, so that packets of neighbouring
    /// rays read the cache lines one of them has just fetched. Each packet's sums are those
    /// it has traced alone (the same operations in the same order).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn sum_packets<const FLAT: usize>(
        voxels: &Voxels,
        packets: &[Packet],
        starts: &[LoopStart],
        out: &mut [[f32; LANES]],
    ) {
        // SAFETY: each array holds the 16 f32 an unaligned 512-bit load reads.
        let load = |a: &[f32; LANES]| unsafe { _mm512_loadu_ps(a.as_ptr()) };
        // Positions in two registers of 8 lanes of i64 each, at each lane's first sample.
        // SAFETY: lanes `8 h .. 8 h + 8` of a 16-lane array: the 8 i64 a 512-bit load reads.
        let load_i64 =
            |a: &[Fixed; LANES], h: usize| unsafe { _mm512_loadu_epi64(a[8 * h..].as_ptr()) };
        // SAFETY: each array holds the 16 i32 an unaligned 512-bit load reads.
        let load_i32 = |a: &[i32; LANES]| unsafe { _mm512_loadu_epi32(a.as_ptr()) };
        #[derive(Clone, Copy)]
        struct State {
            // Packets with a flat axis: the fractions of the two other axes, their steps, the
            // base index and its step.
            fraction: [__m512i; 2],
            fraction_step: [__m512i; 2],
            base: __m512i,
            base_step: __m512i,
            // Packets without: the positions.
            p: [[__m512i; 2]; 3],
            inc: [[__m512i; 2]; 3],
            s: __m512,
            end: __m512,
            sum: __m512,
            steps: usize,
            ahead: Prefetch,
        }
        let mut states: [State; MAX_GROUP] = [State {
            fraction: [_mm512_setzero_si512(); 2],
            fraction_step: [_mm512_setzero_si512(); 2],
            base: _mm512_setzero_si512(),
            base_step: _mm512_setzero_si512(),
            p: [[_mm512_setzero_si512(); 2]; 3],
            inc: [[_mm512_setzero_si512(); 2]; 3],
            s: _mm512_setzero_ps(),
            end: _mm512_setzero_ps(),
            sum: _mm512_setzero_ps(),
            steps: 0,
            ahead: Prefetch::new::<0>(voxels, &packets[0]),
        }; MAX_GROUP];
        // The two axes other than the flat one.
        let across: [usize; 2] = match FLAT {
            1 => [0, 2],
            2 => [0, 1],
            _ => [0, 0],
        };
        // The low (fraction) halves of 16 lanes' i64, in lane order.
        let fractions = |a: &[Fixed; LANES]| {
            let low: [i32; LANES] = std::array::from_fn(|l| a[l] as i32);
            load_i32(&low)
        };
        // What a carry adds to the base index: the strides of those two axes.
        let carry_stride = across.map(|a| _mm512_set1_epi32([1, voxels.sy, voxels.sz][a] as i32));
        let n = packets.len().min(MAX_GROUP);
        for ((state, packet), start) in states.iter_mut().zip(packets).zip(starts) {
            *state = State {
                fraction: across.map(|a| fractions(&start.first[a])),
                fraction_step: across.map(|a| fractions(&packet.inc[a])),
                base: load_i32(&start.base),
                base_step: load_i32(&start.base_step),
                p: start
                    .first
                    .each_ref()
                    .map(|a| [0, 1].map(|h| load_i64(a, h))),
                inc: packet
                    .inc
                    .each_ref()
                    .map(|a| [0, 1].map(|h| load_i64(a, h))),
                s: load(&packet.begin),
                end: load(&packet.end),
                sum: _mm512_setzero_ps(),
                steps: step_count(packet, 0..LANES),
                ahead: Prefetch::new::<FLAT>(voxels, packet),
            };
        }
        // The whole parts (high halves) and fractions (low halves) of 16 lanes' i64.
        let high = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
        let low = _mm512_sub_epi32(high, _mm512_set1_epi32(1));
        let weight_unit = _mm512_set1_ps(WEIGHT_UNIT);
        let sy = _mm512_set1_epi32(voxels.sy as i32);
        let sz = _mm512_set1_epi32(voxels.sz as i32);
        let syz = _mm512_set1_epi32((voxels.sy + voxels.sz) as i32);
        let last = _mm512_set1_epi32(voxels.last_base() as i32);
        let low16 = _mm512_set1_epi32(0xFFFF);
        let one = _mm512_set1_ps(1.0);
        let base_ptr = voxels.data.as_ptr() as *const i32;
        let mut steps: [usize; MAX_GROUP] = std::array::from_fn(|c| states[c].steps);
        take_turns(&mut steps[..n], |c, turn| {
            let state = &mut states[c];
            let State {
                mut fraction,
                fraction_step,
                mut base,
                base_step,
                mut p,
                inc,
                mut s,
                end,
                mut sum,
                ahead,
                ..
            } = *state;
            for _ in 0..turn {
                let active = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(s, end);
                let weight = |fraction: __m512i| {
                    let top = _mm512_srli_epi32::<8>(fraction);
                    _mm512_mul_ps(_mm512_cvtepi32_ps(top), weight_unit)
                };
                let (b, w) = if FLAT != 0 {
                    let mut w = [_mm512_setzero_ps(); 3];
                    w[across[0]] = weight(fraction[0]);
                    w[across[1]] = weight(fraction[1]);
                    (base, w)
                } else {
                    let cell = p.map(|[p0, p1]| _mm512_permutex2var_epi32(p0, high, p1));
                    let w = p.map(|[p0, p1]| weight(_mm512_permutex2var_epi32(p0, low, p1)));
                    let b = _mm512_add_epi32(
                        cell[0],
                        _mm512_add_epi32(
                            _mm512_mullo_epi32(cell[1], sy),
                            _mm512_mullo_epi32(cell[2], sz),
                        ),
                    );
                    (b, w)
                };
                let b = _mm512_min_epi32(_mm512_max_epi32(b, _mm512_setzero_si512()), last);
                if FLAT != 0 {
                    let lane_0 = _mm512_cvtsi512_si32(b);
                    let lane_15 = _mm_extract_epi32::<3>(_mm512_extracti32x4_epi32::<3>(b));
                    ahead.fetch(voxels, lane_0);
                    ahead.fetch(voxels, lane_15);
                }
                // SAFETY: as in the AVX2 path: `b + o` is at most last_base + sy + sz <
                // len - 1, the 4 bytes at element `b + o` are elements `b + o` and
                // `b + o + 1` of `data`, offsets fit in i32; inactive lanes load nothing.
                let gather = |o: __m512i| unsafe {
                    _mm512_mask_i32gather_epi32::<2>(
                        _mm512_setzero_si512(),
                        active,
                        _mm512_add_epi32(b, o),
                        base_ptr,
                    )
                };
                let lerp_pair = |g: __m512i| {
                    let a = _mm512_cvtepi32_ps(_mm512_and_si512(g, low16));
                    let c = _mm512_cvtepi32_ps(_mm512_srli_epi32::<16>(g));
                    _mm512_fmadd_ps(w[0], _mm512_sub_ps(c, a), a)
                };
                let lerp =
                    |a: __m512, c: __m512, w: __m512| _mm512_fmadd_ps(w, _mm512_sub_ps(c, a), a);
                let c00 = lerp_pair(gather(_mm512_setzero_si512()));
                let value = match FLAT {
                    1 => lerp(c00, lerp_pair(gather(sz)), w[2]),
                    2 => lerp(c00, lerp_pair(gather(sy)), w[1]),
                    _ => {
                        let c10 = lerp_pair(gather(sy));
                        let c01 = lerp_pair(gather(sz));
                        let c11 = lerp_pair(gather(syz));
                        let c0 = lerp(c00, c10, w[1]);
                        let c1 = lerp(c01, c11, w[1]);
                        lerp(c0, c1, w[2])
                    }
                };
                sum = _mm512_mask_add_ps(sum, active, sum, value);
                s = _mm512_add_ps(s, one);
                if FLAT != 0 {
                    // A fraction that wraps around carries one voxel into its axis.
                    let mut carry = [0; 2];
                    for q in 0..2 {
                        fraction[q] = _mm512_add_epi32(fraction[q], fraction_step[q]);
                        carry[q] = _mm512_cmplt_epu32_mask(fraction[q], fraction_step[q]);
                    }
                    base = _mm512_add_epi32(base, base_step);
                    base = _mm512_mask_add_epi32(base, carry[0], base, carry_stride[0]);
                    base = _mm512_mask_add_epi32(base, carry[1], base, carry_stride[1]);
                } else {
                    for a in 0..3 {
                        for h in 0..2 {
                            p[a][h] = _mm512_add_epi64(p[a][h], inc[a][h]);
                        }
                    }
                }
            }
            state.fraction = fraction;
            state.base = base;
            state.p = p;
            state.s = s;
            state.sum = sum;
        });
        for (state, out) in states[..n].iter().zip(out) {
            // SAFETY: `out` holds 16 f32, the 64 bytes an unaligned 512-bit store writes.
            unsafe { _mm512_storeu_ps(out.as_mut_ptr(), state.sum) };
        }
    }
}

#[cfg(test)]
// Lanes and axes are indices into several arrays at once.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    /// A packet of random rays through a random 16-bit volume, some ending outside it.
    fn random_case(seed: u64) -> (Vec<u16>, [usize; 3], Packet) {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        let dims = [19, 13, 11];
        let data: Vec<u16> = (0..dims.iter().product::<usize>())
            .map(|_| next() as u16)
            .collect();
        let mut p = Packet::default();
        let unit = |n: u32| n as f32 / u32::MAX as f32 * 2.0;
        for l in 0..LANES {
            for a in 0..3 {
                p.start[a][l] =
                    to_fixed((1.0 + unit(next()) * (dims[a] as f32 - 3.0) * 0.5) as f64);
                p.inc[a][l] = to_fixed(((unit(next()) - 0.5) * 0.3) as f64);
            }
            p.begin[l] = (next() % 5) as f32;
            p.end[l] = p.begin[l] + (next() % 60) as f32;
        }
        (data, dims, p)
    }

    /// Makes `axis` (if any) the packet's flat axis: whole positions on it, stepping by whole
    /// voxels (the marcher's slabs of one voxel).
    fn make_flat(packet: &mut Packet, axis: Option<usize>) {
        let Some(axis) = axis else { return };
        for l in 0..LANES {
            packet.start[axis][l] = to_fixed(from_fixed(packet.start[axis][l]).floor());
            packet.inc[axis][l] = to_fixed(if l % 2 == 0 { 1.0 } else { -1.0 });
            // Stay within the axis's voxels, through the clamp when not.
            packet.end[l] = packet.end[l].min(packet.begin[l] + 8.0);
        }
        packet.flat_axis = Some(axis);
    }

    /// Packets traced together (taking turns in one loop) get, on every path, each the sums
    /// it gets alone, to the bit, and the scalar loop's to float rounding, whatever the
    /// group's size and however their lengths differ (some lanes take many turns).
    #[test]
    fn packets_traced_together_get_their_own_sums() {
        let (data, dims, _) = random_case(100);
        let voxels = Voxels {
            data: &data,
            sy: dims[0],
            sz: dims[0] * dims[1],
        };
        for (case, axis) in [None, Some(1), Some(2)].into_iter().enumerate() {
            let packets: Vec<Packet> = (0..MAX_GROUP as u64)
                .map(|c| {
                    let mut packet = random_case(200 + 10 * case as u64 + c).2;
                    make_flat(&mut packet, axis);
                    packet
                })
                .collect();
            for path in Path::available(&voxels) {
                let alone: Vec<[f32; LANES]> = packets
                    .iter()
                    .map(|p| sum_packet_on(path, &voxels, p))
                    .collect();
                for n in 1..=MAX_GROUP {
                    let mut together = vec![[0.0f32; LANES]; n];
                    sum_packets_on(path, &voxels, &packets[..n], &mut together);
                    for (c, (a, b)) in alone.iter().zip(&together).enumerate() {
                        let plain = sum_packet_scalar(&voxels, &packets[c]);
                        for l in 0..LANES {
                            let tolerance = 1e-5 * plain[l].abs().max(1.0);
                            assert!(
                                (b[l] - plain[l]).abs() <= tolerance,
                                "{} axis {axis:?}: packet {c} of {n}, lane {l}: {} vs {}",
                                path.name(),
                                b[l],
                                plain[l]
                            );
                        }
                        assert_eq!(
                            a.map(f32::to_bits),
                            b.map(f32::to_bits),
                            "{} axis {axis:?}: packet {c} of {n}",
                            path.name()
                        );
                    }
                }
            }
        }
    }

    /// Every path this CPU runs (on an AVX-512 machine: AVX-512, AVX2 and scalar) gives the
    /// scalar path's sums to float rounding, with and without a flat axis (positions whole
    /// on `j` or `k`, stepping by whole voxels: the marcher's slabs of one voxel).
    #[test]
    fn simd_and_scalar_packets_agree() {
        for seed in 0..150 {
            let (data, dims, mut packet) = random_case(seed);
            make_flat(&mut packet, [None, Some(1), Some(2)][seed as usize % 3]);
            let voxels = Voxels {
                data: &data,
                sy: dims[0],
                sz: dims[0] * dims[1],
            };
            let plain = sum_packet_scalar(&voxels, &packet);
            for path in Path::available(&voxels) {
                let fast = sum_packet_on(path, &voxels, &packet);
                for l in 0..LANES {
                    let tolerance = 1e-5 * plain[l].abs().max(1.0);
                    assert!(
                        (fast[l] - plain[l]).abs() <= tolerance,
                        "{} seed {seed} lane {l}: {} vs {}",
                        path.name(),
                        fast[l],
                        plain[l]
                    );
                }
            }
        }
    }

    /// The scalar path against trilinear interpolation written out from its definition, in
    /// f64, inside the volume.
    #[test]
    fn scalar_packet_is_trilinear_interpolation() {
        let (data, dims, mut packet) = random_case(7);
        let value = |i: usize, j: usize, k: usize| data[i + dims[0] * (j + dims[1] * k)] as f64;
        for l in 0..LANES {
            // Keep every sample inside: start in the middle, short rays.
            packet.end[l] = packet.begin[l] + 3.0;
        }
        let voxels = Voxels {
            data: &data,
            sy: dims[0],
            sz: dims[0] * dims[1],
        };
        let sums = sum_packet_scalar(&voxels, &packet);
        for l in 0..LANES {
            let mut expected = 0.0;
            let mut s = packet.begin[l];
            while s < packet.end[l] {
                let p: [f64; 3] = std::array::from_fn(|a| {
                    from_fixed(fixed_at(packet.start[a][l], packet.inc[a][l], s as i64))
                });
                let c = p.map(|x| x.floor() as usize);
                let w = [0, 1, 2].map(|a| p[a] - c[a] as f64);
                for (di, dj, dk) in (0..8).map(|n| (n & 1, (n >> 1) & 1, n >> 2)) {
                    let weight = |d: usize, w: f64| if d == 1 { w } else { 1.0 - w };
                    expected += weight(di, w[0])
                        * weight(dj, w[1])
                        * weight(dk, w[2])
                        * value(c[0] + di, c[1] + dj, c[2] + dk);
                }
                s += 1.0;
            }
            assert!(
                (sums[l] as f64 - expected).abs() <= 1e-5 * expected.max(1.0),
                "lane {l}: {} vs {expected}",
                sums[l]
            );
        }
    }

    #[test]
    fn positions_outside_the_volume_read_inside_it() {
        let data = vec![7u16; 4 * 4 * 4];
        let voxels = Voxels {
            data: &data,
            sy: 4,
            sz: 16,
        };
        let mut packet = Packet::default();
        // Far outside, saturated (1e12 voxels), NaN (0), and steps that wrap around.
        let far = [1e9, -1e9, 1e12, f64::NAN].map(to_fixed);
        for l in 0..LANES {
            for a in 0..3 {
                packet.start[a][l] = far[(l + a) % 4];
                packet.inc[a][l] = [0, i64::MAX / 3, i64::MIN / 5][(l + 2 * a) % 3];
            }
            packet.end[l] = 2.0;
        }
        // Every clamped read is a 7: two samples of 7 per lane on every path (and no read
        // outside the slice).
        let paths = Path::available(&voxels);
        for sums in paths.iter().map(|&p| sum_packet_on(p, &voxels, &packet)) {
            for (l, sum) in sums.iter().enumerate() {
                assert_eq!(*sum, 14.0, "lane {l}");
            }
        }
    }
}
