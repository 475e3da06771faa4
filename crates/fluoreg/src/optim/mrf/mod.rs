//! The MRF optimisation of Zikic et al., "Markov Random Field Optimization for
//! Intensity-based 2D-3D Registration", SPIE Medical Imaging 2010.
//!
//! Each iteration samples every parameter's update `dp_i` at `L` (odd) values in
//! `[-r_i, +r_i]`, builds a fully connected pairwise MRF over the parameters whose edge table
//! `psi_ij(x_i, x_j)` is the cost of moving parameters `i` and `j` together (all others
//! unchanged), takes the labelling of minimum energy `E(x) = sum_(i<j) psi_ij(x_i, x_j)`,
//! updates `p += dp(x*)` and shrinks the ranges, `r *= alpha` (label space refinement).
//!
//! Each distinct pose is evaluated once: `1 + n (L-1) + n(n-1)/2 (L-1)^2` of them (577 for six
//! parameters and seven labels), because every table entry with a zero label repeats a pose
//! of a lower order.

pub mod bp;
pub mod exact;
pub mod expansion;
pub mod icm;
mod messages;
pub mod model;
#[cfg(test)]
mod solver_tests;
pub mod staged;
#[cfg(test)]
pub(crate) mod testing;
pub mod trws;

pub use bp::BeliefPropagation;
pub use exact::ExactSolver;
pub use expansion::Expansion;
pub use icm::Icm;
pub use model::{MrfSolver, PairwiseMrf, Solution};
pub use staged::StagedMrf;
pub use trws::TrwS;

use super::{
    IterationRecord, LevelOptimizer, LevelOutcome, LevelPlan, Objective, StopRule, Termination,
};
use crate::error::{Error, Result};

crate::closed_choice! {
    /// The MRF inference method of each iteration (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum MrfSolverChoice as "mrf_solver" {
        /// [`ExactSolver`]: branch and bound, the global minimum. The default.
        #[default]
        Exact = "exact",
        /// [`Expansion`]: expansion moves solved exactly (the paper's FastPD role).
        Expansion = "expansion",
        /// [`TrwS`]: tree-reweighted message passing, with a lower bound.
        TrwS = "trw-s",
        /// [`BeliefPropagation`]: loopy min-sum BP.
        Bp = "bp",
        /// [`Icm`]: iterated conditional modes.
        Icm = "icm",
    }
}

impl MrfSolverChoice {
    /// The solver with its default settings.
    pub fn build(&self) -> Box<dyn MrfSolver> {
        match self {
            MrfSolverChoice::Exact => Box::new(ExactSolver),
            MrfSolverChoice::Expansion => Box::new(Expansion::default()),
            MrfSolverChoice::TrwS => Box::new(TrwS::default()),
            MrfSolverChoice::Bp => Box::new(BeliefPropagation::default()),
            MrfSolverChoice::Icm => Box::new(Icm::default()),
        }
    }
}

crate::closed_choice! {
    /// How an iteration's update is applied (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum MrfUpdateRule as "mrf_rule" {
        /// The paper's: always `p += dp`, then shrink the ranges. The default.
        #[default]
        Paper = "paper",
        /// Evaluate the true multi-view cost at `p + dp` (one more cost evaluation) and move
        /// only if it is lower than at `p`; shrink the ranges either way.
        Verified = "verified",
    }
}

crate::closed_choice! {
    /// How the MRF's work is planned: how the label ranges change after each iteration,
    /// and for `staged` which pyramid levels the MRF runs on (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum MrfSchedule as "mrf_schedule" {
        /// The paper's label space refinement: every range shrinks, `r_i *= alpha`, whatever
        /// was chosen, on every pyramid level. A parameter can then travel at most
        /// `r0_i / (1 - alpha)` in all (about 2.9 `r0_i` for alpha = 0.66). The reference of
        /// every study (`mrf-paper` runs it whatever this setting says).
        Paper = "paper",
        /// Per parameter, from the label it chose: at an edge of its range (`|dp_i| = r_i`)
        /// the range grows, `r_i *= 1 / alpha`, up to `ADAPTIVE_MAX_GROWTH` times its
        /// initial value, so the search travels as far as the cost keeps falling; at the
        /// centre (no move) it shrinks twice as fast, `r_i *= alpha^2`; elsewhere as the
        /// paper's, `r_i *= alpha`. On every pyramid level.
        Adaptive = "adaptive",
        /// The default: the adaptive ranges on a pyramid up to `STAGED_EXTRA_LEVELS` deeper,
        /// the MRF only on the coarse levels (all its labels on the coarsest, 3 on the next),
        /// each stopped early when it stops improving (`EARLY_STOP_FRACTION`), then a
        /// Nelder-Mead finish on the finest `levels - 1` levels ([`StagedMrf`]); see
        /// docs/mrf-schedule.md.
        #[default]
        Staged = "staged",
    }
}

