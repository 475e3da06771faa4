//! Integration tests of the whole pipeline on the built-in phantom.

use fluoreg::eval::{mean_projection_error, mean_tre, target_points};
use fluoreg::{
    head_phantom, register, render, CArm, DrrValue, OptimizerChoice, PhantomOptions, Pose,
    RayMarcher, RegistrationOptions, RegistrationResult, View, Volume,
};

/// Assert with a message that shows the measured value and the bound.
#[track_caller]
fn check(what: &str, value: f64, bound: f64) {
    assert!(value < bound, "{what}: {value:.4} is not below {bound}");
}

/// A 64^3 phantom of 3 mm voxels and two noiseless views (AP and lateral, 80 x 80 px of
/// 3.2 mm) rendered at the true pose.
fn setup(true_params: [f64; 6]) -> (Volume<f32>, Vec<View>, Pose, Pose) {
    let volume = head_phantom(&PhantomOptions {
        seed: 3,
        dims: [64; 3],
        voxel_mm: 3.0,
    })
    .unwrap();
    let centre = volume.grid.centre_in_ct();
    let truth = Pose::new(true_params, centre);
    let renderer = RayMarcher::new(&volume, None).unwrap();
    let views = [("ap", 0.0), ("lateral", 90.0)]
        .into_iter()
        .map(|(name, primary)| {
            let camera = CArm::new(850.0, 1020.0, 80, 80, 3.2)
                .with_angles(primary, 0.0)
                .camera()
                .unwrap();
            let image = render(
                &renderer,
                &camera,
                &truth.world_from_ct(),
                DrrValue::LineIntegral,
            );
            View {
                name: name.into(),
                camera,
                image,
            }
        })
        .collect();
    (volume, views, truth, Pose::new([0.0; 6], centre))
}

fn run(optimizer: OptimizerChoice) -> (RegistrationResult, f64, f64, f64) {
    // About 10 mm and 5 degrees from the start.
    let (volume, views, truth, start) = setup([6.0, -5.0, 6.0, 3.0, -2.5, 3.0]);
    let options = RegistrationOptions::default()
        .with_levels(2)
        .with_optimizer(optimizer);
    let result = register(&volume, &views, &start, &options, &mut |_| {}).unwrap();
    let points = target_points(&volume.grid.centre_in_ct(), 200.0, 10.0);
    let initial_tre = mean_tre(&truth.world_from_ct(), &start.world_from_ct(), &points);
    let tre = mean_tre(
        &truth.world_from_ct(),
        &result.pose.world_from_ct(),
        &points,
    );
    let pe = views
        .iter()
        .map(|v| {
            mean_projection_error(
                &v.camera,
                &truth.world_from_ct(),
                &result.pose.world_from_ct(),
                &points,
            )
        })
        .sum::<f64>()
        / views.len() as f64;
    eprintln!(
        "{}: TRE {initial_tre:.2} -> {tre:.3} mm, PE {pe:.3} px, {} DRRs, {:.1} s, {:?}",
        optimizer.name(),
        result.drr_count,
        result.wall_s,
        result.pose.params
    );
    (result, initial_tre, tre, pe)
}

#[test]
fn mrf_recovers_a_10_mm_5_degree_offset_to_sub_millimetre_tre() {
    let (result, initial_tre, tre, pe) = run(OptimizerChoice::mrf());
    check("initial TRE is about 10 mm or more", 8.0 - initial_tre, 0.0);
    check("MRF final TRE (mm)", tre, 1.0);
    check("MRF final projection error (px)", pe, 0.3);
    // Every iteration renders 577 poses in each of the two views.
    let iterations = result.history.len();
    assert_eq!(result.drr_count, (iterations * 577 + 1) * 2);
}

#[test]
fn simplex_run_the_same_way_reaches_what_it_was_measured_to_reach() {
    // Measured on this case: 0.078 mm from 12.15 mm (406 DRRs); the bound leaves room for
    // floating-point differences between machines, not for a different outcome.
    let (result, _, tre, _) = run(OptimizerChoice::NelderMead);
    check("simplex final TRE (mm)", tre, 0.25);
    assert_eq!(result.cost_evaluations * 2, result.drr_count);
}
