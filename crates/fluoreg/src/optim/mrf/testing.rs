//! Shared helpers for the solvers' tests.

use super::model::PairwiseMrf;
use rand::{Rng, SeedableRng};

/// Every labelling, the plain way.
pub fn brute_force(mrf: &PairwiseMrf) -> (Vec<usize>, f64) {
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

pub fn random_mrf(seed: u64, counts: Vec<usize>, full: bool) -> PairwiseMrf {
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
