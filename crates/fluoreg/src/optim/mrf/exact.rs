//! The exact solver: depth-first enumeration with branch and bound.

use super::model::{Edge, MrfSolver, PairwiseMrf, Solution};

/// The exact minimum by depth-first enumeration with branch and bound.
///
/// Nodes are labelled in index order; at depth `d` the partial energy counts the unary terms
/// and edges among nodes `< d`, and a branch is cut when the partial energy plus the sum of
/// the minima of all terms not yet counted cannot beat the best labelling found. The bound is
/// admissible for arbitrary tables, so the result is the global minimum (ties: the first in
/// lexicographic order). Worst case `prod(labels)` leaves: 117,649 for 6 nodes and 7 labels.
#[derive(Clone, Copy, Debug, Default)]
pub struct ExactSolver;

impl MrfSolver for ExactSolver {
    fn name(&self) -> &'static str {
        "exact"
    }

    fn solve(&self, mrf: &PairwiseMrf) -> Solution {
        let n = mrf.node_count();
        if n == 0 {
            return Solution {
                labels: vec![],
                energy: 0.0,
                lower_bound: Some(0.0),
            };
        }
        // Edges grouped by their later node, oriented (earlier node, table, stride flag).
        let mut by_later: Vec<Vec<(usize, &Edge)>> = vec![Vec::new(); n];
        for e in mrf.edges() {
            let (early, late) = if e.a < e.b { (e.a, e.b) } else { (e.b, e.a) };
            by_later[late].push((early, e));
        }
        // rest[d]: the sum of minima of the terms counted at depths >= d.
        let mut rest = vec![0.0; n + 1];
        for d in (0..n).rev() {
            let unary_min = mrf.unary(d).iter().cloned().fold(f64::INFINITY, f64::min);
            let edge_min: f64 = by_later[d]
                .iter()
                .map(|(_, e)| e.costs.iter().cloned().fold(f64::INFINITY, f64::min))
                .sum();
            rest[d] = rest[d + 1] + unary_min + edge_min;
        }
        let mut search = Search {
            mrf,
            by_later: &by_later,
            rest: &rest,
            labels: vec![0; n],
            best_labels: vec![0; n],
            best: f64::INFINITY,
        };
        search.descend(0, 0.0);
        Solution {
            labels: search.best_labels,
            energy: search.best,
            lower_bound: Some(search.best),
        }
    }
}

struct Search<'a> {
    mrf: &'a PairwiseMrf,
    by_later: &'a [Vec<(usize, &'a Edge)>],
    rest: &'a [f64],
    labels: Vec<usize>,
    best_labels: Vec<usize>,
    best: f64,
}

impl Search<'_> {
    fn descend(&mut self, d: usize, partial: f64) {
        if d == self.labels.len() {
            if partial < self.best {
                self.best = partial;
                self.best_labels.clone_from(&self.labels);
            }
            return;
        }
        if partial + self.rest[d] >= self.best {
            return;
        }
        for l in 0..self.mrf.label_counts()[d] {
            let mut e = partial + self.mrf.unary(d)[l];
            for &(early, edge) in &self.by_later[d] {
                let le = self.labels[early];
                e += if edge.a == early {
                    edge.costs[le * self.mrf.label_counts()[d] + l]
                } else {
                    edge.costs[l * self.mrf.label_counts()[early] + le]
                };
            }
            self.labels[d] = l;
            self.descend(d + 1, e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::mrf::testing::{brute_force, random_mrf};

    #[test]
    fn exact_equals_brute_force_on_random_tables() {
        for seed in 0..40 {
            let counts = match seed % 3 {
                0 => vec![7; 6],
                1 => vec![3, 5, 2, 4, 3],
                _ => vec![5; 4],
            };
            let mrf = random_mrf(seed, counts, seed % 2 == 0);
            let (labels, energy) = brute_force(&mrf);
            let s = ExactSolver.solve(&mrf);
            assert!((s.energy - energy).abs() < 1e-12, "seed {seed}");
            assert!((mrf.energy(&s.labels) - s.energy).abs() < 1e-12);
            assert_eq!(s.labels, labels, "seed {seed}");
        }
    }
}
