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
#![allow(unsafe_code)]

mod trilinear;
mod walk;

pub(crate) use trilinear::{
    fixed_at, sum_packets_on, to_fixed, trilinear_sample, Fixed, Packet, Voxels, LANES, MAX_GROUP,
};
pub(crate) use walk::{walk_packet_on, WalkPacket, WALK_LANES, WALK_UNITS};

/// The inner loops there are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Path {
    /// 16 lanes of AVX-512F.
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// 8 lanes of AVX2 with FMA, twice per packet.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// One lane at a time.
    Scalar,
}

impl Path {
    /// The fastest path this CPU runs for `voxels`.
    pub(crate) fn detect(voxels: &Voxels) -> Path {
        Path::available(voxels)[0]
    }

    /// The paths this CPU runs for `voxels`, fastest first, the scalar one last.
    pub(crate) fn available(voxels: &Voxels) -> Vec<Path> {
        #[cfg(target_arch = "x86_64")]
        let all = [Path::Avx512, Path::Avx2, Path::Scalar];
        #[cfg(not(target_arch = "x86_64"))]
        let all = [Path::Scalar];
        all.into_iter().filter(|p| p.runs_here(voxels)).collect()
    }

    /// Whether this CPU runs the path for `voxels` (the SIMD paths address voxels with i32
    /// offsets, so a volume of 2^31 values or more takes the scalar one). Feature detection
    /// is cached by the standard library: a load and a test per call.
    fn runs_here(self, voxels: &Voxels) -> bool {
        let _ = voxels;
        match self {
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => {
                voxels.data.len() < i32::MAX as usize
                    && std::arch::is_x86_feature_detected!("avx512f")
            }
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => {
                voxels.data.len() < i32::MAX as usize
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            Path::Scalar => true,
        }
    }

    /// The Siddon walks this CPU runs for a volume of `voxels` values, fastest first, the
    /// scalar one last.
    pub(crate) fn walks_available(voxels: usize) -> Vec<Path> {
        #[cfg(target_arch = "x86_64")]
        let all = [Path::Avx512, Path::Avx2, Path::Scalar];
        #[cfg(not(target_arch = "x86_64"))]
        let all = [Path::Scalar];
        all.into_iter().filter(|p| p.walks_here(voxels)).collect()
    }

    /// Whether this CPU runs the path's Siddon walk for a volume of `voxels` values
    /// (AVX-512F; AVX2 without FMA: the walk uses no fused operations; the SIMD walks
    /// address voxels with i32 indices, so a volume of 2^31 values or more takes the scalar
    /// one).
    fn walks_here(self, voxels: usize) -> bool {
        let _ = voxels;
        match self {
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => {
                voxels < i32::MAX as usize && std::arch::is_x86_feature_detected!("avx512f")
            }
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => voxels < i32::MAX as usize && std::arch::is_x86_feature_detected!("avx2"),
            Path::Scalar => true,
        }
    }

    /// The path's name, for benchmark reports.
    pub(crate) fn name(self) -> &'static str {
        match self {
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => "avx512",
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => "avx2",
            Path::Scalar => "scalar",
        }
    }
}
