//! The marcher's packet loop with 16-lane AVX-512 gathers.

use super::{
    axes_across, step_count, take_turns, Fixed, LoopStart, Packet, Prefetch, Voxels, LANES,
    MAX_GROUP, WEIGHT_UNIT,
};
use std::arch::x86_64::*;

/// [`super::sum_packets_on`] with 16-lane AVX-512 gathers, the same scheme as the AVX2 path
/// (`FLAT` as there), for several packets at once (`starts` and `out` one per packet):
/// their loops take turns of [`super::TURN_STEPS`] steps each, so that packets of neighbouring
/// rays read the cache lines one of them has just fetched. Each packet's sums are those
/// it has traced alone (the same operations in the same order).
#[target_feature(enable = "avx512f")]
#[allow(
    clippy::too_many_lines,
    reason = "a SIMD kernel: one loop whose registers stay live across it (ARCHITECTURE.md)"
)]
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
    let across = axes_across(FLAT);
    // What a carry adds to the base index: the strides of those two axes.
    let carry_stride = across.map(|a| _mm512_set1_epi32([1, voxels.sy, voxels.sz][a] as i32));
    let n = packets.len().min(MAX_GROUP);
    for ((state, packet), start) in states.iter_mut().zip(packets).zip(starts) {
        *state = State {
            fraction: across.map(|a| load_i32(&start.fraction[a])),
            fraction_step: across.map(|a| load_i32(&start.fraction_step[a])),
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
            let lerp = |a: __m512, c: __m512, w: __m512| _mm512_fmadd_ps(w, _mm512_sub_ps(c, a), a);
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
