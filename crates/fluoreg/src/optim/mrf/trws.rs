//! Sequential tree-reweighted message passing (TRW-S).

use super::messages::Messages;
use super::model::{Incidence, MrfSolver, PairwiseMrf, Solution};

/// TRW-S (Kolmogorov, "Convergent tree-reweighted message passing for energy minimization",
/// IEEE TPAMI 28(10), 2006). Nodes are visited in index order and then back; at node `i` with
/// `theta_i = U_i + sum_c M_(c->i)`, every message to a later (forward pass) or earlier
/// (backward pass) neighbour `j` becomes
/// `M_(i->j)(x_j) = min_(x_i) [gamma_i theta_i(x_i) - M_(j->i)(x_i) + psi_ij(x_i, x_j)]`,
/// normalised to minimum 0, with `gamma_i = 1 / max(#earlier, #later neighbours)`. After each
/// round trip a labelling is decoded in order (each node minimises its unary, its edges to
/// already labelled nodes and the messages from later ones) and the best is kept.
///
/// Lower bound: the messages define a reparametrisation `theta'` of the energy (unaries
/// `U_i + sum_c M_(c->i)`, edges `psi_ij - M_(j->i) - M_(i->j)`, equal to `E` for every
/// labelling); splitting each unary evenly over the node's edges gives
/// `LB = sum_(ij) min [theta'_ij + theta'_i / deg_i + theta'_j / deg_j]` (plus isolated nodes'
/// minima), which no labelling's energy can be below. It stops when the bound meets the
/// best energy (the labelling is then optimal) or after `iterations` round trips.
#[derive(Clone, Debug, PartialEq)]
pub struct TrwS {
    /// Round trips (100).
    pub iterations: usize,
}

impl Default for TrwS {
    fn default() -> Self {
        Self { iterations: 100 }
    }
}

impl MrfSolver for TrwS {
    fn name(&self) -> &'static str {
        "trw-s"
    }

    fn solve(&self, mrf: &PairwiseMrf) -> Solution {
        let n = mrf.node_count();
        let counts = mrf.label_counts();
        let inc = mrf.incidences();
        let mut messages = Messages::zeros(mrf);
        let gamma: Vec<f64> = (0..n)
            .map(|i| {
                let earlier = inc[i].iter().filter(|x| x.other < i).count();
                let later = inc[i].len() - earlier;
                1.0 / earlier.max(later).max(1) as f64
            })
            .collect();
        let theta = |msgs: &Messages, i: usize, l: usize| {
            mrf.unary(i)[l] + msgs.sum_incoming(&inc[i], l, None)
        };
        let mut best_labels = vec![0; n];
        let mut best = f64::INFINITY;
        let mut bound = f64::NEG_INFINITY;
        for _ in 0..self.iterations.max(1) {
            for forward in [true, false] {
                let order: Vec<usize> = if forward {
                    (0..n).collect()
                } else {
                    (0..n).rev().collect()
                };
                for &i in &order {
                    let th: Vec<f64> = (0..counts[i]).map(|l| theta(&messages, i, l)).collect();
                    for x in inc[i].iter().filter(|x| (x.other > i) == forward) {
                        let back = messages.incoming(x).to_vec();
                        let m = Messages::min_convolve(mrf, x, i, |l| gamma[i] * th[l] - back[l]);
                        *messages.outgoing_mut(x) = m;
                    }
                }
            }
            // Decode in order: edges to labelled nodes, messages from the others.
            let mut labels = vec![0usize; n];
            for i in 0..n {
                let score = |l: usize| {
                    mrf.unary(i)[l]
                        + inc[i]
                            .iter()
                            .map(|x| {
                                if x.other < i {
                                    mrf.oriented_cost(x, l, labels[x.other])
                                } else {
                                    messages.incoming(x)[l]
                                }
                            })
                            .sum::<f64>()
                };
                labels[i] = (0..counts[i])
                    .min_by(|&a, &b| score(a).total_cmp(&score(b)))
                    .unwrap_or(0);
            }
            let e = mrf.energy(&labels);
            if e < best {
                best = e;
                best_labels = labels;
            }
            bound = bound.max(reparametrised_bound(mrf, &inc, &messages));
            if best - bound <= 1e-9 * best.abs().max(1.0) {
                break;
            }
        }
        Solution {
            labels: best_labels,
            energy: best,
            lower_bound: Some(bound.min(best)),
        }
    }
}

/// The lower bound of the reparametrisation the messages define (see [`TrwS`]).
fn reparametrised_bound(mrf: &PairwiseMrf, inc: &[Vec<Incidence>], messages: &Messages) -> f64 {
    let counts = mrf.label_counts();
    let unary: Vec<Vec<f64>> = (0..mrf.node_count())
        .map(|i| {
            (0..counts[i])
                .map(|l| mrf.unary(i)[l] + messages.sum_incoming(&inc[i], l, None))
                .collect()
        })
        .collect();
    let mut bound = 0.0;
    for (i, u) in unary.iter().enumerate() {
        if inc[i].is_empty() {
            bound += u.iter().cloned().fold(f64::INFINITY, f64::min);
        }
    }
    for (k, e) in mrf.edges().iter().enumerate() {
        let (da, db) = (inc[e.a].len() as f64, inc[e.b].len() as f64);
        // Seen from node a: the message into a, and the one out of it (into b).
        let at_a = Incidence {
            edge: k,
            other: e.b,
            is_a: true,
        };
        let (to_a, to_b) = (messages.incoming(&at_a), messages.outgoing(&at_a));
        let mut min = f64::INFINITY;
        for la in 0..counts[e.a] {
            for lb in 0..counts[e.b] {
                let v = mrf.edge_cost(e, la, lb) - to_a[la] - to_b[lb]
                    + unary[e.a][la] / da
                    + unary[e.b][lb] / db;
                min = min.min(v);
            }
        }
        bound += min;
    }
    bound
}