/// The staged schedule's early stop: a level ends when each of its last
/// `EARLY_STOP_ITERATIONS` iterations lowered the cost at the current pose by less than this
/// fraction of the level's whole decrease so far (scale-free: the cost's floor, set by noise
/// and the measure, cancels).
pub const EARLY_STOP_FRACTION: f64 = 0.05;
/// How many iterations in a row must fall short of `EARLY_STOP_FRACTION` (and the fewest
/// iterations a level makes before it may stop early).
pub const EARLY_STOP_ITERATIONS: usize = 2;

impl MrfSchedule {
    /// Whether a level stops when it stops improving.
    pub fn stops_early(self) -> bool {
        self == MrfSchedule::Staged
    }
}

/// Whether a level whose costs at the current pose, iteration by iteration, were `costs`
/// has stopped improving (see `EARLY_STOP_FRACTION`).
pub fn stopped_improving(costs: &[f64]) -> bool {
    let n = costs.len();
    if n < EARLY_STOP_ITERATIONS + 1 {
        return false;
    }
    let total = costs[0] - costs[n - 1];
    if !(total.is_finite() && total > 0.0) {
        // No decrease to measure against: stopped once the last iterations gained nothing.
        return costs[n - 1] >= costs[n - 1 - EARLY_STOP_ITERATIONS];
    }
    costs[n - 1 - EARLY_STOP_ITERATIONS..]
        .windows(2)
        .all(|w| w[0] - w[1] < EARLY_STOP_FRACTION * total)
}

/// The adaptive schedule's bound: no range grows past this multiple of its initial value.
pub const ADAPTIVE_MAX_GROWTH: f64 = 2.0;

impl MrfSchedule {
    /// The ranges after an iteration that chose `labels` (of `count` per parameter), from
    /// the ranges `ranges` the iteration used; `initial` bounds the adaptive growth.
    pub fn next_ranges(
        self,
        ranges: &mut [f64],
        labels: &[usize],
        count: usize,
        alpha: f64,
        initial: &[f64],
    ) {
        match self {
            MrfSchedule::Paper => {
                for r in ranges.iter_mut() {
                    *r *= alpha;
                }
            }
            MrfSchedule::Adaptive | MrfSchedule::Staged => {
                for (i, r) in ranges.iter_mut().enumerate() {
                    let label = labels[i];
                    *r = if label == 0 || label + 1 == count {
                        (*r / alpha).min(initial[i] * ADAPTIVE_MAX_GROWTH)
                    } else if label == count / 2 {
                        *r * alpha * alpha
                    } else {
                        *r * alpha
                    };
                }
            }
        }
    }
}

/// MRF settings. Defaults are the paper's: 7 labels, alpha 0.66, ranges 15 mm and 9 degrees,
/// exact inference, the paper's update rule.
#[derive(Clone, Debug, PartialEq)]
pub struct MrfOptions {
    /// Labels per parameter (odd, >= 3, so that 0 is a label).
    pub labels: usize,
    /// Range shrink factor per iteration, in (0, 1).
    pub alpha: f64,
    /// Initial half-ranges `r_i` of the updates (mm, degrees for poses).
    pub initial_ranges: Vec<f64>,
    /// Inference method.
    pub solver: MrfSolverChoice,
    /// Update rule.
    pub rule: MrfUpdateRule,
    /// How the ranges change per iteration.
    pub schedule: MrfSchedule,
}

impl Default for MrfOptions {
    fn default() -> Self {
        Self {
            labels: 7,
            alpha: 0.66,
            initial_ranges: vec![15.0, 15.0, 15.0, 9.0, 9.0, 9.0],
            solver: MrfSolverChoice::Exact,
            rule: MrfUpdateRule::Paper,
            schedule: MrfSchedule::Paper,
        }
    }
}

