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
        seed in 0u64..10_000, a in 0.01f32..50.0, b in -500.0f32..500.0,
    ) {
        let fixed = random_image(seed, 24, 20);
        let moving = random_image(seed + 7, 24, 20);
        let mapped: Vec<f32> = moving.data.iter().map(|v| a * v + b).collect();
        for choice in ncc_family() {
            let p = choice.build().prepare(&fixed, None).unwrap();
            let (c0, c1) = (p.cost(&moving.data), p.cost(&mapped));
            prop_assert!((c0 - c1).abs() < 2e-4, "{}: {} vs {}", choice, c0, c1);
        }
    }
}
