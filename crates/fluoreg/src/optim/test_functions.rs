//! The continuous optimisers on analytic functions with known minima.

use super::{
    CmaEs, CmaEsOptions, ContinuousOptimizer, FnObjective, NelderMead, NelderMeadOptions,
    Objective, Powell,
};
use super::{ContinuousOutcome, StopRule};

/// Sphere shifted to `(1, 2, ..., n)`.
fn sphere(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(i, v)| (v - (i + 1) as f64).powi(2))
        .sum()
}

/// Rosenbrock's valley, minimum 0 at (1, 1).
fn rosenbrock(x: &[f64]) -> f64 {
    100.0 * (x[1] - x[0] * x[0]).powi(2) + (1.0 - x[0]).powi(2)
}

/// An ellipsoid with condition number 10^4 along axes rotated 30 degrees in each coordinate
/// plane pair (0,1), (2,3), (4,5); minimum 0 at (0.5, ..., 0.5).
fn rotated_ellipsoid(x: &[f64]) -> f64 {
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let d: Vec<f64> = x.iter().map(|v| v - 0.5).collect();
    let mut total = 0.0;
    for k in 0..d.len() / 2 {
        let (a, b) = (d[2 * k], d[2 * k + 1]);
        let (u, v) = (c * a - s * b, s * a + c * b);
        total += u * u + 1e4 * v * v;
    }
    total
}

type Run = fn(&dyn Objective, &[f64], f64) -> ContinuousOutcome;

fn nelder_mead(f: &dyn Objective, start: &[f64], tol: f64) -> ContinuousOutcome {
    let nm = NelderMead {
        options: NelderMeadOptions::new(vec![1.0; start.len()]),
    };
    nm.minimise(f, start, &stop(start.len(), tol), &mut |_| {})
}

fn powell(f: &dyn Objective, start: &[f64], tol: f64) -> ContinuousOutcome {
    let p = Powell {
        initial_steps: vec![1.0; start.len()],
    };
    p.minimise(f, start, &stop(start.len(), tol), &mut |_| {})
}

fn cmaes(f: &dyn Objective, start: &[f64], tol: f64) -> ContinuousOutcome {
    let c = CmaEs {
        options: CmaEsOptions {
            sigma: vec![1.0; start.len()],
            population: None,
            seed: 7,
        },
    };
    c.minimise(f, start, &stop(start.len(), tol), &mut |_| {})
}

fn stop(n: usize, tol: f64) -> StopRule {
    StopRule {
        tolerance: vec![tol; n],
        max_iterations: 20_000,
    }
}

#[test]
fn every_continuous_optimiser_finds_the_known_minima() {
    let runs: [(&str, Run); 3] = [
        ("nelder-mead", nelder_mead),
        ("powell", powell),
        ("cma-es", cmaes),
    ];
    for (name, run) in runs {
        let s = run(&FnObjective::new(6, sphere), &[5.0; 6], 1e-7);
        assert_eq!(
            s.termination,
            super::Termination::Converged,
            "{name} sphere"
        );
        for (i, v) in s.best.iter().enumerate() {
            assert!(
                (v - (i + 1) as f64).abs() < 1e-4,
                "{name} sphere {:?}",
                s.best
            );
        }
        let r = run(&FnObjective::new(2, rosenbrock), &[-1.2, 1.0], 1e-9);
        assert_eq!(
            r.termination,
            super::Termination::Converged,
            "{name} rosenbrock"
        );
        assert!(
            (r.best[0] - 1.0).abs() < 1e-4 && (r.best[1] - 1.0).abs() < 1e-4,
            "{name} rosenbrock {:?}",
            r.best
        );
        let e = run(&FnObjective::new(6, rotated_ellipsoid), &[2.0; 6], 1e-8);
        for v in &e.best {
            assert!((v - 0.5).abs() < 1e-3, "{name} ellipsoid {:?}", e.best);
        }
        assert!(e.cost < 1e-6, "{name} ellipsoid cost {}", e.cost);
    }
}

#[test]
fn cmaes_is_reproducible_from_its_seed() {
    let f = FnObjective::new(6, rotated_ellipsoid);
    assert_eq!(
        cmaes(&f, &[2.0; 6], 1e-6).best,
        cmaes(&f, &[2.0; 6], 1e-6).best
    );
}
