//! Expansion moves with exactly solved moves: the paper's FastPD role for arbitrary tables.

use super::model::{Incidence, MrfSolver, PairwiseMrf, Solution};

/// Expansion moves (Boykov, Veksler and Zabih, IEEE TPAMI 23(11), 2001) for arbitrary edge
/// tables. From a start labelling, each move picks a label `alpha` and lets every node either
/// keep its label or switch to `alpha`, choosing the best such binary change; cycles over all
/// labels repeat until none lowers the energy.
///
/// FastPD (Komodakis, Tziritas and Paragios, CVPR 2007), the paper's solver, computes the same
/// kind of moves by primal-dual max-flow, which requires metric (or at least submodular-move)
/// tables. The registration's tables are neither, which is why the paper needed a generalised
/// FastPD. Here each binary move is instead solved exactly by enumerating its `2^n` choices
/// (64 for the six pose parameters), for `n <= max_exact_nodes`; larger models fall back to
/// single-node greedy changes within the move. The result is a local minimum with respect to
/// every expansion; no lower bound.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Expansion {
    /// Cycle limit (20).
    pub max_cycles: usize,
    /// Largest node count whose moves are solved by enumeration (16).
    pub max_exact_nodes: usize,
}

impl Default for Expansion {
    fn default() -> Self {
        Self {
            max_cycles: 20,
            max_exact_nodes: 16,
        }
    }
}

impl Expansion {
    /// The best labelling reachable from `labels` by one `alpha` expansion.
    fn best_move(
        &self,
        mrf: &PairwiseMrf,
        inc: &[Vec<Incidence>],
        labels: &[usize],
        alpha: usize,
    ) -> Vec<usize> {
        let n = labels.len();
        let can: Vec<usize> = (0..n)
            .filter(|&i| mrf.label_counts()[i] > alpha && labels[i] != alpha)
            .collect();
        if can.len() <= self.max_exact_nodes {
            let mut best = (labels.to_vec(), mrf.energy(labels));
            let mut trial = labels.to_vec();
            for mask in 1u64..(1u64 << can.len()) {
                for (bit, &i) in can.iter().enumerate() {
                    trial[i] = if mask >> bit & 1 == 1 {
                        alpha
                    } else {
                        labels[i]
                    };
                }
                let e = mrf.energy(&trial);
                if e < best.1 {
                    best = (trial.clone(), e);
                }
            }
            best.0
        } else {
            let mut out = labels.to_vec();
            let mut improved = true;
            while improved {
                improved = false;
                for &i in &can {
                    if out[i] != alpha
                        && mrf.local_energy(inc, &out, i, alpha)
                            < mrf.local_energy(inc, &out, i, out[i])
                    {
                        out[i] = alpha;
                        improved = true;
                    }
                }
            }
            out
        }
    }
}

impl MrfSolver for Expansion {
    fn name(&self) -> &'static str {
        "expansion"
    }

    fn solve(&self, mrf: &PairwiseMrf) -> Solution {
        let inc = mrf.incidences();
        let mut labels = mrf.optimistic_start(&inc);
        let mut energy = mrf.energy(&labels);
        let max_label = mrf.label_counts().iter().copied().max().unwrap_or(0);
        for _ in 0..self.max_cycles {
            let mut improved = false;
            for alpha in 0..max_label {
                let candidate = self.best_move(mrf, &inc, &labels, alpha);
                let e = mrf.energy(&candidate);
                if e < energy {
                    labels = candidate;
                    energy = e;
                    improved = true;
                }
            }
            if !improved {
                break;
            }
        }
        Solution {
            labels,
            energy,
            lower_bound: None,
        }
    }
}
