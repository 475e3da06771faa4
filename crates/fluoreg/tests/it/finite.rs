//! Finite in, finite out: for any finite input every measure and renderer returns
//! finite values, and a registration returns a finite pose and cost or an error; a NaN or an
//! infinity is never an output.

use fluoreg::{
    render, CArm, DrrValue, Grid3, Image2, MetricChoice, OptimizerChoice, Pose, RayMarcher,
    RegistrationOptions, Renderer, Siddon, View, Volume,
};
use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;

/// An image of `w x h` finite values: `scale * pattern + offset`, the pattern from `seed`;
/// `kind` 1 makes it constant, 2 gives it one outlier of 3e38.
fn image(w: usize, h: usize, seed: u64, scale: f32, offset: f32, kind: u8) -> Image2<f32> {
    let data = (0..w * h)
        .map(|n| {
            let x = ((n as u64).wrapping_mul(2654435761).wrapping_add(seed) % 1000) as f32;
            match kind {
                1 => offset,
                2 if n == w * h / 2 => 3e38,
                _ => scale * (x / 1000.0 - 0.5) + offset,
            }
        })
        .collect();
    Image2::new(w, h, data).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn every_measure_is_finite_for_any_finite_images(
        seed in 0u64..1000,
        log_scale in -30i32..30,
        offset in -1e6f32..1e6,
        kind in 0u8..3,
        other_kind in 0u8..3,
    ) {
        let scale = 10f32.powi(log_scale);
        let fixed = image(24, 20, seed, scale, offset, kind);
        let moving = image(24, 20, seed + 1, scale, offset, other_kind);
        for choice in MetricChoice::all_defaults() {
            let metric = choice.build();
            let Ok(prepared) = metric.prepare(&fixed, None) else { continue };
            for m in [&moving, &fixed] {
                let c = prepared.cost(&m.data);
                prop_assert!(c.is_finite(), "{}: cost {} (kinds {} {})", choice, c, kind, other_kind);
            }
        }
    }

    #[test]
    fn both_renderers_give_finite_line_integrals_for_any_finite_volume_and_pose(
        seed in 0u64..1000,
        log_mu in -20i32..30,
        t in prop::array::uniform3(-2000.0f64..2000.0),
        r in prop::array::uniform3(-360.0f64..360.0),
        log_spacing in -6i32..7,
    ) {
        let spacing = 10f64.powi(log_spacing);
        let grid = Grid3::new([6, 5, 4], Vector3::repeat(spacing), Vector3::zeros(), Matrix3::identity()).unwrap();
        let mu = 10f32.powi(log_mu);
        let data = (0..grid.len())
            .map(|n| mu * (((n as u64 * 7919 + seed) % 13) as f32 - 4.0))
            .collect();
        let volume = Volume::new(grid, data).unwrap();
        let camera = CArm::reference(12, 10, 2.0).camera().unwrap();
        let pose = Pose::new([t[0], t[1], t[2], r[0], r[1], r[2]], volume.grid.centre_in_ct());
        let renderers: Vec<Box<dyn Renderer>> = vec![
            Box::new(RayMarcher::new(&volume, None).unwrap()),
            Box::new(Siddon::new(&volume).unwrap()),
        ];
        for renderer in &renderers {
            let drr = render(renderer.as_ref(), &camera, &pose.world_from_ct(), DrrValue::LineIntegral);
            prop_assert!(drr.data.iter().all(|v| v.is_finite()), "mu {mu}, spacing {spacing}");
        }
        // A volume of non-negative values never gives a negative line integral (once
        // Siddon did, at spacings of 1e20 mm).
        let positive = Volume::new(volume.grid.clone(), volume.data.iter().map(|v| v.abs()).collect()).unwrap();
        let renderers: Vec<Box<dyn Renderer>> = vec![
            Box::new(RayMarcher::new(&positive, None).unwrap()),
            Box::new(Siddon::new(&positive).unwrap()),
        ];
        for renderer in &renderers {
            let drr = render(renderer.as_ref(), &camera, &pose.world_from_ct(), DrrValue::LineIntegral);
            prop_assert!(drr.data.iter().all(|&v| v >= 0.0), "mu {mu}, spacing {spacing}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    #[test]
    fn a_registration_returns_a_finite_result_or_an_error(
        seed in 0u64..1000,
        start in prop::array::uniform6(-40.0f64..40.0),
        log_scale in -10i32..30,
        optimizer in 0usize..4,
        metric in 0usize..9,
    ) {
        let grid = Grid3::centred([12, 12, 12], Vector3::repeat(8.0)).unwrap();
        let data = (0..grid.len())
            .map(|n| (((n as u64 * 7919 + seed) % 17) as f32) * 0.003)
            .collect();
        let volume = Volume::new(grid, data).unwrap();
        let camera = CArm::reference(16, 16, 8.0).camera().unwrap();
        let scale = 10f32.powi(log_scale);
        let target = image(16, 16, seed, scale, 0.0, 0);
        let views = [View::new("ap", camera, target)];
        let optimizer = [OptimizerChoice::Simplex, OptimizerChoice::Powell, OptimizerChoice::Cmaes, OptimizerChoice::Mrf][optimizer];
        let mut options = RegistrationOptions::default()
            .with_optimizer(optimizer)
            .with_levels(1)
            .with_metric(MetricChoice::all_defaults()[metric].clone());
        options.mrf_labels = 3;
        options.max_iterations_per_level = Some(3);
        let start = Pose::new(start, volume.grid.centre_in_ct());
        // A refusal is allowed (the spec: a finite result or a clear error).
        if let Ok(r) = fluoreg::register(&volume, &views, &start, &options, &mut |_| {}) {
            prop_assert!(r.final_cost.is_finite(), "{optimizer}: cost {}", r.final_cost);
            prop_assert!(r.pose.params.iter().all(|p| p.is_finite()), "{:?}", r.pose.params);
        }
    }
}
