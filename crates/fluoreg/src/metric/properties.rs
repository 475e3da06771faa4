//! Property tests over every measure (seeded random images, many cases each).

use super::testing::random_image;
use super::MetricChoice;
use proptest::prelude::*;

/// Measures of the NCC family: invariant under `m -> a m + b`, `a > 0`.
fn ncc_family() -> Vec<MetricChoice> {
    vec![
        MetricChoice::Ncc,
        MetricChoice::LocalNcc { patch: 7 },
        "multiscale-ncc:global*1,5*1".parse().expect("valid"),
        MetricChoice::GradientNcc { sigma_px: 0.0 },
        MetricChoice::GradientNcc { sigma_px: 1.0 },
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn every_measure_is_minimal_at_moving_equals_fixed(seed in 0u64..10_000) {
        let fixed = random_image(seed, 24, 20);
        let other = random_image(seed + 1, 24, 20);
        for choice in MetricChoice::all_defaults() {
            let p = choice.build().prepare(&fixed, None).unwrap();
            let (at_fixed, at_other) = (p.cost(&fixed.data), p.cost(&other.data));
            prop_assert!(at_fixed <= at_other + 1e-12, "{}: {} > {}", choice, at_fixed, at_other);
        }
    }

    #[test]
    fn ncc_family_is_invariant_under_positive_affine_maps(
        seed in 0u64..10_000, a in 0.01f32..50.0, shift in -100.0f32..100.0,
    ) {
        let fixed = random_image(seed, 24, 20);
        let moving = random_image(seed + 7, 24, 20);
        // The offset is `b = a shift`, |shift| <= 100 (a dozen times the images' range of
        // about 8), so an f32 keeps about 20 bits of the image's detail on top of it. A larger
        // ratio |b| / a rounds the detail away in the input itself (a = 0.01, b = 390 keeps
        // about 11 bits: the gradient measures then differ by 3e-4), and no measure can be
        // invariant to a map that quantises its input.
        let mapped: Vec<f32> = moving.data.iter().map(|v| a * (v + shift)).collect();
        for choice in ncc_family() {
            let p = choice.build().prepare(&fixed, None).unwrap();
            let (c0, c1) = (p.cost(&moving.data), p.cost(&mapped));
            prop_assert!((c0 - c1).abs() < 2e-4, "{}: {} vs {}", choice, c0, c1);
        }
    }
}
