//! Tells the tests whether the machine that builds them has AVX2, so that the tests of the
//! AVX2 kernels are marked ignored (and reported so by the test harness) where it has not,
//! instead of passing without checking anything. Tests run on the machine that builds them
//! in this project; a cross-compiled test binary run elsewhere would see the builder's CPU.
//! The library itself still chooses its kernels at run time (`is_x86_feature_detected!`).

fn main() {
    println!("cargo::rustc-check-cfg=cfg(fluoreg_host_avx2)");
    println!("cargo::rerun-if-changed=build.rs");
    #[cfg(target_arch = "x86_64")]
    {
        let building_for_this_machine = std::env::var("HOST").ok() == std::env::var("TARGET").ok();
        if building_for_this_machine && std::arch::is_x86_feature_detected!("avx2") {
            println!("cargo::rustc-cfg=fluoreg_host_avx2");
        }
    }
}
