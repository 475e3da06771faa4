//! Iterated conditional modes: the simple floor among the solvers.

use super::model::{MrfSolver, PairwiseMrf, Solution};

/// ICM (Besag, J. R. Stat. Soc. B 48(3), 1986): from a start, repeatedly give each node in
/// turn the label that minimises its energy with its neighbours fixed, until a sweep changes
/// nothing. A local minimum with respect to single-node changes; no lower bound.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Icm {
    /// Sweep limit (100).
    pub max_sweeps: usize,
}

impl Default for Icm {
    fn default() -> Self {
        Self { max_sweeps: 100 }
    }
}

impl MrfSolver for Icm {
    fn name(&self) -> &'static str {
        "icm"
    }

    fn solve(&self, mrf: &PairwiseMrf) -> Solution {
        let inc = mrf.incidences();
        let mut labels = mrf.optimistic_start(&inc);
        for _ in 0..self.max_sweeps {
            let mut changed = false;
            for n in 0..mrf.node_count() {
                let best = (0..mrf.label_counts()[n])
                    .min_by(|&a, &b| {
                        mrf.local_energy(&inc, &labels, n, a)
                            .total_cmp(&mrf.local_energy(&inc, &labels, n, b))
                    })
                    .unwrap_or(0);
                if mrf.local_energy(&inc, &labels, n, best)
                    < mrf.local_energy(&inc, &labels, n, labels[n])
                {
                    labels[n] = best;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        Solution {
            energy: mrf.energy(&labels),
            labels,
            lower_bound: None,
        }
    }
}
