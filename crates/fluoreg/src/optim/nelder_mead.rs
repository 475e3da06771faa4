//! The Nelder-Mead downhill simplex.

use super::{ContinuousOptimizer, ContinuousOutcome, IterationRecord, Objective, StopRule};

/// Nelder-Mead settings: the standard coefficients of Nelder and Mead (Computer Journal 7,
/// 1965) in the form of Lagarias et al. (SIAM J. Optim. 9, 1998).
#[derive(Clone, Debug, PartialEq)]
pub struct NelderMeadOptions {
    /// Initial simplex: vertex `i` is the start plus `initial_steps[i]` along axis `i`. For
    /// registration these equal the MRF ranges, as in Zikic et al.'s comparison.
    pub initial_steps: Vec<f64>,
    /// Reflection coefficient (1).
    pub reflection: f64,
    /// Expansion coefficient (2).
    pub expansion: f64,
    /// Contraction coefficient (0.5).
    pub contraction: f64,
    /// Shrink coefficient (0.5).
    pub shrink: f64,
}

impl NelderMeadOptions {
    /// Standard coefficients with the given initial steps.
    pub fn new(initial_steps: Vec<f64>) -> Self {
        Self {
            initial_steps,
            reflection: 1.0,
            expansion: 2.0,
            contraction: 0.5,
            shrink: 0.5,
        }
    }
}

/// The Nelder-Mead simplex method.
///
/// Each iteration orders the vertices, reflects the worst through the centroid of the others
/// and, depending on the reflected cost, expands, contracts outside or inside, or shrinks the
/// simplex towards the best vertex. It stops when, for every parameter, all vertices lie
/// within the tolerance of the best one, or after `max_iterations`.
#[derive(Clone, Debug)]
pub struct NelderMead {
    /// Settings.
    pub options: NelderMeadOptions,
}

/// The simplex: `n + 1` vertices and their costs.
struct Simplex {
    vertices: Vec<Vec<f64>>,
    costs: Vec<f64>,
}

impl Simplex {
    /// Order the vertices by cost, best first.
    fn sort(&mut self) {
        let mut order: Vec<usize> = (0..self.vertices.len()).collect();
        order.sort_by(|&a, &b| self.costs[a].total_cmp(&self.costs[b]));
        self.vertices = order.iter().map(|&i| self.vertices[i].clone()).collect();
        self.costs = order.iter().map(|&i| self.costs[i]).collect();
    }

    /// Per parameter, the largest distance of a vertex from the first one.
    fn extent(&self) -> Vec<f64> {
        let s = &self.vertices;
        (0..s[0].len())
            .map(|i| s.iter().map(|v| (v[i] - s[0][i]).abs()).fold(0.0, f64::max))
            .collect()
    }

    /// The index of the lowest cost.
    fn best(&self) -> usize {
        (0..self.costs.len())
            .min_by(|&a, &b| self.costs[a].total_cmp(&self.costs[b]))
            .unwrap_or(0)
    }

    /// Replace the worst vertex.
    fn accept(&mut self, p: Vec<f64>, f: f64) {
        let n = self.vertices.len() - 1;
        self.vertices[n] = p;
        self.costs[n] = f;
    }

    /// One Nelder-Mead step on a sorted simplex: reflect the worst vertex through the
    /// centroid of the others, then expand, contract (outside or inside) or shrink towards
    /// the best vertex. Returns the cost evaluations used.
    fn step(&mut self, objective: &dyn Objective, o: &NelderMeadOptions) -> usize {
        let n = self.vertices.len() - 1;
        let centroid: Vec<f64> = (0..n)
            .map(|i| self.vertices[..n].iter().map(|v| v[i]).sum::<f64>() / n as f64)
            .collect();
        let worst_vertex = self.vertices[n].clone();
        let along = |t: f64| -> Vec<f64> {
            (0..n)
                .map(|i| centroid[i] + t * (worst_vertex[i] - centroid[i]))
                .collect()
        };
        let reflected = along(-o.reflection);
        let fr = objective.cost(&reflected);
        let (best, second_worst, worst) = (self.costs[0], self.costs[n - 1], self.costs[n]);
        if fr < best {
            let expanded = along(-o.reflection * o.expansion);
            let fe = objective.cost(&expanded);
            if fe < fr {
                self.accept(expanded, fe);
            } else {
                self.accept(reflected, fr);
            }
            return 2;
        }
        if fr < second_worst {
            self.accept(reflected, fr);
            return 1;
        }
        let (contracted, limit) = if fr < worst {
            (along(-o.reflection * o.contraction), fr)
        } else {
            (along(o.contraction), worst)
        };
        let fc = objective.cost(&contracted);
        if fc < limit {
            self.accept(contracted, fc);
            return 2;
        }
        let x0 = self.vertices[0].clone();
        for v in self.vertices.iter_mut().skip(1) {
            for i in 0..n {
                v[i] = x0[i] + o.shrink * (v[i] - x0[i]);
            }
        }
        let shrunk = objective.cost_batch(&self.vertices[1..]);
        self.costs[1..].copy_from_slice(&shrunk);
        2 + n
    }
}

