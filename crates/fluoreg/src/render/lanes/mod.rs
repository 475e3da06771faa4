//! The renderers' inner loops over packets of rays: the trilinear marcher's [`LANES`] rays
//! at once with 16-lane AVX-512 or 8-lane AVX2 gathers, Siddon's [`WALK_LANES`] walks in
//! fixed point as one register of 16 lanes of AVX-512 or two of 8 of AVX2, where the CPU
//! has them (chosen at run time, by `is_x86_feature_detected!`); portable scalar loops
//! everywhere else.
//!
//! The marcher's packets are in `trilinear`, Siddon's in `walk`; this file chooses the path.
//! This module (with those two) is the crate's only one with `unsafe` code: the SIMD
//! intrinsics. Every load it makes is from an index clamped into the voxel slice first, so
//! no input (a NaN position, a ray far outside the volume) can read outside it; the safety
//! argument is at each block.
//!
//! All paths compute each lane's sum with the same formula in the same order; the marcher's
//! SIMD paths fuse each interpolation's multiply and add (FMA), so they agree with the scalar
//! path to float rounding, not bit for bit (test `simd_and_scalar_packets_agree`); Siddon's
//! fixed-point walks agree with each other to the bit and with the f64 walk to rounding
//! (test `packet_walks_match_the_scalar_walk`).
#![allow(
    unsafe_code,
    reason = "the SIMD kernels: the one module where unsafe is allowed, each block with its SAFETY note"
)]

mod trilinear;
mod walk;

pub(crate) use trilinear::{
    fixed_at, sum_packets_on, to_fixed, trilinear_sample, Fixed, Packet, Voxels, LANES, MAX_GROUP,
};
pub(crate) use walk::{walk_packet_on, WalkPacket, WALK_LANES, WALK_UNITS};

/// The inner loops there are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum InnerLoop {
    /// 16 lanes of AVX-512F.
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// 8 lanes of AVX2 with FMA, twice per packet, reading the voxels of 8 lanes with one
    /// gather instruction.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// [`InnerLoop::Avx2`] reading those voxels with 8 scalar loads instead ([`read_eight`]): the
    /// same values, so the same sums to the bit. Faster where gathers are microcoded (AMD's
    /// Zen 2: a 256-bit gather costs about 11 cycles from L1 there, 8 scalar loads about 7);
    /// [`InnerLoop::available`] puts the faster of the two first, by measurement.
    #[cfg(target_arch = "x86_64")]
    Avx2Loads,
    /// One lane at a time.
    Scalar,
}

impl InnerLoop {
    /// The fastest path this CPU runs for `voxels`.
    pub(crate) fn detect(voxels: &Voxels) -> InnerLoop {
        InnerLoop::available(voxels)[0]
    }

    /// The paths this CPU runs for `voxels`, fastest first, the scalar one last.
    pub(crate) fn available(voxels: &Voxels) -> Vec<InnerLoop> {
        InnerLoop::by_speed()
            .into_iter()
            .filter(|p| p.runs_here(voxels))
            .collect()
    }

    /// Every path of this architecture, fastest first: AVX-512, then the two AVX2 paths in
    /// the order [`loads_beat_gathers`] finds on this CPU, then the scalar one.
    fn by_speed() -> Vec<InnerLoop> {
        #[cfg(target_arch = "x86_64")]
        let all = if loads_beat_gathers() {
            vec![
                InnerLoop::Avx512,
                InnerLoop::Avx2Loads,
                InnerLoop::Avx2,
                InnerLoop::Scalar,
            ]
        } else {
            vec![
                InnerLoop::Avx512,
                InnerLoop::Avx2,
                InnerLoop::Avx2Loads,
                InnerLoop::Scalar,
            ]
        };
        #[cfg(not(target_arch = "x86_64"))]
        let all = vec![InnerLoop::Scalar];
        all
    }

