//! Loopy min-sum belief propagation.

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
        // messages[e][0]: a -> b (over b's labels); messages[e][1]: b -> a.
        let mut messages: Vec<[Vec<f64>; 2]> = mrf
            .edges()
            .iter()
            .map(|e| [vec![0.0; counts[e.b]], vec![0.0; counts[e.a]]])
            .collect();
        let incoming = |msgs: &[[Vec<f64>; 2]], node: usize, l: usize, except: Option<usize>| {
            inc[node]
                .iter()
                .filter(|i| Some(i.edge) != except)
                .map(|i| msgs[i.edge][if i.is_a { 1 } else { 0 }][l])
                .sum::<f64>()
        };
        let decode = |msgs: &[[Vec<f64>; 2]]| -> Vec<usize> {
            (0..n)
                .map(|node| {
                    let belief = |l: usize| mrf.unary(node)[l] + incoming(msgs, node, l, None);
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
            for (k, e) in mrf.edges().iter().enumerate() {
                for (dir, (from, to)) in [(0, (e.a, e.b)), (1, (e.b, e.a))] {
                    let from_is_a = dir == 0;
                    let mut m: Vec<f64> = (0..counts[to])
                        .map(|lt| {
                            (0..counts[from])
                                .map(|lf| {
                                    let pair = if from_is_a {
                                        mrf.edge_cost(e, lf, lt)
                                    } else {
                                        mrf.edge_cost(e, lt, lf)
                                    };
                                    mrf.unary(from)[lf]
                                        + incoming(&messages, from, lf, Some(k))
                                        + pair
                                })
                                .fold(f64::INFINITY, f64::min)
                        })
                        .collect();
                    let floor = m.iter().cloned().fold(f64::INFINITY, f64::min);
                    for (v, old) in m.iter_mut().zip(&messages[k][dir]) {
                        *v = (1.0 - self.damping) * (*v - floor) + self.damping * old;
                        change = change.max((*v - old).abs());
                    }
                    next[k][dir] = m;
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
