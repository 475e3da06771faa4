//! Multiscale NCC: a weighted mean of NCC costs over several window sizes.

use super::{LocalNcc, Mask, Metric, Ncc, PreparedMetric};
use crate::error::{Error, Result};
use crate::volume::Image2;

/// Multiscale NCC as a cost: `sum_i w_i c_i / sum_i w_i`, where `c_i` is the global NCC cost
/// ([`Ncc`]) for a scale of `None` and the local NCC cost ([`LocalNcc`]) with that window side
/// otherwise. The default, global NCC and 13-pixel windows weighted equally, is DiffDRR's
/// `MultiscaleNormalizedCrossCorrelation2d` (Gopalakrishnan et al., 2022/2023). Coarse scales
/// widen the capture range, fine ones sharpen the optimum. Inherits its parts' behaviour on
/// degenerate input (cost 1 for no information) and their affine invariance.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiscaleNcc {
    /// `(window side or None for the whole image, weight > 0)`.
    pub scales: Vec<(Option<usize>, f64)>,
}

impl Default for MultiscaleNcc {
    fn default() -> Self {
        Self {
            scales: vec![(None, 0.5), (Some(13), 0.5)],
        }
    }
}

struct PreparedMultiscale(Vec<(Box<dyn PreparedMetric>, f64)>);

impl Metric for MultiscaleNcc {
    fn name(&self) -> String {
        let parts: Vec<String> = self
            .scales
            .iter()
            .map(|(s, w)| match s {
                None => format!("global*{w}"),
                Some(p) => format!("{p}*{w}"),
            })
            .collect();
        format!("multiscale-ncc:{}", parts.join(","))
    }

    fn prepare(&self, fixed: &Image2<f32>, mask: Option<&Mask>) -> Result<Box<dyn PreparedMetric>> {
        if self.scales.is_empty() {
            return Err(Error::invalid(
                "multiscale-ncc scales",
                "at least one scale",
                0,
            ));
        }
        let mut parts = Vec::new();
        for &(scale, weight) in &self.scales {
            if !(weight.is_finite() && weight > 0.0) {
                return Err(Error::invalid(
                    "multiscale-ncc weight",
                    "a finite weight > 0",
                    weight,
                ));
            }
            let part = match scale {
                None => Ncc.prepare(fixed, mask)?,
                Some(p) => LocalNcc::new(p).prepare(fixed, mask)?,
            };
            parts.push((part, weight));
        }
        Ok(Box::new(PreparedMultiscale(parts)))
    }
}

impl PreparedMetric for PreparedMultiscale {
    fn worst(&self) -> f64 {
        // every scale anti-correlated
        2.0
    }

    fn cost(&self, moving: &[f32]) -> f64 {
        let total_weight: f64 = self.0.iter().map(|(_, w)| w).sum();
        self.0.iter().map(|(m, w)| w * m.cost(moving)).sum::<f64>() / total_weight
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metric::testing::{check_common_properties, random_image};

    #[test]
    fn is_the_weighted_mean_of_its_parts() {
        let f = random_image(4, 30, 30);
        let m = random_image(5, 30, 30);
        let ms = MultiscaleNcc {
            scales: vec![(None, 1.0), (Some(7), 3.0)],
        };
        let expected = (Ncc.prepare(&f, None).unwrap().cost(&m.data)
            + 3.0 * LocalNcc::new(7).prepare(&f, None).unwrap().cost(&m.data))
            / 4.0;
        let got = ms.prepare(&f, None).unwrap().cost(&m.data);
        assert!((got - expected).abs() < 1e-12);
        let mapped: Vec<f32> = m.data.iter().map(|v| 0.5 * v - 2.0).collect();
        assert!((ms.prepare(&f, None).unwrap().cost(&mapped) - got).abs() < 1e-6);
        assert!(MultiscaleNcc { scales: vec![] }.prepare(&f, None).is_err());
    }

    #[test]
    fn common_properties() {
        check_common_properties(&MultiscaleNcc::default());
    }
}
