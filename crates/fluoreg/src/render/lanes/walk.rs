//! Siddon's packets: [`WALK_LANES`] exact walks through the voxels with their crossing
//! parameters in 32-bit fixed point, as one register of 16 lanes of AVX-512, two of 8 of
//! AVX2, or one lane at a time.

use super::InnerLoop;

/// Rays per Siddon packet: one AVX-512 register of i32, two AVX2 registers.
pub(crate) const WALK_LANES: usize = 16;

/// The fixed-point length of every lane's walk: a lane's parameter runs from 0 where its
/// walk starts to at most `WALK_UNITS` where it ends (2^30: the sum of two such values, a
/// crossing below the end plus a step clamped to it, fits in an i32).
pub(crate) const WALK_UNITS: i32 = 1 << 30;

/// [`WALK_LANES`] Siddon walks where they start ([`crate::render::siddon`]'s `walk_start`),
/// each lane's ray parameter `t` in its own fixed point: `u = (t - t_start) * scale`, a whole
/// number, 0 at the walk's start and `end` at its end (at most [`WALK_UNITS`]). Lane `l` starts
/// in voxel `n[l]` (linear index); per axis it keeps the next face crossing `u_next`, the
/// crossing step `u_delta` and the signed voxel stride. A lane with `end == 0` is empty.
///
/// Integers make the walk exact: the `m`-th crossing on an axis is `u_next + m u_delta`
/// to the unit, whatever path computes it, so the set-up can lower `end` to the crossing
/// where the ray would leave the volume on any axis, and no step is ever taken past it
/// (the f64 walk counts the voxels left per axis for that; here it costs nothing per step).
/// A unit is `2^-30` of the walk (below 1e-6 mm for a 1 m ray), so a DRR moves smoothly as
/// the pose moves.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct WalkPacket {
    pub end: [i32; WALK_LANES],
    pub u_next: [[i32; WALK_LANES]; 3],
    pub u_delta: [[i32; WALK_LANES]; 3],
    pub n: [i32; WALK_LANES],
    pub stride: [[i32; WALK_LANES]; 3],
}

/// Per lane, `sum over the voxels crossed of mu * (length in units)` of `packet` in `data`
/// (multiply by the ray's length per unit for the line integral), summed in f32: each step
/// goes to the nearest face crossing until the end, every axis crossing there stepping at
/// once (where the f64 walk crosses an edge or a corner one axis at a time, with visits of
/// zero length that add nothing). Per step: a gather, three mins for the nearest crossing,
/// compares for the axes that step and the lanes that go on, masked adds; no blends. By `path`
/// (AVX-512: 16 lanes at once; AVX2: twice 8) when this CPU runs it for `data`, else the
/// scalar path; every path gives the same sums to the bit (the same integer walk, the same
/// f32 products and sums in the same order).
pub(crate) fn walk_packet_on(
    path: InnerLoop,
    data: &[f32],
    packet: &WalkPacket,
) -> [f32; WALK_LANES] {
    #[cfg(target_arch = "x86_64")]
    {
        if path == InnerLoop::Avx512 && path.walks_here(data.len()) {
            // SAFETY: the CPU has AVX-512F (`walks_here`), the requirement of the
            // `#[target_feature(enable = "avx512f")]` function beyond its own arguments.
            return unsafe { avx512::walk_packet(data, packet) };
        }
        if matches!(path, InnerLoop::Avx2 | InnerLoop::Avx2Loads) && path.walks_here(data.len()) {
            let mut out = [0.0f32; WALK_LANES];
            for half in [0, WALK_LANES / 2] {
                // SAFETY: the CPU has AVX2 (`walks_here`).
                let sums = unsafe {
                    if path == InnerLoop::Avx2Loads {
                        avx2::walk_half::<true>(data, packet, half)
                    } else {
                        avx2::walk_half::<false>(data, packet, half)
                    }
                };
                out[half..half + WALK_LANES / 2].copy_from_slice(&sums);
            }
            return out;
        }
    }
    let _ = path;
    walk_packet_scalar(data, packet)
}

/// [`walk_packet_on`] one lane at a time.
fn walk_packet_scalar(data: &[f32], packet: &WalkPacket) -> [f32; WALK_LANES] {
    let last = data.len().saturating_sub(1);
    let mut sums = [0.0f32; WALK_LANES];
    for (l, sum) in sums.iter_mut().enumerate() {
        let (mut u, end) = (0i32, packet.end[l]);
        let mut u_next = [0, 1, 2].map(|a| packet.u_next[a][l]);
        let mut n = packet.n[l];
        while u < end {
            let value = data[(n.max(0) as usize).min(last)];
            let um = u_next[0].min(u_next[1]).min(u_next[2]);
            *sum += value * (um.min(end) - u) as f32;
            if um >= end {
                break;
            }
            u = um;
            for (a, next) in u_next.iter_mut().enumerate() {
                if *next == um {
                    n = n.wrapping_add(packet.stride[a][l]);
                    *next += packet.u_delta[a][l];
                }
            }
        }
    }
    sums
}

