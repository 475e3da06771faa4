//! Every solver against the exact minimum: random tables, a tree, and tables recorded from a
//! registration of the phantom.

use super::testing::{brute_force, random_mrf};
use super::{mrf_step, ExactSolver, MrfSolver, MrfSolverChoice, PairwiseMrf};
use crate::eval::setup::TwoViewSetup;
use crate::geometry::Pose;
use crate::metric::MetricChoice;
use crate::register::RegistrationObjective;
use crate::render::DrrValue;

/// Checks one solution against the exact minimum and returns its energy gap. A solver with
/// a lower bound (TRW-S) is held to it: the bound lies below the minimum, so the gap is at
/// most the solution's energy minus its bound (its own certificate).
fn gap(solver: &dyn MrfSolver, mrf: &PairwiseMrf, exact: f64) -> f64 {
    let s = solver.solve(mrf);
    assert_eq!(s.labels.len(), mrf.node_count());
    assert!(
        (mrf.energy(&s.labels) - s.energy).abs() < 1e-9,
        "{}",
        solver.name()
    );
    assert!(
        s.energy >= exact - 1e-9,
        "{} below the minimum",
        solver.name()
    );
    if let Some(lb) = s.lower_bound {
        assert!(
            lb <= exact + 1e-9,
            "{}: bound {lb} above the minimum {exact}",
            solver.name()
        );
        assert!(s.energy - exact <= s.energy - lb + 1e-9);
    }
    s.energy - exact
}

/// The largest mean energy gap each solver may show over the 30 seeded random models of
/// `every_solver_meets_its_gap_bound_on_random_tables`: exact is exact (0); the others have
/// no guarantee on loopy models, so the bound is the mean measured on these models when the
/// test was written (expansion 0.512, TRW-S 0.488, BP 0.034, ICM 0.521) with a margin of
/// about 1.5 x, so that a change that makes a solver worse fails it.
fn random_tables_bound(choice: MrfSolverChoice) -> f64 {
    match choice {
        MrfSolverChoice::Exact => 1e-9,
        MrfSolverChoice::Expansion => 0.75,
        MrfSolverChoice::TrwS => 0.75,
        MrfSolverChoice::Bp => 0.05,
        MrfSolverChoice::Icm => 0.75,
    }
}

#[test]
fn every_solver_meets_its_gap_bound_on_random_tables() {
    let runs = 30;
    let mut gaps = vec![0.0; MrfSolverChoice::ALL.len()];
    let mut exact_hits = vec![0usize; MrfSolverChoice::ALL.len()];
    for seed in 0..runs as u64 {
        let counts = if seed % 2 == 0 {
            vec![7; 6]
        } else {
            vec![3, 5, 4, 2, 5]
        };
        let mrf = random_mrf(seed, counts, seed % 3 != 0);
        let (_, exact) = brute_force(&mrf);
        for (k, choice) in MrfSolverChoice::ALL.iter().enumerate() {
            let g = gap(choice.build().as_ref(), &mrf, exact);
            if *choice == MrfSolverChoice::Exact {
                assert!(g.abs() < 1e-9, "exact solver off by {g} (seed {seed})");
            }
            gaps[k] += g / runs as f64;
            exact_hits[k] += (g < 1e-9) as usize;
        }
    }
    println!("random tables (uniform in [-1, 1]), {runs} models:");
    for (k, &choice) in MrfSolverChoice::ALL.iter().enumerate() {
        println!(
            "  {choice:?}: mean gap {:.4}, exact in {}/{runs}",
            gaps[k], exact_hits[k]
        );
        let bound = random_tables_bound(choice);
        assert!(
            gaps[k] <= bound,
            "{choice:?}: mean gap {:.4} over {runs} models, bound {bound}",
            gaps[k]
        );
    }
}

#[test]
fn message_passing_is_exact_on_a_chain() {
    // A chain is a tree: min-sum BP and TRW-S are exact there, and TRW-S's bound is tight.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    for _ in 0..10 {
        let n = 6;
        let mut mrf = PairwiseMrf::new(vec![5; n]).unwrap();
        for i in 0..n - 1 {
            let t = (0..25).map(|_| rng.gen_range(-1.0..1.0)).collect();
            mrf.add_edge(i, i + 1, t).unwrap();
        }
        mrf.set_unary(2, (0..5).map(|_| rng.gen_range(0.0..1.0)).collect())
            .unwrap();
        let exact = ExactSolver.solve(&mrf).energy;
        for choice in [MrfSolverChoice::Bp, MrfSolverChoice::TrwS] {
            let s = choice.build().solve(&mrf);
            assert!(
                (s.energy - exact).abs() < 1e-9,
                "{:?}: {} vs {exact}",
                choice,
                s.energy
            );
        }
        let lb = MrfSolverChoice::TrwS
            .build()
            .solve(&mrf)
            .lower_bound
            .unwrap();
        assert!((lb - exact).abs() < 1e-6, "bound {lb} vs {exact}");
    }
}

/// The 15-edge tables of a few MRF iterations of a small phantom registration.
fn recorded_tables() -> Vec<PairwiseMrf> {
    use rand::SeedableRng;
    let setup = TwoViewSetup::new(32, 6.0, 32, 7.0).unwrap();
    let centre = setup.volume.grid.centre_in_ct();
    let truth = Pose::new([8.0, -6.0, 5.0, 4.0, -3.0, 5.0], centre);
    let views = setup.views_at(&truth, 0.0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
    let metric = MetricChoice::LocalNcc { patch: 7 }.build();
    let objective = RegistrationObjective::new(
        setup.renderer,
        &views,
        metric.as_ref(),
        centre,
        DrrValue::LineIntegral,
    )
    .unwrap();
    let mut p = vec![0.0; 6];
    let mut ranges = vec![15.0, 15.0, 15.0, 9.0, 9.0, 9.0];
    let mut tables = Vec::new();
    for _ in 0..4 {
        let step = mrf_step(&objective, &p, &ranges, 7, &ExactSolver).unwrap();
        for (x, d) in p.iter_mut().zip(&step.dp) {
            *x += d;
        }
        ranges.iter_mut().for_each(|r| *r *= 0.66);
        tables.push(step.mrf);
    }
    tables
}

/// The worst energy gap each solver may show on the tables recorded from a registration:
/// expansion, TRW-S and BP found the exact minimum of every one (worst gap 4.4e-16, rounding)
/// when the test was written, ICM came within 1.43e-3; the bounds keep a margin of 2 x over
/// that (and rounding for the exact ones).
fn recorded_tables_bound(choice: MrfSolverChoice) -> f64 {
    match choice {
        MrfSolverChoice::Icm => 3e-3,
        _ => 1e-9,
    }
}

#[test]
fn solvers_on_tables_recorded_from_a_registration() {
    let tables = recorded_tables();
    println!("| solver | mean energy gap to the exact minimum | worst gap |");
    println!("| --- | --- | --- |");
    for choice in MrfSolverChoice::ALL {
        let solver = choice.build();
        let gaps: Vec<f64> = tables
            .iter()
            .map(|mrf| gap(solver.as_ref(), mrf, ExactSolver.solve(mrf).energy))
            .collect();
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        let worst = gaps.iter().cloned().fold(0.0, f64::max);
        println!("| {} | {mean:.2e} | {worst:.2e} |", solver.name());
        let bound = recorded_tables_bound(*choice);
        assert!(
            worst <= bound,
            "{}: worst gap {worst:.2e} on the recorded tables, bound {bound:.0e}",
            solver.name()
        );
    }
}
