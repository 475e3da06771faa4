//! A general pairwise Markov random field and its exact solver.
//!
//! Nothing here knows about poses: the registration builds the paper's 6-node, 15-edge model
//! on top of it.

use crate::error::{Error, Result};

/// One edge `(a, b)` with its cost table, `costs[la * labels(b) + lb]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    /// First node.
    pub a: usize,
    /// Second node.
    pub b: usize,
    /// Row-major table over (label of a, label of b).
    pub costs: Vec<f64>,
}

/// A pairwise MRF: `E(x) = sum_i U_i(x_i) + sum_(a,b) psi_ab(x_a, x_b)`, any label count per
/// node, any edge set, an arbitrary table per edge, optional unary costs.
#[derive(Clone, Debug, PartialEq)]
pub struct PairwiseMrf {
    label_counts: Vec<usize>,
    edges: Vec<Edge>,
    unary: Vec<Vec<f64>>,
}

impl PairwiseMrf {
    /// A model with the given label count per node, no edges, zero unary costs.
    pub fn new(label_counts: Vec<usize>) -> Result<Self> {
        if let Some(i) = label_counts.iter().position(|&l| l == 0) {
            return Err(Error::invalid(
                format!("label_counts[{i}]"),
                "at least one label",
                0,
            ));
        }
        let unary = label_counts.iter().map(|&l| vec![0.0; l]).collect();
        Ok(Self {
            label_counts,
            edges: Vec::new(),
            unary,
        })
    }

    /// Add edge `(a, b)`, `a != b`, with a `labels(a) x labels(b)` row-major table of finite costs.
    pub fn add_edge(&mut self, a: usize, b: usize, costs: Vec<f64>) -> Result<()> {
        let n = self.label_counts.len();
        if a >= n || b >= n || a == b {
            return Err(Error::invalid(
                "edge",
                format!("two different nodes below {n}"),
                (a, b),
            ));
        }
        let expected = self.label_counts[a] * self.label_counts[b];
        if costs.len() != expected {
            return Err(Error::SizeMismatch {
                what: format!("cost table of edge ({a}, {b})"),
                expected,
                got: costs.len(),
            });
        }
        if let Some(v) = costs.iter().find(|v| !v.is_finite()) {
            return Err(Error::invalid(
                format!("cost table of edge ({a}, {b})"),
                "finite costs",
                v,
            ));
        }
        self.edges.push(Edge { a, b, costs });
        Ok(())
    }

    /// Set node `i`'s unary costs (one finite value per label).
    pub fn set_unary(&mut self, i: usize, costs: Vec<f64>) -> Result<()> {
        if i >= self.label_counts.len() || costs.len() != self.label_counts[i] {
            return Err(Error::invalid(
                format!("unary costs of node {i}"),
                "one finite cost per label of an existing node",
                costs.len(),
            ));
        }
        if costs.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                format!("unary costs of node {i}"),
                "finite costs",
                costs,
            ));
        }
        self.unary[i] = costs;
        Ok(())
    }

    /// Label count per node.
    pub fn label_counts(&self) -> &[usize] {
        &self.label_counts
    }

    /// The edges.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// The energy of a labelling (one label per node).
    pub fn energy(&self, labels: &[usize]) -> f64 {
        let unary: f64 = labels.iter().zip(&self.unary).map(|(&l, u)| u[l]).sum();
        let pairwise: f64 = self
            .edges
            .iter()
            .map(|e| e.costs[labels[e.a] * self.label_counts[e.b] + labels[e.b]])
            .sum();
        unary + pairwise
    }
}

/// A labelling found by a solver.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    /// One label per node.
    pub labels: Vec<usize>,
    /// Its energy.
    pub energy: f64,
    /// A lower bound on the minimum energy, where the method gives one (exact: the energy).
    pub lower_bound: Option<f64>,
}

/// An MRF inference method.
pub trait MrfSolver {
    /// A low-energy labelling of `mrf`.
    fn solve(&self, mrf: &PairwiseMrf) -> Solution;
}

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
    fn solve(&self, mrf: &PairwiseMrf) -> Solution {
        let n = mrf.label_counts.len();
        if n == 0 {
            return Solution {
                labels: vec![],
                energy: 0.0,
                lower_bound: Some(0.0),
            };
        }
        // Edges grouped by their later node, oriented (earlier node, table, stride flag).
        let mut by_later: Vec<Vec<(usize, &Edge)>> = vec![Vec::new(); n];
        for e in &mrf.edges {
            let (early, late) = if e.a < e.b { (e.a, e.b) } else { (e.b, e.a) };
            by_later[late].push((early, e));
        }
        // rest[d]: the sum of minima of the terms counted at depths >= d.
        let mut rest = vec![0.0; n + 1];
        for d in (0..n).rev() {
            let unary_min = mrf.unary[d].iter().cloned().fold(f64::INFINITY, f64::min);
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
        for l in 0..self.mrf.label_counts[d] {
            let mut e = partial + self.mrf.unary[d][l];
            for &(early, edge) in &self.by_later[d] {
                let le = self.labels[early];
                e += if edge.a == early {
                    edge.costs[le * self.mrf.label_counts[d] + l]
                } else {
                    edge.costs[l * self.mrf.label_counts[early] + le]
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
    use rand::{Rng, SeedableRng};

    /// Every labelling, the plain way.
    fn brute_force(mrf: &PairwiseMrf) -> (Vec<usize>, f64) {
        let counts = mrf.label_counts();
        let total: usize = counts.iter().product();
        let mut best = (vec![], f64::INFINITY);
        for mut code in 0..total {
            let labels: Vec<usize> = counts
                .iter()
                .map(|&c| {
                    let l = code % c;
                    code /= c;
                    l
                })
                .collect();
            let e = mrf.energy(&labels);
            if e < best.1 {
                best = (labels, e);
            }
        }
        best
    }

    fn random_mrf(seed: u64, counts: Vec<usize>, full: bool) -> PairwiseMrf {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = counts.len();
        let mut mrf = PairwiseMrf::new(counts.clone()).unwrap();
        for a in 0..n {
            for b in a + 1..n {
                if full || rng.gen_bool(0.5) {
                    // Either orientation, to exercise both table layouts.
                    let (x, y) = if rng.gen_bool(0.5) { (a, b) } else { (b, a) };
                    let t = (0..counts[x] * counts[y])
                        .map(|_| rng.gen_range(-1.0..1.0))
                        .collect();
                    mrf.add_edge(x, y, t).unwrap();
                }
            }
        }
        for (i, &c) in counts.iter().enumerate() {
            if rng.gen_bool(0.3) {
                mrf.set_unary(i, (0..c).map(|_| rng.gen_range(0.0..0.5)).collect())
                    .unwrap();
            }
        }
        mrf
    }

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

    #[test]
    fn bad_tables_are_refused() {
        let mut mrf = PairwiseMrf::new(vec![2, 3]).unwrap();
        assert!(mrf.add_edge(0, 1, vec![0.0; 5]).is_err());
        assert!(mrf.add_edge(0, 0, vec![0.0; 4]).is_err());
        assert!(mrf.add_edge(0, 1, vec![f64::NAN; 6]).is_err());
        assert!(mrf.add_edge(0, 1, vec![0.0; 6]).is_ok());
        assert!(PairwiseMrf::new(vec![2, 0]).is_err());
    }
}
