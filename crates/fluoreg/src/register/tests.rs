//! The registration pipeline's tests: the multi-view cost as the weighted mean of the views',
//! pixel samples and masks against the full cost, refused views, Siddon through the levels.

use super::*;
use crate::eval::setup::TwoViewSetup;
use crate::render::{DrrValue, RayMarcher, RendererChoice, Siddon};
use rand::SeedableRng;

/// A 32^3 phantom and noiseless AP and lateral targets at a known pose.
fn small_case() -> (Volume<f32>, Vec<View>) {
    let setup = TwoViewSetup::new(32, 6.0, 32, 7.0).unwrap();
    let truth = Pose::new(
        [3.0, -2.0, 1.0, 0.0, 0.0, 0.0],
        setup.volume.grid.centre_in_ct(),
    );
    let views = setup.views_at(&truth, 0.0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
    (setup.volume, views)
}

#[test]
fn the_multi_view_cost_is_the_weighted_mean_of_the_view_costs() {
    let (volume, views) = small_case();
    let centre = volume.grid.centre_in_ct();
    let metric = crate::metric::MetricChoice::Ncc.build();
    let objective_of = |views: &[View]| {
        let renderer = RayMarcher::new(&volume, None).unwrap();
        RegistrationObjective::new(
            renderer,
            views,
            metric.as_ref(),
            centre,
            crate::render::DrrValue::LineIntegral,
        )
        .unwrap()
    };
    let p = vec![1.0, 0.5, -1.0, 2.0, 0.0, 1.0];
    let single: Vec<f64> = views
        .iter()
        .map(|v| objective_of(std::slice::from_ref(v)).cost(&p))
        .collect();
    let weighted = vec![views[0].clone().with_weight(3.0), views[1].clone()];
    let combined = objective_of(&weighted);
    let expected = (3.0 * single[0] + single[1]) / 4.0;
    assert!((combined.cost(&p) - expected).abs() < 1e-12);
    assert_eq!((combined.evaluations(), combined.drr_count()), (1, 2));
}

/// Three poses of [`small_case`]: the identity, a small offset, and the truth (last).
fn sample_points() -> Vec<Vec<f64>> {
    vec![
        vec![0.0; 6],
        vec![1.0, 0.5, -1.0, 2.0, 0.0, 1.0],
        vec![3.0, -2.0, 1.0, 0.0, 0.0, 0.0],
    ]
}

/// The objective of `views` under `choice`, on every pixel or on `samples`.
fn objective_on(
    volume: &Volume<f32>,
    views: &[View],
    choice: &crate::metric::MetricChoice,
    samples: Option<&[PixelSample]>,
) -> RegistrationObjective<RayMarcher> {
    let metric = choice.build();
    let renderer = RayMarcher::new(volume, None).unwrap();
    let (centre, value) = (volume.grid.centre_in_ct(), DrrValue::LineIntegral);
    match samples {
        None => RegistrationObjective::new(renderer, views, metric.as_ref(), centre, value),
        Some(s) => {
            RegistrationObjective::sampled(renderer, views, s, metric.as_ref(), centre, value)
        }
    }
    .unwrap()
}

#[test]
fn a_sample_of_every_pixel_is_exactly_the_full_cost_for_every_measure() {
    let (volume, views) = small_case();
    let points = sample_points();
    for choice in crate::metric::MetricChoice::all_defaults() {
        let support = support_radius(&choice);
        let every_pixel: Vec<PixelSample> = views
            .iter()
            .map(|v| {
                let (w, h) = (v.camera.width(), v.camera.height());
                PixelSample::stratified(w, h, w * h, support, None)
            })
            .collect();
        assert_eq!(
            objective_on(&volume, &views, &choice, None).cost_batch(&points),
            objective_on(&volume, &views, &choice, Some(&every_pixel)).cost_batch(&points),
            "{choice}"
        );
    }
}

#[test]
fn a_mask_traced_alone_costs_exactly_the_full_drr_under_it_for_every_measure() {
    let (volume, views) = small_case();
    let points = sample_points();
    let masked_views: Vec<View> = views
        .iter()
        .map(|v| {
            let (w, h) = (v.camera.width(), v.camera.height());
            let data = (0..w * h)
                .map(|n| (n % w) * 3 > w && n / w < h - 5)
                .collect();
            v.clone().with_mask(Image2 {
                width: w,
                height: h,
                data,
            })
        })
        .collect();
    for choice in crate::metric::MetricChoice::all_defaults() {
        // Traced with the support the measure reads around the mask: fewer rays.
        let support = support_radius(&choice);
        let within: Vec<PixelSample> = masked_views
            .iter()
            .map(|v| PixelSample::within_mask(v.mask.as_ref().unwrap(), support))
            .collect();
        assert!(within.iter().all(|s| s.rendered() < s.mask.data.len()));
        assert_eq!(
            objective_on(&volume, &masked_views, &choice, None).cost_batch(&points),
            objective_on(&volume, &masked_views, &choice, Some(&within)).cost_batch(&points),
            "{choice} masked"
        );
    }
}

#[test]
fn a_real_sample_renders_fewer_rays_and_still_ranks_the_truth_first() {
    let (volume, views) = small_case();
    let points = sample_points();
    for choice in crate::metric::MetricChoice::all_defaults() {
        let support = support_radius(&choice);
        if support != 0 {
            continue;
        }
        let few: Vec<PixelSample> = views
            .iter()
            .map(|v| {
                let (w, h) = (v.camera.width(), v.camera.height());
                PixelSample::stratified(w, h, 256, support, None)
            })
            .collect();
        assert!(few
            .iter()
            .all(|s| s.rendered() == s.picks && s.picks < 32 * 32 / 3));
        let costs = objective_on(&volume, &views, &choice, Some(&few)).cost_batch(&points);
        assert!(
            costs[2] < costs[0] && costs[2] < costs[1],
            "{choice}: {costs:?}"
        );
    }
}

#[test]
fn bad_views_are_refused_with_the_view_named() {
    let (volume, views) = small_case();
    let start = Pose::new([0.0; 6], volume.grid.centre_in_ct());
    let options = RegistrationOptions::default().with_levels(2);
    let run = |views: &[View]| register(&volume, views, &start, &options, &mut |_| {});
    let bad_mask = vec![views[0].clone().with_mask(Image2::filled(5, 5, true))];
    let e = run(&bad_mask).unwrap_err().to_string();
    assert!(e.contains("'ap' mask size"), "{e}");
    let bad_weight = vec![views[0].clone().with_weight(0.0)];
    assert!(run(&bad_weight).unwrap_err().to_string().contains("weight"));
    let mut nan = views[1].clone();
    nan.image.data[7] = f32::NAN;
    assert!(run(&[nan])
        .unwrap_err()
        .to_string()
        .contains("pixel (7, 0)"));
    let tiny = RegistrationOptions::default().with_levels(4);
    let e = register(&volume, &views, &start, &tiny, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("at least 64 pixels"), "{e}");
}

#[test]
fn siddon_registers_and_each_level_records_why_it_stopped() {
    // Targets rendered by Siddon too: on 6 mm voxels the two renderers' DRRs differ by
    // more than the registration's resolution, so each must be matched with its own.
    let (volume, trilinear_views) = small_case();
    let centre = volume.grid.centre_in_ct();
    let truth_pose = Pose::new([3.0, -2.0, 1.0, 0.0, 0.0, 0.0], centre);
    let cameras: Vec<(String, Camera)> = trilinear_views
        .iter()
        .map(|v| (v.name.clone(), v.camera.clone()))
        .collect();
    let views = crate::eval::simulate_views(
        &Siddon::new(&volume).unwrap(),
        &cameras,
        &truth_pose,
        0.0,
        crate::render::DrrValue::LineIntegral,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
    );
    let start = Pose::new([0.0; 6], centre);
    let options = RegistrationOptions::default()
        .with_levels(2)
        .with_optimizer(OptimizerChoice::Simplex)
        .with_renderer(RendererChoice::Siddon);
    let result = register(&volume, &views, &start, &options, &mut |_| {}).unwrap();
    let truth = [3.0, -2.0, 1.0, 0.0, 0.0, 0.0];
    for (found, t) in result.pose.params.iter().zip(truth) {
        assert!((found - t).abs() < 0.5, "{:?}", result.pose.params);
    }
    assert_eq!(
        result.levels.iter().map(|l| l.level).collect::<Vec<_>>(),
        vec![1, 0],
        "coarse to fine"
    );
    assert!(result
        .levels
        .iter()
        .all(|l| l.termination == Termination::Converged));
    // One count: the history's last record and the result agree (the final cost is one
    // more evaluation).
    let last = result.history.last().unwrap();
    assert_eq!(last.evaluations + 1, result.cost_evaluations);
    assert_eq!(result.drr_count, 2 * result.cost_evaluations);
    let capped = RegistrationOptions {
        max_iterations_per_level: Some(2),
        ..options
    };
    let result = register(&volume, &views, &start, &capped, &mut |_| {}).unwrap();
    assert!(result
        .levels
        .iter()
        .all(|l| l.termination == Termination::IterationLimit));
}

/// A bound as tight as the stop tolerance lets the search move a tolerance at most: the
/// truth 3.7 mm away is out of reach, and the result says the bound held it (`at_bound`),
/// as it does for a run that reaches the bound; a wide bound does not.
#[test]
fn a_run_the_bound_kept_from_moving_reports_at_bound() {
    let (volume, views) = small_case();
    let start = Pose::new([0.0; 6], volume.grid.centre_in_ct());
    for optimizer in [OptimizerChoice::Simplex, OptimizerChoice::Mrf] {
        let tight = RegistrationOptions {
            search_bound: [0.1, 0.1, 0.1, 0.06, 0.06, 0.06],
            ..RegistrationOptions::default()
                .with_levels(2)
                .with_optimizer(optimizer)
        };
        let result = register(&volume, &views, &start, &tight, &mut |_| {}).unwrap();
        assert!(result.search.at_bound, "{optimizer}: {:?}", result.search);
        assert!(result.search.poses_outside_bound > 0);
        let wide = RegistrationOptions::default()
            .with_levels(2)
            .with_optimizer(optimizer);
        let result = register(&volume, &views, &start, &wide, &mut |_| {}).unwrap();
        assert!(!result.search.at_bound, "{optimizer}: {:?}", result.search);
    }
}
