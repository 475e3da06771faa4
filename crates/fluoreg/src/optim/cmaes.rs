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
        let nf = n as f64;
        let lambda = o
            .population
            .unwrap_or(4 + (3.0 * nf.ln()).floor() as usize)
            .max(2);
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

        let scale = DVector::from_vec(o.sigma.clone());
        let to_params =
            |y: &DVector<f64>| -> Vec<f64> { (0..n).map(|i| start[i] + y[i] * scale[i]).collect() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(o.seed);
        let mut mean = DVector::<f64>::zeros(n);
        let mut sigma = 1.0f64;
        let mut cov = DMatrix::<f64>::identity(n, n);
        let (mut p_sigma, mut p_c) = (DVector::<f64>::zeros(n), DVector::<f64>::zeros(n));
        let mut best = (start.to_vec(), objective.cost(start));
        let mut evaluations = 1;
        let mut generation = 0;
        let converged = loop {
            let eig = SymmetricEigen::new(cov.clone());
            let d = eig.eigenvalues.map(|v| v.max(1e-30).sqrt());
            let b = eig.eigenvectors;
            let sd: Vec<f64> = (0..n)
                .map(|i| sigma * cov[(i, i)].sqrt() * scale[i])
                .collect();
            if sd.iter().zip(&stop.tolerance).all(|(s, t)| s <= t) {
                break true;
            }
            if generation >= stop.max_iterations {
                break false;
            }
            let zs: Vec<DVector<f64>> = (0..lambda)
                .map(|_| DVector::from_fn(n, |_, _| StandardNormal.sample(&mut rng)))
                .collect();
            let ys: Vec<DVector<f64>> = zs.iter().map(|z| &b * d.component_mul(z)).collect();
            let points: Vec<Vec<f64>> =
                ys.iter().map(|y| to_params(&(&mean + y * sigma))).collect();
            let costs = objective.cost_batch(&points);
            evaluations += lambda;
            let mut order: Vec<usize> = (0..lambda).collect();
            order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
            if costs[order[0]] < best.1 {
                best = (points[order[0]].clone(), costs[order[0]]);
            }
            let y_w: DVector<f64> = order[..mu]
                .iter()
                .zip(&weights)
                .map(|(&k, w)| &ys[k] * *w)
                .fold(DVector::zeros(n), |a, b| a + b);
            mean += &y_w * sigma;
            // C^(-1/2) y_w = B D^-1 B^T y_w.
            let inv_sqrt_c_yw = &b * (b.transpose() * &y_w).component_div(&d);
            p_sigma = &p_sigma * (1.0 - c_sigma)
                + inv_sqrt_c_yw * (c_sigma * (2.0 - c_sigma) * mu_eff).sqrt();
            let h_sigma = p_sigma.norm()
                / (1.0 - (1.0 - c_sigma).powi(2 * (generation as i32 + 1))).sqrt()
                < (1.4 + 2.0 / (nf + 1.0)) * chi_n;
            let h = if h_sigma { 1.0 } else { 0.0 };
            p_c = &p_c * (1.0 - c_c) + &y_w * (h * (c_c * (2.0 - c_c) * mu_eff).sqrt());
            let rank_mu = order[..mu]
                .iter()
                .zip(&weights)
                .map(|(&k, w)| &ys[k] * ys[k].transpose() * *w)
                .fold(DMatrix::zeros(n, n), |a, b| a + b);
            cov = &cov * (1.0 - c_1 - c_mu)
                + (&p_c * p_c.transpose() + &cov * ((1.0 - h) * c_c * (2.0 - c_c))) * c_1
                + rank_mu * c_mu;
            cov = (&cov + cov.transpose()) * 0.5;
            sigma *= ((c_sigma / d_sigma) * (p_sigma.norm() / chi_n - 1.0)).exp();
            generation += 1;
            on_iteration(&IterationRecord {
                level: 0,
                iteration: generation - 1,
                cost: best.1,
                params: best.0.clone(),
                scale: (0..n)
                    .map(|i| sigma * cov[(i, i)].sqrt() * scale[i])
                    .collect(),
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
