//! CMA-ES: the covariance matrix adaptation evolution strategy.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use super::{
    ContinuousOptimizer, ContinuousOutcome as Outcome, IterationRecord, Objective, StopRule,
};

/// CMA-ES settings.
#[derive(Clone, Debug, PartialEq)]
pub struct CmaEsOptions {
    /// Initial standard deviation per parameter (for registration: the search ranges).
    pub sigma: Vec<f64>,
    /// Offspring per generation, lambda; `None`: `4 + floor(3 ln n)` (9 for six parameters).
    pub population: Option<usize>,
    /// Seed of the sampling, for reproducible runs.
    pub seed: u64,
}

/// The (mu/mu_w, lambda)-CMA-ES of Hansen, "The CMA Evolution Strategy: A Tutorial"
/// (arXiv:1604.00772), with its default parameters: weighted recombination of the best half,
/// cumulative step-size adaptation, rank-one and rank-mu covariance updates. It works in
/// coordinates scaled by `sigma` (so the search starts isotropic there), evaluates each
/// generation in one batch (one DRR batch per view for registration), and returns the best
/// point evaluated. It stops when the search distribution's standard deviation of every
/// parameter is within its tolerance, or at the generation limit. xreg uses it for large
/// initial offsets.
#[derive(Clone, Debug)]
pub struct CmaEs {
    /// Settings.
    pub options: CmaEsOptions,
}

/// The strategy's constants (Hansen's defaults for `n` parameters and `lambda` offspring).
struct Strategy {
    n: usize,
    lambda: usize,
    mu: usize,
    weights: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    chi_n: f64,
}

impl Strategy {
    fn new(n: usize, lambda: usize) -> Self {
        let nf = n as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (0..mu)
            .map(|i| (mu as f64 + 0.5).ln() - ((i + 1) as f64).ln())
            .collect();
        let wsum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / wsum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu =
            (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Self {
            n,
            lambda,
            mu,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
        }
    }
}

/// The distribution: mean, step size, covariance and evolution paths (in scaled units).
struct Search {
    mean: DVector<f64>,
    sigma: f64,
    cov: DMatrix<f64>,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
}

impl Search {
    /// Move the mean, the paths, the covariance and the step size after a generation whose
    /// steps `ys` ranked `order` (best first), `b`, `d` the covariance's eigen-decomposition.
    fn update(
        &mut self,
        s: &Strategy,
        ys: &[DVector<f64>],
        order: &[usize],
        (b, d): (&DMatrix<f64>, &DVector<f64>),
        generation: usize,
    ) {
        let (n, nf) = (s.n, s.n as f64);
        let y_w: DVector<f64> = order[..s.mu]
            .iter()
            .zip(&s.weights)
            .map(|(&k, w)| &ys[k] * *w)
            .fold(DVector::zeros(n), |a, b| a + b);
        self.mean += &y_w * self.sigma;
        // C^(-1/2) y_w = B D^-1 B^T y_w.
        let inv_sqrt_c_yw = b * (b.transpose() * &y_w).component_div(d);
        self.p_sigma = &self.p_sigma * (1.0 - s.c_sigma)
            + inv_sqrt_c_yw * (s.c_sigma * (2.0 - s.c_sigma) * s.mu_eff).sqrt();
        let h_sigma = self.p_sigma.norm()
            / (1.0 - (1.0 - s.c_sigma).powi(2 * (generation as i32 + 1))).sqrt()
            < (1.4 + 2.0 / (nf + 1.0)) * s.chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        self.p_c =
            &self.p_c * (1.0 - s.c_c) + &y_w * (h * (s.c_c * (2.0 - s.c_c) * s.mu_eff).sqrt());
        let rank_mu = order[..s.mu]
            .iter()
            .zip(&s.weights)
            .map(|(&k, w)| &ys[k] * ys[k].transpose() * *w)
            .fold(DMatrix::zeros(n, n), |a, b| a + b);
        let cov = &self.cov * (1.0 - s.c_1 - s.c_mu)
            + (&self.p_c * self.p_c.transpose() + &self.cov * ((1.0 - h) * s.c_c * (2.0 - s.c_c)))
                * s.c_1
            + rank_mu * s.c_mu;
        self.cov = (&cov + cov.transpose()) * 0.5;
        self.sigma *= ((s.c_sigma / s.d_sigma) * (self.p_sigma.norm() / s.chi_n - 1.0)).exp();
    }

    /// The standard deviation per parameter, in parameter units.
    fn sd(&self, scale: &DVector<f64>) -> Vec<f64> {
        (0..scale.len())
            .map(|i| self.sigma * self.cov[(i, i)].sqrt() * scale[i])
            .collect()
    }
}

impl ContinuousOptimizer for CmaEs {
    fn minimise(
        &self,
        objective: &dyn Objective,
        start: &[f64],
        stop: &StopRule,
        on_iteration: &mut dyn FnMut(&IterationRecord),
    ) -> Outcome {
        let n = start.len();
        let o = &self.options;
        assert_eq!(o.sigma.len(), n, "one sigma per parameter");
        assert_eq!(stop.tolerance.len(), n, "one tolerance per parameter");
        let lambda = o
            .population
            .unwrap_or(4 + (3.0 * (n as f64).ln()).floor() as usize)
            .max(2);
        let strategy = Strategy::new(n, lambda);
        let scale = DVector::from_vec(o.sigma.clone());
        let to_params =
            |y: &DVector<f64>| -> Vec<f64> { (0..n).map(|i| start[i] + y[i] * scale[i]).collect() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(o.seed);
        let mut dist = Search {
            mean: DVector::<f64>::zeros(n),
            sigma: 1.0,
            cov: DMatrix::<f64>::identity(n, n),
            p_sigma: DVector::<f64>::zeros(n),
            p_c: DVector::<f64>::zeros(n),
        };
        let mut best = (start.to_vec(), objective.cost(start));
        let mut evaluations = 1;
        let mut generation = 0;
        let converged = loop {
            let eig = SymmetricEigen::new(dist.cov.clone());
            let d = eig.eigenvalues.map(|v| v.max(1e-30).sqrt());
            let b = eig.eigenvectors;
            if dist
                .sd(&scale)
                .iter()
                .zip(&stop.tolerance)
                .all(|(s, t)| s <= t)
            {
                break true;
            }
            if generation >= stop.max_iterations {
                break false;
            }
            let zs: Vec<DVector<f64>> = (0..strategy.lambda)
                .map(|_| DVector::from_fn(n, |_, _| StandardNormal.sample(&mut rng)))
                .collect();
            let ys: Vec<DVector<f64>> = zs.iter().map(|z| &b * d.component_mul(z)).collect();
            let points: Vec<Vec<f64>> = ys
                .iter()
                .map(|y| to_params(&(&dist.mean + y * dist.sigma)))
                .collect();
            let costs = objective.cost_batch(&points);
            evaluations += strategy.lambda;
            let mut order: Vec<usize> = (0..strategy.lambda).collect();
            order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
            if costs[order[0]] < best.1 {
                best = (points[order[0]].clone(), costs[order[0]]);
            }
            dist.update(&strategy, &ys, &order, (&b, &d), generation);
            generation += 1;
            on_iteration(&IterationRecord {
                level: 0,
                iteration: generation - 1,
                cost: best.1,
                params: best.0.clone(),
                scale: dist.sd(&scale),
                evaluations,
            });
        };
        Outcome {
            best: best.0,
            cost: best.1,
            evaluations,
            iterations: generation,
            termination: super::Termination::from_converged(converged),
        }
    }
}