impl ContinuousOptimizer for NelderMead {
    fn minimise(
        &self,
        objective: &dyn Objective,
        start: &[f64],
        stop: &StopRule,
        on_iteration: &mut dyn FnMut(&IterationRecord),
    ) -> ContinuousOutcome {
        let n = start.len();
        let o = &self.options;
        assert_eq!(o.initial_steps.len(), n, "one initial step per parameter");
        assert_eq!(stop.tolerance.len(), n, "one tolerance per parameter");
        let mut vertices: Vec<Vec<f64>> = vec![start.to_vec()];
        for i in 0..n {
            let mut v = start.to_vec();
            v[i] += o.initial_steps[i];
            vertices.push(v);
        }
        let costs = objective.cost_batch(&vertices);
        let mut simplex = Simplex { vertices, costs };
        let mut evaluations = n + 1;
        let mut iterations = 0;
        let converged = loop {
            simplex.sort();
            let scale = simplex.extent();
            if scale.iter().zip(&stop.tolerance).all(|(s, t)| s <= t) {
                break true;
            }
            if iterations >= stop.max_iterations {
                break false;
            }
            evaluations += simplex.step(objective, o);
            iterations += 1;
            let best = simplex.best();
            on_iteration(&IterationRecord {
                level: 0,
                iteration: iterations - 1,
                cost: simplex.costs[best],
                params: simplex.vertices[best].clone(),
                scale: simplex.extent(),
                evaluations,
            });
        };
        ContinuousOutcome {
            best: simplex.vertices[0].clone(),
            cost: simplex.costs[0],
            evaluations,
            iterations,
            termination: super::Termination::from_converged(converged),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::{ContinuousOptimizer, FnObjective};

    fn run(f: &dyn Objective, start: &[f64], step: f64, tol: f64) -> ContinuousOutcome {
        let nm = NelderMead {
            options: NelderMeadOptions::new(vec![step; start.len()]),
        };
        let stop = StopRule {
            tolerance: vec![tol; start.len()],
            max_iterations: 20_000,
        };
        nm.minimise(f, start, &stop, &mut |_| {})
    }

    #[test]
    fn finds_the_minimum_of_a_shifted_sphere() {
        let f = FnObjective::new(6, |x: &[f64]| {
            x.iter()
                .enumerate()
                .map(|(i, v)| (v - i as f64).powi(2))
                .sum()
        });
        let out = run(&f, &[5.0; 6], 1.0, 1e-7);
        assert_eq!(out.termination, crate::optim::Termination::Converged);
        for (i, v) in out.best.iter().enumerate() {
            assert!((v - i as f64).abs() < 1e-5, "{:?}", out.best);
        }
    }

    #[test]
    fn finds_the_rosenbrock_valley_minimum() {
        let f = FnObjective::new(2, |x: &[f64]| {
            100.0 * (x[1] - x[0] * x[0]).powi(2) + (1.0 - x[0]).powi(2)
        });
        let out = run(&f, &[-1.2, 1.0], 0.5, 1e-9);
        assert_eq!(out.termination, crate::optim::Termination::Converged);
        assert!((out.best[0] - 1.0).abs() < 1e-5 && (out.best[1] - 1.0).abs() < 1e-5);
    }

    #[test]
    fn stops_at_the_iteration_limit() {
        let f = FnObjective::new(2, |x: &[f64]| x[0] * x[0] + x[1] * x[1]);
        let nm = NelderMead {
            options: NelderMeadOptions::new(vec![1.0, 1.0]),
        };
        let stop = StopRule {
            tolerance: vec![0.0, 0.0],
            max_iterations: 5,
        };
        let mut seen = 0;
        let out = nm.minimise(&f, &[3.0, 3.0], &stop, &mut |_| seen += 1);
        assert_eq!(out.termination, crate::optim::Termination::IterationLimit);
        assert_eq!((out.iterations, seen), (5, 5));
    }
}
