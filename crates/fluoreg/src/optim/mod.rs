//! Optimisers over a cost function of a few continuous parameters.
//!
//! The registration hands each optimiser an [`Objective`]: a cost that can be evaluated for a
//! batch of parameter vectors at once, which is how the MRF's pairwise tables (hundreds of
//! poses) and simplex shrink steps keep all cores busy.

pub mod cmaes;
pub mod mrf;
pub mod nelder_mead;
pub mod powell;
#[cfg(test)]
mod test_functions;

pub use cmaes::{CmaEs, CmaEsOptions};
pub use nelder_mead::{NelderMead, NelderMeadOptions};
pub use powell::Powell;

/// A cost to minimise over `dim()` parameters.
pub trait Objective: Sync {
    /// Number of parameters.
    fn dim(&self) -> usize;

    /// Costs of many parameter vectors (each of length `dim()`), in order.
    fn cost_batch(&self, points: &[Vec<f64>]) -> Vec<f64>;

    /// The cost of one parameter vector.
    fn cost(&self, x: &[f64]) -> f64 {
        self.cost_batch(&[x.to_vec()])[0]
    }
}

/// An [`Objective`] from a plain function, for analytic test problems.
#[cfg(test)]
pub(crate) struct FnObjective<F: Fn(&[f64]) -> f64 + Sync> {
    dim: usize,
    f: F,
}

#[cfg(test)]
impl<F: Fn(&[f64]) -> f64 + Sync> FnObjective<F> {
    /// Wrap `f` over `dim` parameters.
    pub fn new(dim: usize, f: F) -> Self {
        Self { dim, f }
    }
}

#[cfg(test)]
impl<F: Fn(&[f64]) -> f64 + Sync> Objective for FnObjective<F> {
    fn dim(&self) -> usize {
        self.dim
    }

    fn cost_batch(&self, points: &[Vec<f64>]) -> Vec<f64> {
        points.iter().map(|p| (self.f)(p)).collect()
    }
}

/// The result of one run of a continuous optimiser (Nelder-Mead, Powell, CMA-ES).
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuousOutcome {
    /// The best vertex.
    pub best: Vec<f64>,
    /// Its cost.
    pub cost: f64,
    /// Cost evaluations used.
    pub evaluations: usize,
    /// Iterations (reflection steps) made.
    pub iterations: usize,
    /// Why it stopped.
    pub termination: Termination,
}

crate::closed_choice! {
    /// Why an optimiser stopped on one pyramid level (recorded per level in the result).
    #[non_exhaustive]
    pub enum Termination as "termination" {
        /// Every parameter's search scale (MRF range, simplex extent, ...) reached the stop
        /// rule's tolerance.
        Converged = "converged",
        /// The iteration limit came first.
        IterationLimit = "iteration-limit",
        /// The staged MRF's early stop: the level's last iterations stopped lowering the
        /// cost (see `mrf::EARLY_STOP_FRACTION`).
        StoppedImproving = "stopped-improving",
    }
}

impl Termination {
    /// `Converged` when `converged`, else `IterationLimit`.
    pub fn from_converged(converged: bool) -> Self {
        if converged {
            Termination::Converged
        } else {
            Termination::IterationLimit
        }
    }
}

/// What an optimiser is told about the pyramid level it runs on.
#[derive(Clone, Copy, Debug)]
pub struct LevelPlan<'a> {
    /// The level's index: 0 is the finest (full resolution), level `l` is `2^l` times
    /// coarser. Levels run from the highest index down to 0.
    pub index: usize,
    /// When to stop on this level.
    pub stop: &'a StopRule,
    /// The initial search scale per parameter for an optimiser that restarts on every level:
    /// the search ranges on the coarsest level, the previous level's tolerance after it (the
    /// scale that level was resolved to).
    pub restart_scale: &'a [f64],
}

/// A level's outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelOutcome {
    /// The parameters found.
    pub params: Vec<f64>,
    /// Why the optimiser stopped.
    pub termination: Termination,
}

/// The optimiser of a registration, run once per pyramid level from coarse to fine. The MRF
/// keeps its label ranges across levels as its own state ([`MrfLevels`]); a continuous
/// optimiser restarts on each level at the plan's restart scale ([`EachLevel`]).
pub trait LevelOptimizer {
    /// Minimise `objective` (the level's cost) from `start`. `on_iteration` sees every
    /// iteration.
    fn optimise_level(
        &mut self,
        objective: &dyn Objective,
        start: &[f64],
        plan: &LevelPlan<'_>,
        on_iteration: &mut dyn FnMut(&IterationRecord),
    ) -> crate::Result<LevelOutcome>;
}

/// A continuous optimiser built afresh on every level by `build(initial_steps, level_index)`.
pub struct EachLevel<F>(pub F);

impl<F> LevelOptimizer for EachLevel<F>
where
    F: Fn(Vec<f64>, usize) -> Box<dyn ContinuousOptimizer>,
{
    fn optimise_level(
        &mut self,
        objective: &dyn Objective,
        start: &[f64],
        plan: &LevelPlan<'_>,
        on_iteration: &mut dyn FnMut(&IterationRecord),
    ) -> crate::Result<LevelOutcome> {
        let optimizer = (self.0)(plan.restart_scale.to_vec(), plan.index);
        let outcome = optimizer.minimise(objective, start, plan.stop, on_iteration);
        Ok(LevelOutcome {
            params: outcome.best,
            termination: outcome.termination,
        })
    }
}

/// A derivative-free optimiser of a continuous cost: Nelder-Mead, Powell, CMA-ES. They share
/// the stop rule and the iteration records, so the registration treats them alike.
pub trait ContinuousOptimizer {
    /// Minimise `objective` from `start`. `on_iteration` sees every iteration (with level 0;
    /// the caller sets the level it runs).
    fn minimise(
        &self,
        objective: &dyn Objective,
        start: &[f64],
        stop: &StopRule,
        on_iteration: &mut dyn FnMut(&IterationRecord),
    ) -> ContinuousOutcome;
}

/// When an optimiser run on one pyramid level stops.
#[derive(Clone, Debug, PartialEq)]
pub struct StopRule {
    /// Per parameter: stop once the search scale (MRF label range, simplex extent) of every
    /// parameter is at or below this.
    pub tolerance: Vec<f64>,
    /// Stop after this many iterations at the latest.
    pub max_iterations: usize,
}

/// One optimiser iteration, for traces and progress display.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct IterationRecord {
    /// Pyramid level (0 = finest).
    pub level: usize,
    /// Iteration number within the run, from 0.
    pub iteration: usize,
    /// The best cost known after this iteration. For the MRF with the paper's rule: the cost
    /// at the pose before its update, which the tables contain (that rule never evaluates the
    /// new pose); with the verified rule: the cost at the pose kept.
    pub cost: f64,
    /// The parameters after this iteration.
    pub params: Vec<f64>,
    /// The search scale per parameter after this iteration (MRF ranges, simplex extent).
    pub scale: Vec<f64>,
    /// Cost evaluations so far. An optimiser run alone counts its own run; the registration
    /// replaces it with its one count (the objectives' counters, all levels so far).
    pub evaluations: usize,
}
