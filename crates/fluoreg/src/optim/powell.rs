//! Powell's direction-set method with Brent line searches.

use super::{
    ContinuousOptimizer, ContinuousOutcome as Outcome, IterationRecord, Objective, StopRule,
};

/// Powell's conjugate direction method (Powell, Computer Journal 7(2), 1964), in the form of
/// Press et al., Numerical Recipes, 3rd ed., section 10.7: each iteration minimises along
/// every direction in turn with Brent's method (Brent, "Algorithms for Minimization without
/// Derivatives", 1973), then replaces the direction of largest decrease by the iteration's
/// overall displacement unless the extrapolation test says that would make the set
/// degenerate. Directions start as the axes scaled by `initial_steps`. It stops when an
/// iteration moves no parameter by more than its tolerance, or at the iteration limit.
#[derive(Clone, Debug, PartialEq)]
pub struct Powell {
    /// The initial direction lengths per parameter (for registration: the search ranges).
    pub initial_steps: Vec<f64>,
}

/// Function evaluations along a line `x + t d`.
struct Line<'a> {
    objective: &'a dyn Objective,
    x: &'a [f64],
    d: &'a [f64],
    evaluations: usize,
}

impl Line<'_> {
    fn at(&self, t: f64) -> Vec<f64> {
        self.x.iter().zip(self.d).map(|(x, d)| x + t * d).collect()
    }

    fn f(&mut self, t: f64) -> f64 {
        self.evaluations += 1;
        self.objective.cost(&self.at(t))
    }

    /// Bracket a minimum from `t = 0` (cost `f0`) by golden expansion: `(a, b, c)` with
    /// `f(b) <= f(a), f(c)`.
    fn bracket(&mut self, f0: f64) -> (f64, f64, f64, f64) {
        const GOLD: f64 = 1.618_033_988_749_895;
        let (mut a, mut fa) = (0.0, f0);
        let (mut b, mut fb) = (1.0, self.f(1.0));
        if fb > fa {
            std::mem::swap(&mut a, &mut b);
            std::mem::swap(&mut fa, &mut fb);
        }
        let mut c = b + GOLD * (b - a);
        let mut fc = self.f(c);
        let mut guard = 0;
        while fb > fc && guard < 50 {
            (a, fa, b, fb) = (b, fb, c, fc);
            c = b + GOLD * (b - a);
            fc = self.f(c);
            guard += 1;
        }
        let _ = fa;
        (a, b, c, fb)
    }

    /// Brent's method on the bracket, to an absolute tolerance `tol` in `t`.
    fn brent(&mut self, a: f64, b: f64, c: f64, fb: f64, tol: f64) -> (f64, f64) {
        const CGOLD: f64 = 0.381_966_011_250_105;
        let (mut lo, mut hi) = if a < c { (a, c) } else { (c, a) };
        let (mut x, mut w, mut v) = (b, b, b);
        let (mut fx, mut fw, mut fv) = (fb, fb, fb);
        let (mut d, mut e) = (0.0f64, 0.0f64);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            let tol1 = tol + 1e-10 * x.abs();
            let tol2 = 2.0 * tol1;
            if (x - mid).abs() <= tol2 - 0.5 * (hi - lo) {
                break;
            }
            let mut golden = true;
            if e.abs() > tol1 {
                // Parabola through x, w, v.
                let r = (x - w) * (fx - fv);
                let mut q = (x - v) * (fx - fw);
                let mut p = (x - v) * q - (x - w) * r;
                q = 2.0 * (q - r);
                if q > 0.0 {
                    p = -p;
                }
                q = q.abs();
                let e_old = e;
                if p.abs() < (0.5 * q * e_old).abs() && p > q * (lo - x) && p < q * (hi - x) {
                    e = d;
                    d = p / q;
                    let u = x + d;
                    if u - lo < tol2 || hi - u < tol2 {
                        d = if mid >= x { tol1 } else { -tol1 };
                    }
                    golden = false;
                }
            }
            if golden {
                e = if x >= mid { lo - x } else { hi - x };
                d = CGOLD * e;
            }
            let u = if d.abs() >= tol1 {
                x + d
            } else {
                x + tol1.copysign(d)
            };
            let fu = self.f(u);
            if fu <= fx {
                if u >= x {
                    lo = x;
                } else {
                    hi = x;
                }
                (v, fv, w, fw, x, fx) = (w, fw, x, fx, u, fu);
            } else {
                if u < x {
                    lo = u;
                } else {
                    hi = u;
                }
                if fu <= fw || w == x {
                    (v, fv, w, fw) = (w, fw, u, fu);
                } else if fu <= fv || v == x || v == w {
                    (v, fv) = (u, fu);
                }
            }
        }
        (x, fx)
    }
}

