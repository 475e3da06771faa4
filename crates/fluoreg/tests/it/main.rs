//! Integration tests of the whole pipeline on the built-in phantom.

mod finite;
mod metrics;

use fluoreg::eval::{default_target_points, score};
use fluoreg::{
    head_phantom, register, render, CArm, DrrValue, OptimizerChoice, PhantomOptions, Pose,
    RayMarcher, RegistrationOptions, RegistrationResult, View, Volume,
};

/// Assert with a message that shows the measured value and the bound.
#[track_caller]
fn check(what: &str, value: f64, bound: f64) {
    assert!(value < bound, "{what}: {value:.4} is not below {bound}");
}

/// A registration problem with a known answer.
struct Case {
    volume: Volume<f32>,
    views: Vec<View>,
    truth: Pose,
    start: Pose,
}

/// The offset of the end-to-end tests: about 10 mm and 5 degrees.
const OFFSET: [f64; 6] = [6.0, -5.0, 6.0, 3.0, -2.5, 3.0];

/// A 64^3 phantom of 3 mm voxels and two noiseless views (AP and lateral, 80 x 80 px of
/// 3.2 mm) rendered at the true pose; the start is the identity.
fn case(true_params: [f64; 6]) -> Case {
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
            let camera = CArm::reference(80, 80, 3.2)
                .with_angles(primary, 0.0)
                .camera()
                .unwrap();
            let image = render(
                &renderer,
                &camera,
                &truth.world_from_ct(),
                DrrValue::LineIntegral,
            );
            View::new(name, camera, image)
        })
        .collect();
    Case {
        volume,
        views,
        truth,
        start: Pose::new([0.0; 6], centre),
    }
}

/// A registration's result and its errors against the truth.
struct Outcome {
    result: RegistrationResult,
    initial_tre: f64,
    tre: f64,
    pe: f64,
}

/// Register the case with two pyramid levels and evaluate it.
fn evaluate(case: &Case, options: &RegistrationOptions) -> Outcome {
    let result = register(&case.volume, &case.views, &case.start, options, &mut |_| {}).unwrap();
    let points = default_target_points(&case.volume.grid);
    let cameras = || case.views.iter().map(|v| &v.camera);
    let found = score(&case.truth, &result.pose, cameras(), &points);
    Outcome {
        initial_tre: score(&case.truth, &case.start, cameras(), &points).tre_mm,
        tre: found.tre_mm,
        pe: found.mean_pe_px(),
        result,
    }
}

fn run(optimizer: OptimizerChoice) -> Outcome {
    let options = RegistrationOptions::default()
        .with_levels(2)
        .with_optimizer(optimizer);
    let o = evaluate(&case(OFFSET), &options);
    eprintln!(
        "{}: TRE {:.2} -> {:.3} mm, PE {:.3} px, {} DRRs, {:.1} s",
        optimizer.name(),
        o.initial_tre,
        o.tre,
        o.pe,
        o.result.drr_count,
        o.result.wall_s
    );
    o
}

#[test]
fn mrf_recovers_a_10_mm_5_degree_offset_to_sub_millimetre_tre() {
    // The default (staged) schedule and the paper's, from the same start.
    for optimizer in [OptimizerChoice::Mrf, OptimizerChoice::MrfPaper] {
        let o = run(optimizer);
        check(
            "initial TRE is about 10 mm or more",
            8.0 - o.initial_tre,
            0.0,
        );
        check(&format!("{optimizer} final TRE (mm)"), o.tre, 1.0);
        check(
            &format!("{optimizer} final projection error (px)"),
            o.pe,
            0.3,
        );
        if optimizer == OptimizerChoice::MrfPaper {
            // Every iteration of the paper's schedule renders 577 poses in each view; each
            // level also renders its start once, for the search guard's coverage rule.
            let iterations = o.result.history.len();
            let levels = o.result.levels.len();
            assert_eq!(o.result.drr_count, (iterations * 577 + 1 + levels) * 2);
        } else {
            // The staged MRF adds a coarser level.
            assert_eq!(o.result.levels.len(), 3);
        }
    }
}

#[test]
fn powell_and_cmaes_run_the_same_way_reach_what_they_were_measured_to_reach() {
    // Measured on this case: Powell 0.016 mm (416 DRRs), CMA-ES 0.451 mm (1266 DRRs, seed 0).
    for (optimizer, bound) in [
        (OptimizerChoice::Powell, 0.1),
        (OptimizerChoice::Cmaes, 1.0),
    ] {
        let o = run(optimizer);
        check(
            &format!("{} final TRE (mm)", optimizer.name()),
            o.tre,
            bound,
        );
        assert_eq!(o.result.cost_evaluations * 2, o.result.drr_count);
        assert!(!o.result.history.is_empty(), "a per-iteration trace");
    }
}

#[test]
fn simplex_run_the_same_way_reaches_what_it_was_measured_to_reach() {
    // Measured on this case: 0.078 mm from 12.15 mm (406 DRRs); the bound leaves room for
    // floating-point differences between machines, not for a different outcome.
    let o = run(OptimizerChoice::Simplex);
    check("simplex final TRE (mm)", o.tre, 0.25);
    assert_eq!(o.result.cost_evaluations * 2, o.result.drr_count);
}
