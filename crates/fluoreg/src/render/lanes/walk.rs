//! Siddon's packets: [`WALK_LANES`] exact walks through the voxels, as two interleaved
//! registers of 8 lanes of AVX-512, four times 4 of AVX2, or one lane at a time.

use super::Path;

/// Rays per Siddon packet: two AVX-512 registers of f64.
pub(crate) const WALK_LANES: usize = 16;

/// [`WALK_LANES`] Siddon walks where they start ([`crate::render::siddon`]'s `walk_start`), in the
/// face coordinates of the volume: lane `l` is at parameter `t[l]` in voxel `n[l]` (linear
/// index) and ends at `t1[l]`; per axis the next crossing, the crossing step, the signed
/// voxel stride and the voxels left. A lane with `t >= t1` is empty.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct WalkPacket {
    pub t: [f64; WALK_LANES],
    pub t1: [f64; WALK_LANES],
    pub t_next: [[f64; WALK_LANES]; 3],
    pub t_delta: [[f64; WALK_LANES]; 3],
    pub n: [i64; WALK_LANES],
    pub stride: [[i64; WALK_LANES]; 3],
    pub left: [[i64; WALK_LANES]; 3],
}

/// Per lane, `sum over the voxels crossed of mu * (parameter length)` of `packet` in `data`
/// (multiply by the ray's length in mm for the line integral): each step goes to the
/// nearest face crossing (ties: x, then y, then z) until the exit or the volume's edge.
/// By `path` (AVX-512: twice 8 lanes at once; AVX2: four times 4) when this CPU runs it,
/// else the scalar path.
pub(crate) fn walk_packet_on(path: Path, data: &[f32], packet: &WalkPacket) -> [f64; WALK_LANES] {
    #[cfg(target_arch = "x86_64")]
    {
        if path == Path::Avx512 && path.walks_here() {
            // SAFETY: the CPU has AVX-512F (`walks_here`), the requirement of the
            // `#[target_feature(enable = "avx512f")]` function beyond its own arguments.
            return unsafe { avx512::walk_packet(data, packet) };
        }
        if path == Path::Avx2 && path.walks_here() {
            let mut out = [0.0f64; WALK_LANES];
            for half in (0..WALK_LANES).step_by(4) {
                // SAFETY: the CPU has AVX2 (`walks_here`).
                let sums = unsafe { avx2::walk_half(data, packet, half) };
                out[half..half + 4].copy_from_slice(&sums);
            }
            return out;
        }
    }
    let _ = path;
    walk_packet_scalar(data, packet)
}

