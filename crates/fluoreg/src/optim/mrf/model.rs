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

    /// Node `i`'s unary costs.
    pub fn unary(&self, i: usize) -> &[f64] {
        &self.unary[i]
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.label_counts.len()
    }

    /// The cost of edge `e` at labels `(la, lb)` of its nodes `(a, b)`.
    #[inline]
    pub fn edge_cost(&self, e: &Edge, la: usize, lb: usize) -> f64 {
        e.costs[la * self.label_counts[e.b] + lb]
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
pub trait MrfSolver: Send + Sync {
    /// A short name for tables and logs.
    fn name(&self) -> &'static str;

    /// A low-energy labelling of `mrf`.
    fn solve(&self, mrf: &PairwiseMrf) -> Solution;
}

/// A node's view of one of its edges: the edge index, the other node, and whether this node
/// is the edge's first node `a`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Incidence {
    pub edge: usize,
    pub other: usize,
    pub is_a: bool,
}

impl PairwiseMrf {
    /// For every node, its incident edges.
    pub(crate) fn incidences(&self) -> Vec<Vec<Incidence>> {
        let mut inc = vec![Vec::new(); self.node_count()];
        for (k, e) in self.edges.iter().enumerate() {
            inc[e.a].push(Incidence {
                edge: k,
                other: e.b,
                is_a: true,
            });
            inc[e.b].push(Incidence {
                edge: k,
                other: e.a,
                is_a: false,
            });
        }
        inc
    }

    /// Edge cost seen from one node: `own` is that node's label, `other` the neighbour's.
    #[inline]
    pub(crate) fn oriented_cost(&self, i: &Incidence, own: usize, other: usize) -> f64 {
        let e = &self.edges[i.edge];
        if i.is_a {
            self.edge_cost(e, own, other)
        } else {
            self.edge_cost(e, other, own)
        }
    }

    /// The energy of node `n` taking label `l` with its neighbours at `labels`: its unary
    /// plus its edges.
    pub(crate) fn local_energy(
        &self,
        inc: &[Vec<Incidence>],
        labels: &[usize],
        n: usize,
        l: usize,
    ) -> f64 {
        self.unary[n][l]
            + inc[n]
                .iter()
                .map(|i| self.oriented_cost(i, l, labels[i.other]))
                .sum::<f64>()
    }

    /// A start for local methods: each node's label minimising its unary plus, per edge, the
    /// best the neighbour could do with it.
    pub(crate) fn optimistic_start(&self, inc: &[Vec<Incidence>]) -> Vec<usize> {
        (0..self.node_count())
            .map(|n| {
                let score = |l: usize| {
                    self.unary[n][l]
                        + inc[n]
                            .iter()
                            .map(|i| {
                                (0..self.label_counts[i.other])
                                    .map(|o| self.oriented_cost(i, l, o))
                                    .fold(f64::INFINITY, f64::min)
                            })
                            .sum::<f64>()
                };
                (0..self.label_counts[n])
                    .min_by(|&a, &b| score(a).total_cmp(&score(b)))
                    .unwrap_or(0)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
