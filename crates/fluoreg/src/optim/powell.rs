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

/// The line search's tolerance in `t` along `d`: a tenth of the tightest parameter
/// tolerance along it (at most 0.1).
fn line_tolerance(d: &[f64], tolerance: &[f64]) -> f64 {
    d.iter()
        .zip(tolerance)
        .filter(|(d, _)| d.abs() > 0.0)
        .map(|(d, t)| t / d.abs())
        .fold(f64::INFINITY, f64::min)
        .min(1.0)
        * 0.1
}

/// Bracket and Brent-minimise along `d` from `x`; move there when the cost drops.
fn minimise_along(
    objective: &dyn Objective,
    x: &mut Vec<f64>,
    fx: &mut f64,
    d: &[f64],
    tolerance: &[f64],
    evaluations: &mut usize,
) {
    let mut line = Line {
        objective,
        x,
        d,
        evaluations: 0,
    };
    let (a, b, c, fb) = line.bracket(*fx);
    let (t, ft) = line.brent(a, b, c, fb, line_tolerance(d, tolerance));
    *evaluations += line.evaluations;
    if ft < *fx {
        *x = line.at(t);
        *fx = ft;
    }
}

/// The state of Powell's method between iterations.
struct Search<'a> {
    objective: &'a dyn Objective,
    tolerance: &'a [f64],
    dirs: Vec<Vec<f64>>,
    x: Vec<f64>,
    fx: f64,
    evaluations: usize,
}

impl Search<'_> {
    /// One iteration: a line search along every direction, then Powell's test for replacing
    /// the direction of the largest drop by the iteration's net move. Returns the move.
    fn iterate(&mut self) -> Vec<f64> {
        let (x0, f0) = (self.x.clone(), self.fx);
        let (mut biggest, mut biggest_drop) = (0, 0.0);
        for (i, d) in self.dirs.iter().enumerate() {
            let before = self.fx;
            minimise_along(
                self.objective,
                &mut self.x,
                &mut self.fx,
                d,
                self.tolerance,
                &mut self.evaluations,
            );
            if before - self.fx > biggest_drop {
                (biggest, biggest_drop) = (i, before - self.fx);
            }
        }
        let moved: Vec<f64> = self.x.iter().zip(&x0).map(|(a, b)| a - b).collect();
        if self.is_small(&moved) {
            return moved;
        }
        let extrapolated: Vec<f64> = self.x.iter().zip(&x0).map(|(a, b)| 2.0 * a - b).collect();
        let fe = self.objective.cost(&extrapolated);
        self.evaluations += 1;
        let fx = self.fx;
        if fe < f0 {
            let t = 2.0 * (f0 - 2.0 * fx + fe) * (f0 - fx - biggest_drop).powi(2)
                - biggest_drop * (f0 - fe).powi(2);
            if t < 0.0 {
                minimise_along(
                    self.objective,
                    &mut self.x,
                    &mut self.fx,
                    &moved,
                    self.tolerance,
                    &mut self.evaluations,
                );
                let n = self.dirs.len();
                self.dirs[biggest] = self.dirs[n - 1].clone();
                self.dirs[n - 1] = moved.clone();
            }
        }
        moved
    }

    /// Every parameter moved by at most its tolerance.
    fn is_small(&self, moved: &[f64]) -> bool {
        moved.iter().zip(self.tolerance).all(|(m, t)| m.abs() <= *t)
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
        let dirs: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                let mut d = vec![0.0; n];
                d[i] = self.initial_steps[i];
                d
            })
            .collect();
        let mut search = Search {
            objective,
            tolerance: &stop.tolerance,
            dirs,
            x: start.to_vec(),
            fx: objective.cost(start),
            evaluations: 1,
        };
        let mut iterations = 0;
        let converged = loop {
            if iterations >= stop.max_iterations {
                break false;
            }
            let moved = search.iterate();
            iterations += 1;
            on_iteration(&IterationRecord {
                level: 0,
                iteration: iterations - 1,
                cost: search.fx,
                params: search.x.clone(),
                scale: moved.iter().map(|m| m.abs()).collect(),
                evaluations: search.evaluations,
            });
            if search.is_small(&moved) {
                break true;
            }
        };
        Outcome {
            best: search.x,
            cost: search.fx,
            evaluations: search.evaluations,
            iterations,
            termination: super::Termination::from_converged(converged),
        }
    }
}