/// Voxels ahead that the SIMD walks prefetch: [`WALK_PREFETCH_STEPS`] voxels along the axis
/// that lane `half` of `packet` crosses most often (its smallest crossing step), as a signed
/// offset in voxels. A walk's voxels on consecutive planes are a row or a slice apart, further
/// than the hardware prefetchers look, so each read waited for its cache line.
#[cfg(target_arch = "x86_64")]
fn prefetch_offset(packet: &WalkPacket, half: usize) -> isize {
    let axis = (0..3)
        .min_by_key(|&a| packet.u_delta[a][half].max(0) as u32)
        .unwrap_or(0);
    WALK_PREFETCH_STEPS * packet.stride[axis][half] as isize
}

/// See [`prefetch_offset`].
#[cfg(target_arch = "x86_64")]
const WALK_PREFETCH_STEPS: isize = 8;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{WalkPacket, WALK_LANES};
    use crate::render::lanes::{lane_indices, read_eight};
    use std::arch::x86_64::*;

    /// [`super::walk_packet_on`] for lanes `half .. half + 8` with 8 lanes of i32: the
    /// AVX-512 walk's steps with vector masks in place of mask registers. `LOADS` reads
    /// the voxels with scalar loads instead of a gather (`InnerLoop::Avx2Loads`; the same values).
    /// Each step prefetches the voxels of lanes 0 and 7 [`super::WALK_PREFETCH_STEPS`] voxels
    /// on along their main axis ([`super::prefetch_offset`]; on Zen 2 1.4 x at 256^2, 1.1 x
    /// at 512^2, chest CT; 4, 16 and 32 voxels ahead were slower).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn walk_half<const LOADS: bool>(
        data: &[f32],
        packet: &WalkPacket,
        half: usize,
    ) -> [f32; 8] {
        // SAFETY: lanes `half .. half + 8` of a 16-lane array: the 32 bytes a 256-bit load
        // reads (`half` is 0 or 8).
        let load = |a: &[i32; WALK_LANES]| unsafe {
            _mm256_loadu_si256(a[half..half + 8].as_ptr().cast())
        };
        let end = load(&packet.end);
        let [mut ux, mut uy, mut uz] = packet.u_next.each_ref().map(load);
        let [dx, dy, dz] = packet.u_delta.each_ref().map(load);
        let [sx, sy, sz] = packet.stride.each_ref().map(load);
        let mut n = load(&packet.n);
        let mut u = _mm256_setzero_si256();
        let ahead = super::prefetch_offset(packet, half);
        let last = _mm256_set1_epi32(data.len() as i32 - 1);
        let zero = _mm256_setzero_si256();
        let mut sum = _mm256_setzero_ps();
        let mut active = _mm256_cmpgt_epi32(end, u);
        while _mm256_movemask_epi8(active) != 0 {
            let index = _mm256_min_epi32(_mm256_max_epi32(n, zero), last);
            for lane in [
                _mm256_cvtsi256_si32(index),
                _mm256_extract_epi32::<7>(index),
            ] {
                // `wrapping_offset`: the address may lie outside the slice; it is never
                // dereferenced.
                let at = data.as_ptr().wrapping_offset(lane as isize + ahead);
                // A hint: it reads nothing into the program and cannot fault.
                _mm_prefetch::<_MM_HINT_T0>(at.cast());
            }
            // SAFETY: `index` lies in 0 ..= len - 1 (clamped just above; `walks_here` keeps
            // len - 1 within i32, and an empty slice has no lane to walk: `Siddon` never
            // builds one), so each 4-byte load is one element of `data`; inactive lanes load
            // nothing (masked gather) or an element of `data` (loads; masked out of the sum
            // below).
            let value = unsafe {
                if LOADS {
                    _mm256_castsi256_ps(read_eight::<4>(data.as_ptr().cast(), &lane_indices(index)))
                } else {
                    _mm256_mask_i32gather_ps::<4>(
                        _mm256_setzero_ps(),
                        data.as_ptr(),
                        index,
                        _mm256_castsi256_ps(active),
                    )
                }
            };
            let um = _mm256_min_epi32(_mm256_min_epi32(ux, uy), uz);
            // Not fused: the scalar path's rounding.
            let length = _mm256_cvtepi32_ps(_mm256_sub_epi32(_mm256_min_epi32(um, end), u));
            let add = _mm256_mul_ps(value, length);
            sum = _mm256_add_ps(sum, _mm256_and_ps(add, _mm256_castsi256_ps(active)));
            let go = _mm256_and_si256(active, _mm256_cmpgt_epi32(end, um));
            u = um;
            let (gx, gy, gz) = (
                _mm256_and_si256(go, _mm256_cmpeq_epi32(ux, um)),
                _mm256_and_si256(go, _mm256_cmpeq_epi32(uy, um)),
                _mm256_and_si256(go, _mm256_cmpeq_epi32(uz, um)),
            );
            ux = _mm256_add_epi32(ux, _mm256_and_si256(dx, gx));
            uy = _mm256_add_epi32(uy, _mm256_and_si256(dy, gy));
            uz = _mm256_add_epi32(uz, _mm256_and_si256(dz, gz));
            n = _mm256_add_epi32(n, _mm256_and_si256(sx, gx));
            n = _mm256_add_epi32(n, _mm256_and_si256(sy, gy));
            n = _mm256_add_epi32(n, _mm256_and_si256(sz, gz));
            active = go;
        }
        let mut out = [0.0f32; 8];
        // SAFETY: `out` holds 8 f32, the 32 bytes an unaligned 256-bit store writes.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum) };
        out
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{WalkPacket, WALK_LANES};
    use std::arch::x86_64::*;

    /// [`super::walk_packet_on`] with one register of 16 lanes of i32: every lane takes its
    /// own nearest crossing each step (mask registers and masked adds), until every lane has
    /// reached its end. The chain from one step to the next is short (two mins, a compare,
    /// a masked add); the time goes to the gather.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn walk_packet(data: &[f32], packet: &WalkPacket) -> [f32; WALK_LANES] {
        // SAFETY: each array holds the 16 i32 a 512-bit load reads.
        let load = |a: &[i32; WALK_LANES]| unsafe { _mm512_loadu_epi32(a.as_ptr()) };
        let end = load(&packet.end);
        let [mut ux, mut uy, mut uz] = packet.u_next.each_ref().map(load);
        let [dx, dy, dz] = packet.u_delta.each_ref().map(load);
        let [sx, sy, sz] = packet.stride.each_ref().map(load);
        let mut n = load(&packet.n);
        let mut u = _mm512_setzero_si512();
        let last = _mm512_set1_epi32(data.len() as i32 - 1);
        let zero = _mm512_setzero_si512();
        let mut sum = _mm512_setzero_ps();
        let mut active = _mm512_cmplt_epi32_mask(u, end);
        while active != 0 {
            let index = _mm512_min_epi32(_mm512_max_epi32(n, zero), last);
            // SAFETY: `index` lies in 0 ..= len - 1 (clamped just above; `walks_here` keeps
            // len - 1 within i32, and an empty slice has no lane to walk: `Siddon` never
            // builds one), so each 4-byte load is one element of `data`; inactive lanes load
            // nothing.
            let value = unsafe {
                _mm512_mask_i32gather_ps::<4>(
                    _mm512_setzero_ps(),
                    active,
                    index,
                    data.as_ptr().cast(),
                )
            };
            let um = _mm512_min_epi32(_mm512_min_epi32(ux, uy), uz);
            // Not fused: the scalar path's rounding.
            let length = _mm512_cvtepi32_ps(_mm512_sub_epi32(_mm512_min_epi32(um, end), u));
            sum = _mm512_mask_add_ps(sum, active, sum, _mm512_mul_ps(value, length));
            let go = _mm512_mask_cmplt_epi32_mask(active, um, end);
            u = um;
            let gx = _mm512_mask_cmpeq_epi32_mask(go, ux, um);
            let gy = _mm512_mask_cmpeq_epi32_mask(go, uy, um);
            let gz = _mm512_mask_cmpeq_epi32_mask(go, uz, um);
            ux = _mm512_mask_add_epi32(ux, gx, ux, dx);
            uy = _mm512_mask_add_epi32(uy, gy, uy, dy);
            uz = _mm512_mask_add_epi32(uz, gz, uz, dz);
            n = _mm512_mask_add_epi32(n, gx, n, sx);
            n = _mm512_mask_add_epi32(n, gy, n, sy);
            n = _mm512_mask_add_epi32(n, gz, n, sz);
            active = go;
        }
        let mut out = [0.0f32; WALK_LANES];
        // SAFETY: `out` holds 16 f32, the 64 bytes an unaligned 512-bit store writes.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), sum) };
        out
    }
}