impl MrfOptions {
    /// Fails with the field named when a setting is out of range.
    pub fn validate(&self) -> Result<()> {
        if self.labels < 3 || self.labels.is_multiple_of(2) {
            return Err(Error::invalid(
                "mrf_labels",
                "an odd count >= 3",
                self.labels,
            ));
        }
        crate::limits::Limits::current().labels("mrf_labels", self.labels)?;
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return Err(Error::invalid(
                "mrf_alpha",
                "a factor in (0, 1)",
                self.alpha,
            ));
        }
        if let Some(r) = self
            .initial_ranges
            .iter()
            .find(|r| !(r.is_finite() && **r > 0.0))
        {
            return Err(Error::invalid("ranges", "finite ranges > 0", r));
        }
        Ok(())
    }
}

/// The number of distinct parameter vectors of one iteration:
/// `1 + n (L-1) + n (n-1) / 2 (L-1)^2`.
pub fn distinct_pose_count(parameters: usize, labels: usize) -> usize {
    let l = labels.saturating_sub(1);
    1 + parameters * l + parameters * (parameters - 1) / 2 * l * l
}

/// The ranges, carried across pyramid levels.
#[derive(Clone, Debug, PartialEq)]
pub struct MrfState {
    /// Current half-ranges per parameter.
    pub ranges: Vec<f64>,
    /// Iterations made so far (all levels).
    pub iterations: usize,
}

impl MrfState {
    /// The state before the first iteration.
    pub fn new(options: &MrfOptions) -> Self {
        Self {
            ranges: options.initial_ranges.clone(),
            iterations: 0,
        }
    }
}

/// One MRF iteration's outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct MrfStep {
    /// The chosen update.
    pub dp: Vec<f64>,
    /// The chosen label of each parameter (`labels / 2` is no move).
    pub labels: Vec<usize>,
    /// The minimum pairwise energy.
    pub energy: f64,
    /// The cost at the current parameters (the all-zero labelling's pose).
    pub cost_at_start: f64,
    /// The 15 (in general n(n-1)/2) tables, for inspection and solver studies.
    pub mrf: PairwiseMrf,
}

/// Where a table entry's pose is in the list of distinct poses.
struct PoseIndex {
    labels: usize,
    centre: usize,
    singles: Vec<usize>,
    pairs: Vec<Vec<usize>>,
}

impl PoseIndex {
    /// The distinct label assignments: the empty one, one per (parameter, non-zero label),
    /// one per (pair, non-zero label, non-zero label). Returns the index and the list of
    /// `(parameter, label)` assignments of every pose.
    fn build(n: usize, labels: usize) -> (Self, Vec<Vec<(usize, usize)>>) {
        let centre = labels / 2;
        let mut poses = vec![vec![]];
        let mut singles = vec![usize::MAX; n * labels];
        for i in 0..n {
            for l in (0..labels).filter(|&l| l != centre) {
                singles[i * labels + l] = poses.len();
                poses.push(vec![(i, l)]);
            }
        }
        let mut pairs = vec![vec![]; n * n];
        for i in 0..n {
            for j in i + 1..n {
                let mut table = vec![usize::MAX; labels * labels];
                for li in (0..labels).filter(|&l| l != centre) {
                    for lj in (0..labels).filter(|&l| l != centre) {
                        table[li * labels + lj] = poses.len();
                        poses.push(vec![(i, li), (j, lj)]);
                    }
                }
                pairs[i * n + j] = table;
            }
        }
        let index = Self {
            labels,
            centre,
            singles,
            pairs,
        };
        (index, poses)
    }

    /// The pose of table entry `(i, li), (j, lj)`, `i < j`.
    fn pose(&self, n: usize, i: usize, li: usize, j: usize, lj: usize) -> usize {
        match (li == self.centre, lj == self.centre) {
            (true, true) => 0,
            (true, false) => self.singles[j * self.labels + lj],
            (false, true) => self.singles[i * self.labels + li],
            (false, false) => self.pairs[i * n + j][li * self.labels + lj],
        }
    }
}

/// The label values of parameter `i`: `-r + 2 r l / (L - 1)`, `l = 0..L`.
fn label_value(range: f64, labels: usize, l: usize) -> f64 {
    -range + 2.0 * range * l as f64 / (labels - 1) as f64
}