/// [`walk_packet_on`] one lane at a time.
fn walk_packet_scalar(data: &[f32], packet: &WalkPacket) -> [f64; WALK_LANES] {
    let last = data.len() as i64 - 1;
    let mut sums = [0.0f64; WALK_LANES];
    for (l, sum) in sums.iter_mut().enumerate() {
        let (mut t, t1) = (packet.t[l], packet.t1[l]);
        let mut t_next = [0, 1, 2].map(|a| packet.t_next[a][l]);
        let mut left = [0, 1, 2].map(|a| packet.left[a][l]);
        let mut n = packet.n[l];
        while t < t1 {
            let value = data[n.clamp(0, last.max(0)) as usize] as f64;
            let [tx, ty, tz] = t_next;
            let a = if tx <= ty && tx <= tz {
                0
            } else if ty <= tz {
                1
            } else {
                2
            };
            let tm = t_next[a];
            if tm >= t1 || left[a] == 0 {
                *sum += value * (t1.min(tm) - t);
                break;
            }
            *sum += value * (tm - t);
            t = tm;
            left[a] -= 1;
            n += packet.stride[a][l];
            t_next[a] += packet.t_delta[a][l];
        }
    }
    sums
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{WalkPacket, WALK_LANES};
    use std::arch::x86_64::*;

    /// [`super::walk_packet_on`] for lanes `half .. half + 4` with 4 lanes of f64: the
    /// AVX-512 walk's steps with vector masks and blends in place of mask registers.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn walk_half(data: &[f32], packet: &WalkPacket, half: usize) -> [f64; 4] {
        let lanes =
            |a: &[f64; WALK_LANES]| -> [f64; 4] { a[half..half + 4].try_into().expect("4") };
        let lanes_i =
            |a: &[i64; WALK_LANES]| -> [i64; 4] { a[half..half + 4].try_into().expect("4") };
        // SAFETY: each array holds the 4 f64 (or i64) a 256-bit load reads.
        let load = |a: &[f64; WALK_LANES]| unsafe { _mm256_loadu_pd(lanes(a).as_ptr()) };
        let load_i =
            |a: &[i64; WALK_LANES]| unsafe { _mm256_loadu_si256(lanes_i(a).as_ptr().cast()) };
        let mut t = load(&packet.t);
        let t1 = load(&packet.t1);
        let [mut tx, mut ty, mut tz] = packet.t_next.each_ref().map(load);
        let [dx, dy, dz] = packet.t_delta.each_ref().map(load);
        let [sx, sy, sz] = packet.stride.each_ref().map(load_i);
        let [mut lx, mut ly, mut lz] = packet.left.each_ref().map(load_i);
        let mut n = load_i(&packet.n);
        let last = _mm256_set1_epi64x(data.len() as i64 - 1);
        let zero = _mm256_setzero_si256();
        let one = _mm256_set1_epi64x(1);
        let all = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
        let as_pd = |x: __m256i| _mm256_castsi256_pd(x);
        let as_si = |x: __m256d| _mm256_castpd_si256(x);
        // Lane-wise `b` where `k`, else `a` (k all ones or all zeros per lane).
        let pick = |k: __m256d, a: __m256d, b: __m256d| _mm256_blendv_pd(a, b, k);
        let pick_i =
            |k: __m256d, a: __m256i, b: __m256i| as_si(_mm256_blendv_pd(as_pd(a), as_pd(b), k));
        let mut sum = _mm256_setzero_pd();
        let mut active = _mm256_cmp_pd::<_CMP_LT_OQ>(t, t1);
        while _mm256_movemask_pd(active) != 0 {
            // Clamped into 0 ..= len - 1 (AVX2 has no 64-bit min and max: compare and blend).
            let low = as_pd(_mm256_cmpgt_epi64(zero, n));
            let high = as_pd(_mm256_cmpgt_epi64(n, last));
            let index = pick_i(high, pick_i(low, n, zero), last);
            // SAFETY: `index` lies in 0 ..= len - 1, so each 4-byte load is one element of
            // `data` (inactive lanes load too, from a valid index; their values are dropped).
            let value = _mm256_cvtps_pd(unsafe { _mm256_i64gather_ps::<4>(data.as_ptr(), index) });
            let ax = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LE_OQ>(tx, ty),
                _mm256_cmp_pd::<_CMP_LE_OQ>(tx, tz),
            );
            let ay = _mm256_andnot_pd(ax, _mm256_cmp_pd::<_CMP_LE_OQ>(ty, tz));
            let az = _mm256_andnot_pd(_mm256_or_pd(ax, ay), all);
            let tm = pick(ax, pick(ay, tz, ty), tx);
            let l = pick_i(ax, pick_i(ay, lz, ly), lx);
            let finish = _mm256_or_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(tm, t1),
                as_pd(_mm256_cmpeq_epi64(l, zero)),
            );
            let end = pick(finish, tm, _mm256_min_pd(t1, tm));
            // Not fused: the scalar path's rounding.
            let add = _mm256_mul_pd(value, _mm256_sub_pd(end, t));
            sum = _mm256_add_pd(sum, _mm256_and_pd(add, active));
            let go = _mm256_andnot_pd(finish, active);
            t = pick(go, t, tm);
            let (gx, gy, gz) = (
                _mm256_and_pd(go, ax),
                _mm256_and_pd(go, ay),
                _mm256_and_pd(go, az),
            );
            tx = _mm256_add_pd(tx, _mm256_and_pd(dx, gx));
            ty = _mm256_add_pd(ty, _mm256_and_pd(dy, gy));
            tz = _mm256_add_pd(tz, _mm256_and_pd(dz, gz));
            lx = _mm256_sub_epi64(lx, _mm256_and_si256(one, as_si(gx)));
            ly = _mm256_sub_epi64(ly, _mm256_and_si256(one, as_si(gy)));
            lz = _mm256_sub_epi64(lz, _mm256_and_si256(one, as_si(gz)));
            n = _mm256_add_epi64(n, _mm256_and_si256(sx, as_si(gx)));
            n = _mm256_add_epi64(n, _mm256_and_si256(sy, as_si(gy)));
            n = _mm256_add_epi64(n, _mm256_and_si256(sz, as_si(gz)));
            active = go;
        }
        let mut out = [0.0f64; 4];
        // SAFETY: `out` holds 4 f64, the 32 bytes an unaligned 256-bit store writes.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), sum) };
        out
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{WalkPacket, WALK_LANES};
    use std::arch::x86_64::*;

    /// [`super::walk_packet_on`] with two registers of 8 lanes of f64, stepped in the same
    /// loop: every lane takes its own nearest crossing each step (masked blends), until
    /// every lane has left. A step waits on the last one's crossing (a chain of compares and
    /// blends); the two halves' chains are independent, so the processor overlaps them.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn walk_packet(data: &[f32], packet: &WalkPacket) -> [f64; WALK_LANES] {
        // SAFETY: lanes `8 h .. 8 h + 8` of each array: the 8 f64 (or i64) a 512-bit load
        // reads.
        let load =
            |a: &[f64; WALK_LANES]| [0, 1].map(|h| unsafe { _mm512_loadu_pd(a[8 * h..].as_ptr()) });
        let load_i = |a: &[i64; WALK_LANES]| {
            [0, 1].map(|h| unsafe { _mm512_loadu_epi64(a[8 * h..].as_ptr()) })
        };
        let mut t = load(&packet.t);
        let t1 = load(&packet.t1);
        let [mut tx, mut ty, mut tz] = packet.t_next.each_ref().map(load);
        let [dx, dy, dz] = packet.t_delta.each_ref().map(load);
        let [sx, sy, sz] = packet.stride.each_ref().map(load_i);
        let [mut lx, mut ly, mut lz] = packet.left.each_ref().map(load_i);
        let mut n = load_i(&packet.n);
        let last = _mm512_set1_epi64(data.len() as i64 - 1);
        let zero = _mm512_setzero_si512();
        let one = _mm512_set1_epi64(1);
        let mut sum = [_mm512_setzero_pd(); 2];
        let mut active = [0, 1].map(|h| _mm512_cmp_pd_mask::<_CMP_LT_OQ>(t[h], t1[h]));
        while active[0] | active[1] != 0 {
            for h in 0..2 {
                let index = _mm512_min_epi64(_mm512_max_epi64(n[h], zero), last);
                // SAFETY: `index` lies in 0 ..= len - 1 (clamped just above; an empty slice
                // has no lane to walk: `Siddon` never builds one), so each 4-byte load is
                // one element of `data`; inactive lanes load nothing.
                let value = _mm512_cvtps_pd(unsafe {
                    _mm512_mask_i64gather_ps::<4>(
                        _mm256_setzero_ps(),
                        active[h],
                        index,
                        data.as_ptr(),
                    )
                });
                let ax = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(tx[h], ty[h])
                    & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(tx[h], tz[h]);
                let ay = !ax & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(ty[h], tz[h]);
                let az = !ax & !ay;
                // blend(k, a, b): b where k is set.
                let tm = _mm512_mask_blend_pd(ax, _mm512_mask_blend_pd(ay, tz[h], ty[h]), tx[h]);
                let l =
                    _mm512_mask_blend_epi64(ax, _mm512_mask_blend_epi64(ay, lz[h], ly[h]), lx[h]);
                let finish =
                    _mm512_cmp_pd_mask::<_CMP_GE_OQ>(tm, t1[h]) | _mm512_cmpeq_epi64_mask(l, zero);
                let end = _mm512_mask_blend_pd(finish, tm, _mm512_min_pd(t1[h], tm));
                // Not fused: the scalar path's rounding.
                let add = _mm512_mul_pd(value, _mm512_sub_pd(end, t[h]));
                sum[h] = _mm512_mask_add_pd(sum[h], active[h], sum[h], add);
                let go = active[h] & !finish;
                t[h] = _mm512_mask_mov_pd(t[h], go, tm);
                let (gx, gy, gz) = (go & ax, go & ay, go & az);
                tx[h] = _mm512_mask_add_pd(tx[h], gx, tx[h], dx[h]);
                ty[h] = _mm512_mask_add_pd(ty[h], gy, ty[h], dy[h]);
                tz[h] = _mm512_mask_add_pd(tz[h], gz, tz[h], dz[h]);
                lx[h] = _mm512_mask_sub_epi64(lx[h], gx, lx[h], one);
                ly[h] = _mm512_mask_sub_epi64(ly[h], gy, ly[h], one);
                lz[h] = _mm512_mask_sub_epi64(lz[h], gz, lz[h], one);
                n[h] = _mm512_mask_add_epi64(n[h], gx, n[h], sx[h]);
                n[h] = _mm512_mask_add_epi64(n[h], gy, n[h], sy[h]);
                n[h] = _mm512_mask_add_epi64(n[h], gz, n[h], sz[h]);
                active[h] = go;
            }
        }
        let mut out = [0.0f64; WALK_LANES];
        for h in 0..2 {
            // SAFETY: `out[8 h..]` holds 8 f64, the 64 bytes an unaligned 512-bit store writes.
            unsafe { _mm512_storeu_pd(out[8 * h..].as_mut_ptr(), sum[h]) };
        }
        out
    }
}
