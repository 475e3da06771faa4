//! Loopy min-sum belief propagation.

use super::messages::Messages;
use super::model::{MrfSolver, PairwiseMrf, Solution};

/// Loopy min-sum belief propagation (Pearl 1988; for MRF energies see Szeliski et al., IEEE
/// TPAMI 30(6), 2008). Messages
/// `m_(a->b)(x_b) = min_(x_a) [U_a(x_a) + sum_(c != b) m_(c->a)(x_a) + psi_ab(x_a, x_b)]`,
/// normalised to minimum 0 and damped (`m = (1 - d) m_new + d m_old`), are updated in parallel;
/// each iteration decodes `x_a = argmin U_a + sum_c m_(c->a)` and the best labelling seen is
/// returned. Exact on trees; on the fully connected registration graph an approximation with
/// no lower bound.
#[derive(Clone, Debug, PartialEq)]
pub struct BeliefPropagation {
    /// Iterations (100).
    pub iterations: usize,
    /// Damping in [0, 1) (0.5).
    pub damping: f64,
}

impl Default for BeliefPropagation {
    fn default() -> Self {
        Self {
            iterations: 100,
            damping: 0.5,
        }
    }
}

impl MrfSolver for BeliefPropagation {
    fn name(&self) -> &'static str {
        "bp"
    }

    fn solve(&self, mrf: &PairwiseMrf) -> Solution {
        let n = mrf.node_count();
        let counts = mrf.label_counts();
        let inc = mrf.incidences();
        let mut messages = Messages::zeros(mrf);
        let decode = |msgs: &Messages| -> Vec<usize> {
            (0..n)
                .map(|node| {
                    let belief =
                        |l: usize| mrf.unary(node)[l] + msgs.sum_incoming(&inc[node], l, None);
                    (0..counts[node])
                        .min_by(|&a, &b| belief(a).total_cmp(&belief(b)))
                        .unwrap_or(0)
                })
                .collect()
        };
        let mut best_labels = decode(&messages);
        let mut best = mrf.energy(&best_labels);
        for _ in 0..self.iterations {
            let mut next = messages.clone();
            let mut change = 0.0f64;
            for (from, edges) in inc.iter().enumerate() {
                for x in edges {
                    let source = |l: usize| {
                        mrf.unary(from)[l] + messages.sum_incoming(edges, l, Some(x.edge))
                    };
                    let fresh = Messages::min_convolve(mrf, x, from, source);
                    let old = messages.outgoing(x);
                    let damped: Vec<f64> = fresh
                        .iter()
                        .zip(old)
                        .map(|(f, o)| (1.0 - self.damping) * f + self.damping * o)
                        .collect();
                    for (d, o) in damped.iter().zip(old) {
                        change = change.max((d - o).abs());
                    }
                    *next.outgoing_mut(x) = damped;
                }
            }
            messages = next;
            let labels = decode(&messages);
            let e = mrf.energy(&labels);
            if e < best {
                best = e;
                best_labels = labels;
            }
            if change < 1e-12 {
                break;
            }
        }
        Solution {
            labels: best_labels,
            energy: best,
            lower_bound: None,
        }
    }
}
