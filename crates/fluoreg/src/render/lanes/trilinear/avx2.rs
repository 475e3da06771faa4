//! The marcher's packet loop with 8-lane AVX2 gathers.

use super::{
    axes_across, step_count, take_turns, Fixed, LoopStart, Packet, Prefetch, Voxels, LANES,
    MAX_GROUP, WEIGHT_UNIT,
};
use crate::render::lanes::{lane_indices, read_eight};
use std::arch::x86_64::*;

/// [`super::sum_packets_on`] with 8-lane AVX2 gathers, each packet as two halves of 8
/// lanes (`starts` and `out` one per packet). Each trilinear sample reads its eight
/// corners as four 32-bit gathers: a 32-bit load at a 16-bit element's address holds the
/// element and its `+x` neighbour. The halves' loops take turns of [`super::TURN_STEPS`] steps,
/// as in the AVX-512 path; each half's sums are those it gets alone.
///
/// `FLAT` (1 or 2; 0 for none) is the packets' flat axis ([`Packet::flat_axis`]): its
/// corners are not read (their weight is 0, and `fma(0, c - a, a)` is `a` exactly), and,
/// as in the AVX-512 loop, such packets step their base index and the two other axes'
/// 32-bit fractions (a carry out of a fraction adds its axis's stride) instead of splitting
/// 64-bit positions and multiplying by strides each sample: the same index and weights,
/// from a shorter chain of dependent operations (1.2 x faster on AMD's Zen 2).
/// `LOADS` reads each gather's values with scalar loads instead ([`InnerLoop::Avx2Loads`]; the
/// same values, so the same sums).
///
/// [`InnerLoop::Avx2Loads`]: crate::render::lanes::InnerLoop::Avx2Loads
#[target_feature(enable = "avx2,fma")]
#[allow(
    clippy::too_many_lines,
    reason = "a SIMD kernel: one loop whose registers stay live across it (ARCHITECTURE.md)"
)]
pub(super) unsafe fn sum_packets<const FLAT: usize, const LOADS: bool>(
    voxels: &Voxels,
    packets: &[Packet],
    starts: &[LoopStart],
    out: &mut [[f32; LANES]],
) {
    #[derive(Clone, Copy)]
    struct State {
        // Packets with a flat axis: the fractions of the two other axes offset by 2^31
        // (so that a signed compare finds their carries), their steps, the steps offset
        // likewise, the base index and its step (the AVX-512 loop's scheme).
        fraction: [__m256i; 2],
        fraction_step: [__m256i; 2],
        carry_below: [__m256i; 2],
        base: __m256i,
        base_step: __m256i,
        // Packets without: the positions.
        p: [[__m256i; 2]; 3],
        inc: [[__m256i; 2]; 3],
        s: __m256,
        end: __m256,
        sum: __m256,
        steps: usize,
        ahead: Prefetch,
    }
    let zero = _mm256_setzero_si256();
    let mut states = [State {
        fraction: [zero; 2],
        fraction_step: [zero; 2],
        carry_below: [zero; 2],
        base: zero,
        base_step: zero,
        p: [[zero; 2]; 3],
        inc: [[zero; 2]; 3],
        s: _mm256_setzero_ps(),
        end: _mm256_setzero_ps(),
        sum: _mm256_setzero_ps(),
        steps: 0,
        ahead: Prefetch::new::<0>(voxels, &packets[0]),
    }; 2 * MAX_GROUP];
    let across = axes_across(FLAT);
    let offset = _mm256_set1_epi32(i32::MIN);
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
        let fraction_step = across.map(|a| load_i32(&start.fraction_step[a]));
        *state = State {
            fraction: across.map(|a| _mm256_xor_si256(load_i32(&start.fraction[a]), offset)),
            fraction_step,
            carry_below: fraction_step.map(|step| _mm256_xor_si256(step, offset)),
            base: load_i32(&start.base),
            base_step: load_i32(&start.base_step),
            p: start
                .first
                .each_ref()
                .map(|a| [0, 1].map(|q| load_i64(a, q))),
            inc: packet
                .inc
                .each_ref()
                .map(|a| [0, 1].map(|q| load_i64(a, q))),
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
    let half_weight = _mm256_set1_ps(0.5);
    // What a carry adds to the base index: the strides of the two axes across.
    let carry_stride = across.map(|a| _mm256_set1_epi32([1, voxels.sy, voxels.sz][a] as i32));
    let sy = _mm256_set1_epi32(voxels.sy as i32);
    let sz = _mm256_set1_epi32(voxels.sz as i32);
    let last = _mm256_set1_epi32(voxels.last_base() as i32);
    let low16 = _mm256_set1_epi32(0xFFFF);
    let one = _mm256_set1_ps(1.0);
    let base_ptr = voxels.data.as_ptr() as *const i32;
    let mut steps: [usize; 2 * MAX_GROUP] = std::array::from_fn(|c| states[c].steps);
    take_turns(&mut steps[..n], |c, turn| {
        let state = &mut states[c];
        let State {
            mut fraction,
            fraction_step,
            carry_below,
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
            let active = _mm256_cmp_ps::<_CMP_LT_OQ>(s, end);
            let (b, w) = if FLAT != 0 {
                // The weight of a fraction f offset by 2^31: ((f >> 8) - 2^23) 2^-24 + 0.5
                // is (f >> 8) 2^-24 exactly, the other loops' weight.
                let weight = |fraction: __m256i| {
                    let top = _mm256_cvtepi32_ps(_mm256_srai_epi32::<8>(fraction));
                    _mm256_fmadd_ps(top, weight_unit, half_weight)
                };
                let mut w = [_mm256_setzero_ps(); 3];
                w[across[0]] = weight(fraction[0]);
                w[across[1]] = weight(fraction[1]);
                (base, w)
            } else {
                let i = p.map(|p| halves(p, true));
                let w = p.map(|p| {
                    let top = _mm256_srli_epi32::<8>(halves(p, false));
                    _mm256_mul_ps(_mm256_cvtepi32_ps(top), weight_unit)
                });
                let b = _mm256_add_epi32(
                    i[0],
                    _mm256_add_epi32(_mm256_mullo_epi32(i[1], sy), _mm256_mullo_epi32(i[2], sz)),
                );
                (b, w)
            };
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
            // (`InnerLoop::detect` checked the length); the loads' pointer to element `o`
            // is then inside `data` too. Inactive lanes load nothing (masked gather)
            // or a voxel inside the slice (loads; their values are masked out of the
            // sum below).
            // The loads share one store of the indices, each read's offset added to the
            // pointer (`b + o` elements from the start either way).
            let at = if LOADS { lane_indices(b) } else { [0; 8] };
            let gather = |o: usize| unsafe {
                if LOADS {
                    read_eight::<2>(voxels.data.as_ptr().add(o).cast(), &at)
                } else {
                    _mm256_mask_i32gather_epi32::<2>(
                        _mm256_setzero_si256(),
                        base_ptr,
                        _mm256_add_epi32(b, _mm256_set1_epi32(o as i32)),
                        mask,
                    )
                }
            };
            // `c - a` as an integer difference, converted: the same value as the
            // difference of the converted pair (both exact below 2^17), one operation
            // fewer between the read and the multiply.
            let lerp_pair = |g: __m256i| {
                let low = _mm256_and_si256(g, low16);
                let a = _mm256_cvtepi32_ps(low);
                let c_a = _mm256_cvtepi32_ps(_mm256_sub_epi32(_mm256_srli_epi32::<16>(g), low));
                _mm256_fmadd_ps(w[0], c_a, a)
            };
            let lerp = |a: __m256, c: __m256, w: __m256| _mm256_fmadd_ps(w, _mm256_sub_ps(c, a), a);
            let c00 = lerp_pair(gather(0));
            let value = match FLAT {
                1 => lerp(c00, lerp_pair(gather(voxels.sz)), w[2]),
                2 => lerp(c00, lerp_pair(gather(voxels.sy)), w[1]),
                _ => {
                    let c10 = lerp_pair(gather(voxels.sy));
                    let c01 = lerp_pair(gather(voxels.sz));
                    let c11 = lerp_pair(gather(voxels.sy + voxels.sz));
                    let c0 = lerp(c00, c10, w[1]);
                    let c1 = lerp(c01, c11, w[1]);
                    lerp(c0, c1, w[2])
                }
            };
            sum = _mm256_add_ps(sum, _mm256_and_ps(value, active));
            s = _mm256_add_ps(s, one);
            if FLAT != 0 {
                // A fraction that wraps around carries one voxel into its axis: offset by
                // 2^31, the new fraction is below its offset step (signed).
                base = _mm256_add_epi32(base, base_step);
                for q in 0..2 {
                    fraction[q] = _mm256_add_epi32(fraction[q], fraction_step[q]);
                    let carry = _mm256_cmpgt_epi32(carry_below[q], fraction[q]);
                    base = _mm256_add_epi32(base, _mm256_and_si256(carry, carry_stride[q]));
                }
            } else {
                for a in 0..3 {
                    for q in 0..2 {
                        p[a][q] = _mm256_add_epi64(p[a][q], inc[a][q]);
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
    for (h, state) in states[..n].iter().enumerate() {
        let lanes: &mut [f32; 8] = (&mut out[h / 2][8 * (h % 2)..][..8])
            .try_into()
            .expect("8 lanes");
        // SAFETY: `lanes` holds 8 f32, the 32 bytes an unaligned 256-bit store writes.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), state.sum) };
    }
}