/// One MRF iteration around `params` with the given ranges: evaluate the distinct poses in
/// one batch, fill the pairwise tables, and solve with `solver`. Fails when `labels` is not
/// odd and >= 3 (label 0 must be the no-move label) or there is not one range per parameter.
pub fn mrf_step(
    objective: &dyn Objective,
    params: &[f64],
    ranges: &[f64],
    labels: usize,
    solver: &dyn MrfSolver,
) -> Result<MrfStep> {
    if labels < 3 || labels.is_multiple_of(2) {
        return Err(Error::invalid("labels", "an odd count >= 3", labels));
    }
    if ranges.len() != params.len() {
        return Err(Error::SizeMismatch {
            what: "MRF ranges (one per parameter)".into(),
            expected: params.len(),
            got: ranges.len(),
        });
    }
    let n = params.len();
    let (index, assignments) = PoseIndex::build(n, labels);
    let points: Vec<Vec<f64>> = assignments
        .iter()
        .map(|a| {
            let mut p = params.to_vec();
            for &(i, l) in a {
                p[i] += label_value(ranges[i], labels, l);
            }
            p
        })
        .collect();
    let costs = objective.cost_batch(&points);
    let mut mrf = PairwiseMrf::new(vec![labels; n])?;
    for i in 0..n {
        for j in i + 1..n {
            let table = (0..labels * labels)
                .map(|k| costs[index.pose(n, i, k / labels, j, k % labels)])
                .map(|c| if c.is_finite() { c } else { f64::MAX / 1e3 })
                .collect();
            mrf.add_edge(i, j, table)?;
        }
    }
    let solution = solver.solve(&mrf);
    let dp = (0..n)
        .map(|i| label_value(ranges[i], labels, solution.labels[i]))
        .collect();
    Ok(MrfStep {
        dp,
        labels: solution.labels.clone(),
        energy: solution.energy,
        cost_at_start: costs[0],
        mrf,
    })
}

/// Run MRF iterations on one objective (one pyramid level) until every range is at or below
/// the stop rule's tolerance or its iteration limit. The update follows `options.rule` (the
/// paper's: always `p += dp`), then `r *= alpha`. The ranges carry over in `state` to the
/// next level. Each record's `evaluations` counts this run's cost evaluations.
/// Fails when the options are invalid (see [`MrfOptions::validate`]).
pub fn run_level(
    objective: &dyn Objective,
    start: &[f64],
    options: &MrfOptions,
    state: &mut MrfState,
    stop: &StopRule,
    level: usize,
    on_iteration: &mut dyn FnMut(&IterationRecord),
) -> Result<LevelOutcome> {
    options.validate()?;
    let mut params = start.to_vec();
    let mut iterations_here = 0;
    let mut evaluations = 0;
    let per_iteration = distinct_pose_count(params.len(), options.labels);
    let solver = options.solver.build();
    let converged = |ranges: &[f64]| ranges.iter().zip(&stop.tolerance).all(|(r, t)| r <= t);
    // The cost at the current pose before each iteration, and after the last.
    let mut costs = Vec::new();
    let mut stopped_early = false;
    while iterations_here < stop.max_iterations && !converged(&state.ranges) {
        let step = mrf_step(
            objective,
            &params,
            &state.ranges,
            options.labels,
            solver.as_ref(),
        )?;
        let candidate: Vec<f64> = params.iter().zip(&step.dp).map(|(p, d)| p + d).collect();
        evaluations += per_iteration;
        let mut cost = step.cost_at_start;
        match options.rule {
            MrfUpdateRule::Paper => params = candidate,
            MrfUpdateRule::Verified => {
                let c = objective.cost(&candidate);
                evaluations += 1;
                if c < step.cost_at_start {
                    params = candidate;
                    cost = c;
                }
            }
        }
        options.schedule.next_ranges(
            &mut state.ranges,
            &step.labels,
            options.labels,
            options.alpha,
            &options.initial_ranges,
        );
        on_iteration(&IterationRecord {
            level,
            iteration: state.iterations,
            cost,
            params: params.clone(),
            scale: state.ranges.clone(),
            evaluations,
        });
        state.iterations += 1;
        iterations_here += 1;
        if options.schedule.stops_early() {
            costs.push(step.cost_at_start);
            if stopped_improving(&costs) {
                stopped_early = true;
                break;
            }
        }
    }
    let termination = if stopped_early {
        Termination::StoppedImproving
    } else {
        Termination::from_converged(converged(&state.ranges))
    };
    Ok(LevelOutcome {
        params,
        termination,
    })
}