    /// Whether this CPU runs the path for `voxels` (the SIMD paths address voxels with i32
    /// offsets, so a volume of 2^31 values or more takes the scalar one). Feature detection
    /// is cached by the standard library: a load and a test per call.
    fn runs_here(self, voxels: &Voxels) -> bool {
        let _ = voxels;
        match self {
            #[cfg(target_arch = "x86_64")]
            InnerLoop::Avx512 => {
                voxels.data.len() < i32::MAX as usize
                    && std::arch::is_x86_feature_detected!("avx512f")
            }
            #[cfg(target_arch = "x86_64")]
            InnerLoop::Avx2 | InnerLoop::Avx2Loads => {
                voxels.data.len() < i32::MAX as usize
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            InnerLoop::Scalar => true,
        }
    }

    /// The Siddon walks this CPU runs for a volume of `voxels` values, fastest first, the
    /// scalar one last.
    pub(crate) fn walks_available(voxels: usize) -> Vec<InnerLoop> {
        InnerLoop::by_speed()
            .into_iter()
            .filter(|p| p.walks_here(voxels))
            .collect()
    }

    /// Whether this CPU runs the path's Siddon walk for a volume of `voxels` values
    /// (AVX-512F; AVX2 without FMA: the walk uses no fused operations; the SIMD walks
    /// address voxels with i32 indices, so a volume of 2^31 values or more takes the scalar
    /// one).
    fn walks_here(self, voxels: usize) -> bool {
        let _ = voxels;
        match self {
            #[cfg(target_arch = "x86_64")]
            InnerLoop::Avx512 => {
                voxels < i32::MAX as usize && std::arch::is_x86_feature_detected!("avx512f")
            }
            #[cfg(target_arch = "x86_64")]
            InnerLoop::Avx2 | InnerLoop::Avx2Loads => {
                voxels < i32::MAX as usize && std::arch::is_x86_feature_detected!("avx2")
            }
            InnerLoop::Scalar => true,
        }
    }

    /// The path's name, for benchmark reports.
    pub(crate) fn name(self) -> &'static str {
        match self {
            #[cfg(target_arch = "x86_64")]
            InnerLoop::Avx512 => "avx512",
            #[cfg(target_arch = "x86_64")]
            InnerLoop::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            InnerLoop::Avx2Loads => "avx2 loads",
            InnerLoop::Scalar => "scalar",
        }
    }
}

/// The 8 lanes of `idx` in an array, for [`read_eight`]: one store, after which the
/// indices are read into general registers by plain loads.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn lane_indices(idx: std::arch::x86_64::__m256i) -> [u32; 8] {
    let mut at = [0u32; 8];
    // SAFETY: `at` holds the 32 bytes an unaligned 256-bit store writes.
    unsafe { std::arch::x86_64::_mm256_storeu_si256(at.as_mut_ptr().cast(), idx) };
    at
}

/// Eight 32-bit values, lane `l` the 4 bytes at `base + SCALE * at[l]`, read by eight
/// scalar loads: what `_mm256_i32gather_epi32::<SCALE>` returns for indices `at` (below
/// 2^31) from `base`, in about half its time on CPUs whose gathers are microcoded
/// ([`InnerLoop::Avx2Loads`]). The indices come from [`lane_indices`] (so that several reads at
/// fixed offsets from the same indices share one store, the offset going into `base`), and
/// pairs of values are joined in general registers, so the vector unit does four inserts,
/// not eight.
///
/// # Safety
/// The CPU has AVX2, and for every lane the 4 bytes at `base + SCALE * at[l]` lie in one
/// allocation that `base` points into.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn read_eight<const SCALE: usize>(
    base: *const u8,
    at: &[u32; 8],
) -> std::arch::x86_64::__m256i {
    // SAFETY: the caller's contract: these 4 bytes lie in `base`'s allocation.
    let read = |l: usize| unsafe {
        u64::from(
            base.add(SCALE * at[l] as usize)
                .cast::<u32>()
                .read_unaligned(),
        )
    };
    let pair = |l: usize| (read(l) | (read(l + 1) << 32)) as i64;
    std::arch::x86_64::_mm256_setr_epi64x(pair(0), pair(2), pair(4), pair(6))
}

