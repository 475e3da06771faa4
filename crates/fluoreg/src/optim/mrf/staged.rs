//! The staged MRF: the discrete search where it is cheap, a continuous finish where it is not.
//!
//! The MRF's wide, robust search is run on the coarse pyramid levels only (with adaptive
//! ranges and an early stop, see [`super::MrfSchedule::Staged`]); on the finest levels, where
//! one MRF iteration (577 poses per view) costs as much as a whole continuous run, a
//! continuous optimiser polishes the pose from where the MRF left it. See docs/mrf-schedule.md
//! for the measurements behind the split.

use super::MrfLevels;
use crate::optim::{IterationRecord, LevelOptimizer, LevelOutcome, LevelPlan, Objective, StopRule};

/// The MRF on the coarse levels (its own labels on the coarsest, `fine_labels` on the
/// others), `finish` on the levels whose index is below `finish_levels` (level 0 is the
/// finest).
pub struct StagedMrf {
    /// The MRF of the coarse levels; its ranges carry from level to level.
    pub mrf: MrfLevels,
    /// The optimiser of the finest levels (restarted per level by its own rule).
    pub finish: Box<dyn LevelOptimizer>,
    /// Labels per parameter on the MRF levels after the coarsest (odd, >= 3).
    pub fine_labels: usize,
    /// How many of the finest levels the finish runs on.
    pub finish_levels: usize,
    /// The finish's iteration limit per level (its own default unless the user set one).
    pub finish_max_iterations: usize,
}

impl LevelOptimizer for StagedMrf {
    fn optimise_level(
        &mut self,
        objective: &dyn Objective,
        start: &[f64],
        plan: &LevelPlan<'_>,
        on_iteration: &mut dyn FnMut(&IterationRecord),
    ) -> crate::Result<LevelOutcome> {
        if plan.index >= self.finish_levels {
            let outcome = self
                .mrf
                .optimise_level(objective, start, plan, on_iteration);
            // The coarsest level's wide search found the basin; the finer MRF levels refine
            // it with fewer poses per iteration (73 instead of 577 for 3 labels).
            self.mrf.options.labels = self.mrf.options.labels.min(self.fine_labels);
            return outcome;
        }
        let stop = StopRule {
            tolerance: plan.stop.tolerance.clone(),
            max_iterations: self.finish_max_iterations,
        };
        let finish_plan = LevelPlan {
            stop: &stop,
            ..*plan
        };
        self.finish
            .optimise_level(objective, start, &finish_plan, on_iteration)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::mrf::{distinct_pose_count, MrfOptions, MrfSchedule};
    use crate::optim::{EachLevel, FnObjective, NelderMead, NelderMeadOptions, Termination};
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn the_mrf_runs_the_coarse_levels_with_fewer_labels_after_the_first_and_the_finish_the_rest() {
        let calls = AtomicUsize::new(0);
        let target = [2.0, -1.0, 0.5, 1.0, -2.0, 0.25];
        let f = FnObjective::new(6, |x: &[f64]| {
            calls.fetch_add(1, Ordering::Relaxed);
            x.iter().zip(&target).map(|(a, b)| (a - b).powi(2)).sum()
        });
        let mut staged = StagedMrf {
            mrf: MrfLevels::new(MrfOptions {
                schedule: MrfSchedule::Staged,
                ..MrfOptions::default()
            }),
            finish: Box::new(EachLevel(|steps, _| {
                Box::new(NelderMead {
                    options: NelderMeadOptions::new(steps),
                }) as Box<dyn crate::optim::ContinuousOptimizer>
            })),
            fine_labels: 3,
            finish_levels: 1,
            finish_max_iterations: 1000,
        };
        let mut params = vec![0.0; 6];
        let mut per_level = vec![];
        let mut terminations = vec![];
        for index in [2, 1, 0] {
            let stop = StopRule {
                tolerance: vec![1e-3 * 4f64.powi(index as i32); 6],
                // The MRF's iteration limit; the finish has its own.
                max_iterations: 25,
            };
            let scale = vec![0.1; 6];
            let plan = LevelPlan {
                index,
                stop: &stop,
                restart_scale: &scale,
            };
            let mut iterations = 0;
            let before = calls.load(Ordering::Relaxed);
            let out = staged
                .optimise_level(&f, &params, &plan, &mut |_| iterations += 1)
                .unwrap();
            params = out.params;
            terminations.push(out.termination);
            per_level.push((calls.load(Ordering::Relaxed) - before, iterations));
        }
        // Level 2: 577 poses per iteration; level 1: 73 (3 labels); level 0: the simplex.
        let (evaluations, iterations) = per_level[0];
        assert_eq!(evaluations, iterations * distinct_pose_count(6, 7));
        let (evaluations, iterations) = per_level[1];
        assert_eq!(evaluations, iterations * distinct_pose_count(6, 3));
        assert!(per_level[2].0 < distinct_pose_count(6, 3) * per_level[2].1);
        assert!(
            per_level[2].1 > 25,
            "the finish ran past the MRF's limit: {per_level:?}"
        );
        assert_eq!(terminations[2], Termination::Converged);
        for (p, t) in params.iter().zip(target) {
            assert!((p - t).abs() < 1e-2, "{params:?}");
        }
    }
}