impl ContinuousOptimizer for Powell {
    fn minimise(
        &self,
        objective: &dyn Objective,
        start: &[f64],
        stop: &StopRule,
        on_iteration: &mut dyn FnMut(&IterationRecord),
    ) -> Outcome {
        let n = start.len();
        assert_eq!(
            self.initial_steps.len(),
            n,
            "one initial step per parameter"
        );
        assert_eq!(stop.tolerance.len(), n, "one tolerance per parameter");
        let mut dirs: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                let mut d = vec![0.0; n];
                d[i] = self.initial_steps[i];
                d
            })
            .collect();
        let mut x = start.to_vec();
        let mut fx = objective.cost(&x);
        let mut evaluations = 1;
        let mut iterations = 0;
        // Line tolerance in t: a tenth of the tightest parameter tolerance along d.
        let line_tol = |d: &[f64]| -> f64 {
            d.iter()
                .zip(&stop.tolerance)
                .filter(|(d, _)| d.abs() > 0.0)
                .map(|(d, t)| t / d.abs())
                .fold(f64::INFINITY, f64::min)
                .min(1.0)
                * 0.1
        };
        let minimise_along = |x: &mut Vec<f64>, fx: &mut f64, d: &[f64], evals: &mut usize| {
            let mut line = Line {
                objective,
                x,
                d,
                evaluations: 0,
            };
            let (a, b, c, fb) = line.bracket(*fx);
            let (t, ft) = line.brent(a, b, c, fb, line_tol(d));
            *evals += line.evaluations;
            if ft < *fx {
                *x = line.at(t);
                *fx = ft;
            }
        };
        let converged = loop {
            if iterations >= stop.max_iterations {
                break false;
            }
            let (x0, f0) = (x.clone(), fx);
            let (mut biggest, mut biggest_drop) = (0, 0.0);
            for (i, d) in dirs.iter().enumerate() {
                let before = fx;
                minimise_along(&mut x, &mut fx, d, &mut evaluations);
                if before - fx > biggest_drop {
                    (biggest, biggest_drop) = (i, before - fx);
                }
            }
            iterations += 1;
            let moved: Vec<f64> = x.iter().zip(&x0).map(|(a, b)| a - b).collect();
            let small = moved
                .iter()
                .zip(&stop.tolerance)
                .all(|(m, t)| m.abs() <= *t);
            if !small {
                let extrapolated: Vec<f64> = x.iter().zip(&x0).map(|(a, b)| 2.0 * a - b).collect();
                let fe = objective.cost(&extrapolated);
                evaluations += 1;
                if fe < f0 {
                    let t = 2.0 * (f0 - 2.0 * fx + fe) * (f0 - fx - biggest_drop).powi(2)
                        - biggest_drop * (f0 - fe).powi(2);
                    if t < 0.0 {
                        minimise_along(&mut x, &mut fx, &moved, &mut evaluations);
                        dirs[biggest] = dirs[n - 1].clone();
                        dirs[n - 1] = moved.clone();
                    }
                }
            }
            on_iteration(&IterationRecord {
                level: 0,
                iteration: iterations - 1,
                cost: fx,
                params: x.clone(),
                scale: moved.iter().map(|m| m.abs()).collect(),
                evaluations,
            });
            if small {
                break true;
            }
        };
        Outcome {
            best: x,
            cost: fx,
            evaluations,
            iterations,
            termination: super::Termination::from_converged(converged),
        }
    }
}