/// Whether eight scalar loads ([`read_eight`]) read eight scattered 32-bit values faster than
/// one AVX2 gather on this CPU: timed once per process (about a millisecond) on a buffer in
/// L1, five rounds of each in alternation, the best round of each compared; the loads win
/// only by 10 % or more. The two give the same values, so the answer changes the
/// speed, never a result. `false` where the CPU lacks AVX2.
#[cfg(target_arch = "x86_64")]
fn loads_beat_gathers() -> bool {
    static ANSWER: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ANSWER.get_or_init(|| {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return false;
        }
        let data: Vec<u32> = (0..4096).collect();
        let mut best = [f64::INFINITY; 2];
        for _ in 0..5 {
            for (loads, best) in [false, true].into_iter().zip(&mut best) {
                let start = std::time::Instant::now();
                // SAFETY: the CPU has AVX2 (checked above).
                std::hint::black_box(unsafe { time_reads(&data, loads) });
                *best = best.min(start.elapsed().as_secs_f64());
            }
        }
        best[1] * 1.1 <= best[0]
    })
}

/// The sum of 4096 rounds of reading eight values of `data` (4096 values) at scattered
/// indices, by gathers or by [`read_eight`]: the work [`loads_beat_gathers`] times.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn time_reads(data: &[u32], loads: bool) -> i32 {
    use std::arch::x86_64::*;
    assert!(data.len() == 4096, "the indices below stay under 4096");
    let mut idx = _mm256_setr_epi32(0, 517, 1034, 1551, 2068, 2585, 3102, 3619);
    let (step, wrap) = (_mm256_set1_epi32(129), _mm256_set1_epi32(4095));
    let mut sum = _mm256_setzero_si256();
    for _ in 0..4096 {
        let values = if loads {
            // SAFETY: every index is below 4096 (masked with 4095), so each 4-byte read is
            // one element of `data`.
            unsafe { read_eight::<4>(data.as_ptr().cast(), &lane_indices(idx)) }
        } else {
            // SAFETY: as for the loads.
            unsafe { _mm256_i32gather_epi32::<4>(data.as_ptr().cast(), idx) }
        };
        sum = _mm256_add_epi32(sum, values);
        idx = _mm256_and_si256(_mm256_add_epi32(idx, step), wrap);
    }
    _mm256_extract_epi32::<0>(sum)
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use std::arch::x86_64::*;

    /// Eight scalar loads read what the gather instruction reads, at 16-bit (pairs of
    /// voxels, unaligned) and 32-bit element scales, at indices anywhere in the buffer.
    #[test]
    #[cfg_attr(not(fluoreg_host_avx2), ignore = "this CPU has no AVX2")]
    fn eight_loads_read_what_a_gather_reads() {
        let data: Vec<u32> = (0..1000u32)
            .map(|i| i.wrapping_mul(2_654_435_761))
            .collect();
        let mut state = 1u64;
        for _ in 0..200 {
            let idx: [i32; 8] = std::array::from_fn(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                ((state >> 33) % 1998) as i32
            });
            // SAFETY: the CPU has AVX2; every index is below 1998, so the 4 bytes at
            // `2 * idx` (scale 2) and, for indices below 999, at `4 * idx` (scale 4) lie in
            // `data` (4000 bytes).
            unsafe {
                let v = _mm256_loadu_si256(idx.as_ptr().cast());
                let base = data.as_ptr().cast::<u8>();
                let got: [i32; 8] = std::mem::transmute(read_eight::<2>(base, &lane_indices(v)));
                let want: [i32; 8] =
                    std::mem::transmute(_mm256_i32gather_epi32::<2>(base.cast(), v));
                assert_eq!(got, want, "scale 2 at {idx:?}");
                let v = _mm256_srli_epi32::<1>(v);
                let got: [i32; 8] = std::mem::transmute(read_eight::<4>(base, &lane_indices(v)));
                let want: [i32; 8] =
                    std::mem::transmute(_mm256_i32gather_epi32::<4>(base.cast(), v));
                assert_eq!(got, want, "scale 4 at {idx:?}");
            }
        }
    }
}
