//! Message storage shared by the message-passing solvers (BP, TRW-S).

use super::model::{Incidence, PairwiseMrf};

/// One message per edge and direction, over the receiving node's labels: `[a -> b, b -> a]`.
#[derive(Clone, Debug)]
pub(crate) struct Messages(Vec<[Vec<f64>; 2]>);

impl Messages {
    /// All-zero messages.
    pub fn zeros(mrf: &PairwiseMrf) -> Self {
        let counts = mrf.label_counts();
        Self(
            mrf.edges()
                .iter()
                .map(|e| [vec![0.0; counts[e.b]], vec![0.0; counts[e.a]]])
                .collect(),
        )
    }

    /// The message arriving at the incidence's own node along its edge.
    #[inline]
    pub fn incoming(&self, x: &Incidence) -> &[f64] {
        &self.0[x.edge][if x.is_a { 1 } else { 0 }]
    }

    /// The message leaving the incidence's own node along its edge.
    pub fn outgoing_mut(&mut self, x: &Incidence) -> &mut Vec<f64> {
        &mut self.0[x.edge][if x.is_a { 0 } else { 1 }]
    }

    /// The message leaving the node along `x`, read-only.
    pub fn outgoing(&self, x: &Incidence) -> &[f64] {
        &self.0[x.edge][if x.is_a { 0 } else { 1 }]
    }

    /// The sum of the messages arriving at a node (incidences `inc`) for label `l`, leaving
    /// out edge `except`.
    pub fn sum_incoming(&self, inc: &[Incidence], l: usize, except: Option<usize>) -> f64 {
        inc.iter()
            .filter(|x| Some(x.edge) != except)
            .map(|x| self.incoming(x)[l])
            .sum()
    }

    /// The message along `x` from its node (`from`, with label costs `source(l_from)`) to the
    /// other node: `min_(l_from) [source(l_from) + psi(l_from, l_to)]`, shifted to minimum 0.
    pub fn min_convolve(
        mrf: &PairwiseMrf,
        x: &Incidence,
        from: usize,
        source: impl Fn(usize) -> f64,
    ) -> Vec<f64> {
        let counts = mrf.label_counts();
        let mut m: Vec<f64> = (0..counts[x.other])
            .map(|lt| {
                (0..counts[from])
                    .map(|lf| source(lf) + mrf.oriented_cost(x, lf, lt))
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        let floor = m.iter().cloned().fold(f64::INFINITY, f64::min);
        m.iter_mut().for_each(|v| *v -= floor);
        m
    }
}