/// The MRF as a registration's level optimiser: its ranges ([`MrfState`]) carry from each
/// level to the next, so the plan's restart scale is not used.
#[derive(Clone, Debug, PartialEq)]
pub struct MrfLevels {
    /// The settings.
    pub options: MrfOptions,
    /// The ranges and the iteration count so far.
    pub state: MrfState,
}

impl MrfLevels {
    /// The MRF before its first level.
    pub fn new(options: MrfOptions) -> Self {
        let state = MrfState::new(&options);
        Self { options, state }
    }
}

impl LevelOptimizer for MrfLevels {
    fn optimise_level(
        &mut self,
        objective: &dyn Objective,
        start: &[f64],
        plan: &LevelPlan<'_>,
        on_iteration: &mut dyn FnMut(&IterationRecord),
    ) -> Result<LevelOutcome> {
        run_level(
            objective,
            start,
            &self.options,
            &mut self.state,
            plan.stop,
            plan.index,
            on_iteration,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::FnObjective;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn distinct_pose_count_is_577_for_seven_labels() {
        assert_eq!(distinct_pose_count(6, 7), 577);
        let (_, poses) = PoseIndex::build(6, 7);
        assert_eq!(poses.len(), 577);
        // All distinct.
        let mut sorted = poses.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 577);
        assert_eq!(distinct_pose_count(6, 3), 1 + 12 + 60);
    }

    #[test]
    fn one_step_evaluates_each_pose_once_and_fills_tables_consistently() {
        let calls = AtomicUsize::new(0);
        let f = FnObjective::new(6, |x: &[f64]| {
            calls.fetch_add(1, Ordering::Relaxed);
            x.iter()
                .enumerate()
                .map(|(i, v)| (i as f64 + 1.0) * (v - 1.0).powi(2))
                .sum()
        });
        let step = mrf_step(&f, &[0.0; 6], &[3.0; 6], 7, &ExactSolver).unwrap();
        assert_eq!(calls.load(Ordering::Relaxed), 577);
        // Labels are at -3, -2, ..., 3; the minimum of a separable quadratic picks +1 for each.
        assert_eq!(step.dp, vec![1.0; 6]);
        assert_eq!(step.cost_at_start, 21.0);
        // The entry (0 at label 6 = +3, 1 at centre) is the pose with only x0 moved.
        let e = &step.mrf.edges()[0];
        assert_eq!((e.a, e.b), (0, 1));
        assert_eq!(
            e.costs[6 * 7 + 3],
            4.0 + (2..=6).map(|i| i as f64).sum::<f64>()
        );
    }

    #[test]
    fn iterations_converge_on_a_coupled_quadratic() {
        // Coupled (non-separable) quadratic with minimum at (1, -2, 3, 0.5, -1, 2).
        let target = [1.0, -2.0, 3.0, 0.5, -1.0, 2.0];
        let f = FnObjective::new(6, move |x: &[f64]| {
            let d: Vec<f64> = x.iter().zip(&target).map(|(a, b)| a - b).collect();
            d.iter().map(|v| v * v).sum::<f64>()
                + 0.5 * (d[0] + d[3]).powi(2)
                + 0.3 * (d[1] - d[5]).powi(2)
        });
        let options = MrfOptions::default();
        let mut state = MrfState::new(&options);
        let stop = StopRule {
            tolerance: vec![1e-3; 6],
            max_iterations: 100,
        };
        let mut last_evaluations = 0;
        let out = run_level(&f, &[0.0; 6], &options, &mut state, &stop, 0, &mut |r| {
            last_evaluations = r.evaluations
        })
        .unwrap();
        for (a, b) in out.params.iter().zip(&target) {
            assert!((a - b).abs() < 0.02, "{:?}", out.params);
        }
        assert!(state.ranges.iter().all(|&r| r <= 1e-3));
        assert_eq!(out.termination, Termination::Converged);
        assert_eq!(last_evaluations, state.iterations * 577);
        let stop_early = StopRule {
            max_iterations: 2,
            ..stop
        };
        let mut state = MrfState::new(&options);
        let out = run_level(
            &f,
            &[0.0; 6],
            &options,
            &mut state,
            &stop_early,
            0,
            &mut |_| {},
        );
        assert_eq!(out.unwrap().termination, Termination::IterationLimit);
    }

    #[test]
    fn options_are_validated() {
        let mut o = MrfOptions::default();
        assert!(o.validate().is_ok());
        o.labels = 6;
        assert!(o.validate().unwrap_err().to_string().contains("labels"));
        let f = FnObjective::new(2, |x: &[f64]| x[0] + x[1]);
        assert!(mrf_step(&f, &[0.0; 2], &[1.0; 2], 4, &ExactSolver).is_err());
        assert!(mrf_step(&f, &[0.0; 2], &[1.0; 3], 5, &ExactSolver).is_err());
        o.labels = 5;
        o.alpha = 1.0;
        assert!(o.validate().unwrap_err().to_string().contains("alpha"));
    }

    #[test]
    fn the_adaptive_schedule_travels_past_the_papers_reach() {
        // Minimum 4 r0 away on every parameter: beyond r0 / (1 - alpha) = 2.94 r0.
        let f = FnObjective::new(6, |x: &[f64]| x.iter().map(|v| (v - 4.0).powi(2)).sum());
        let stop = StopRule {
            tolerance: vec![1e-3; 6],
            max_iterations: 100,
        };
        let run = |schedule| {
            let options = MrfOptions {
                initial_ranges: vec![1.0; 6],
                schedule,
                ..MrfOptions::default()
            };
            let mut state = MrfState::new(&options);
            run_level(&f, &[0.0; 6], &options, &mut state, &stop, 0, &mut |_| {}).unwrap()
        };
        let paper = run(MrfSchedule::Paper).params;
        assert!(
            paper.iter().all(|&p| p < 1.0 / (1.0 - 0.66) + 1e-9),
            "{paper:?}"
        );
        let adaptive = run(MrfSchedule::Adaptive);
        assert!(
            adaptive.params.iter().all(|&p| (p - 4.0).abs() < 0.01),
            "{adaptive:?}"
        );
        assert_eq!(adaptive.termination, Termination::Converged);
        // The staged schedule travels as far, and hands over to the next level once the
        // gains are under 5 % of the level's decrease (there, 0.04 from the minimum).
        let staged = run(MrfSchedule::Staged);
        assert!(
            staged.params.iter().all(|&p| (p - 4.0).abs() < 0.1),
            "{staged:?}"
        );
        assert_eq!(staged.termination, Termination::StoppedImproving);
    }

    #[test]
    fn a_level_stops_early_only_when_its_last_iterations_gain_little() {
        // Decreases 5, 3, 1, 0.1, 0.1 of a total 9.2: the last two are below 5 % of it.
        assert!(stopped_improving(&[10.0, 5.0, 2.0, 1.0, 0.9, 0.8]));
        // One small gain after a large one is not enough.
        assert!(!stopped_improving(&[10.0, 5.0, 2.0, 1.0, 0.9]));
        // Too few iterations to judge.
        assert!(!stopped_improving(&[10.0, 10.0]));
        // A level that never improved, and has not for two iterations, stops.
        assert!(stopped_improving(&[1.0, 1.0, 1.0]));
        assert!(!stopped_improving(&[1.0, 1.5, 0.5]));
    }

    #[test]
    fn the_adaptive_rule_grows_at_an_edge_shrinks_at_the_centre_and_is_bounded() {
        let mut r = vec![1.0, 1.0, 1.0, 1.9];
        let initial = [1.0; 4];
        // 7 labels: 0 and 6 are edges, 3 the centre.
        MrfSchedule::Adaptive.next_ranges(&mut r, &[0, 3, 4, 6], 7, 0.5, &initial);
        assert_eq!(r, vec![2.0, 0.25, 0.5, 2.0]);
        let mut p = vec![1.0; 2];
        MrfSchedule::Paper.next_ranges(&mut p, &[0, 3], 7, 0.5, &initial);
        assert_eq!(p, vec![0.5, 0.5]);
    }
}
