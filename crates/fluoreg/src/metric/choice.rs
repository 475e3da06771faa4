//! The closed choice of similarity measure, and its text form for the CLI and case files.

use std::fmt;
use std::str::FromStr;

use super::{
    Binning, GradientDifference, GradientNcc, LocalNcc, Metric, MultiscaleNcc, MutualInformation,
    Ncc, PatternIntensity, Ssd,
};
use crate::error::Error;

/// A similarity measure and its settings.
///
/// Text form (`--metric`, case files), parameters optional:
///
/// | text | measure |
/// | --- | --- |
/// | `ncc` | [`Ncc`] |
/// | `local-ncc[:PATCH]` | [`LocalNcc`], default 11 px |
/// | `multiscale-ncc[:SCALE*WEIGHT,...]` | [`MultiscaleNcc`], `SCALE` = `global` or a window side; default `global*0.5,13*0.5` |
/// | `grad-ncc[:SIGMA]` | [`GradientNcc`], pre-smoothing in px, default 0 |
/// | `grad-diff` | [`GradientDifference`] |
/// | `mi[:BINS[:linear\|parzen]]` | [`MutualInformation`], default 64 bins, Parzen |
/// | `nmi[:BINS[:linear\|parzen]]` | normalised MI, same defaults |
/// | `ssd` | [`Ssd`] |
/// | `pattern-intensity[:RADIUS[:SIGMA]]` | [`PatternIntensity`], default 3 px, 0.3 |
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum MetricChoice {
    /// Global NCC.
    Ncc,
    /// Local NCC over windows of `patch` pixels.
    LocalNcc {
        /// Window side in pixels (odd, >= 3).
        patch: usize,
    },
    /// Multiscale NCC.
    MultiscaleNcc(MultiscaleNcc),
    /// Gradient correlation.
    GradientNcc {
        /// Gaussian pre-smoothing in pixels (0: none).
        sigma_px: f64,
    },
    /// Gradient difference.
    GradientDifference,
    /// Mutual information (plain or normalised).
    MutualInformation(MutualInformation),
    /// Mean squared difference.
    Ssd,
    /// Pattern intensity.
    PatternIntensity(PatternIntensity),
}

impl MetricChoice {
    /// Every measure with its default settings, in the order of the table above.
    pub fn all_defaults() -> Vec<MetricChoice> {
        vec![
            MetricChoice::Ncc,
            MetricChoice::LocalNcc { patch: 11 },
            MetricChoice::MultiscaleNcc(MultiscaleNcc::default()),
            MetricChoice::GradientNcc { sigma_px: 0.0 },
            MetricChoice::GradientDifference,
            MetricChoice::MutualInformation(MutualInformation::default()),
            MetricChoice::MutualInformation(MutualInformation {
                normalized: true,
                ..MutualInformation::default()
            }),
            MetricChoice::Ssd,
            MetricChoice::PatternIntensity(PatternIntensity::default()),
        ]
    }

    /// The metric object.
    pub fn build(&self) -> Box<dyn Metric> {
        match self {
            MetricChoice::Ncc => Box::new(Ncc),
            MetricChoice::LocalNcc { patch } => Box::new(LocalNcc::new(*patch)),
            MetricChoice::MultiscaleNcc(m) => Box::new(m.clone()),
            MetricChoice::GradientNcc { sigma_px } => Box::new(GradientNcc {
                sigma_px: *sigma_px,
            }),
            MetricChoice::GradientDifference => Box::new(GradientDifference),
            MetricChoice::MutualInformation(m) => Box::new(*m),
            MetricChoice::Ssd => Box::new(Ssd),
            MetricChoice::PatternIntensity(p) => Box::new(*p),
        }
    }
}

impl fmt::Display for MetricChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.build().name())
    }
}

/// The largest local window side (local and multiscale NCC), pixels: wider than any
/// detector's pyramid level, where the window is clipped to the image anyway.
const MAX_WINDOW_PX: usize = 255;

/// The largest gradient pre-smoothing, pixels: its kernel spans 6 sigma (385 px at 64); a
/// larger one would smooth every level to a constant and cost memory in the kernel.
const MAX_SIGMA_PX: f64 = 64.0;

fn bad(text: &str, expected: &str) -> Error {
    Error::invalid("metric", expected, text)
}

fn number<T: FromStr>(text: &str, part: &str, expected: &str) -> Result<T, Error> {
    part.parse().map_err(|_| bad(text, expected))
}

/// Fails with the usage when more than `n` parameters are given.
fn at_most(text: &str, args: &[&str], n: usize, usage: &str) -> Result<(), Error> {
    if args.len() > n {
        Err(bad(text, usage))
    } else {
        Ok(())
    }
}

fn local_ncc(text: &str, args: &[&str]) -> Result<MetricChoice, Error> {
    let usage = "local-ncc[:PATCH] with an odd PATCH from 3 to 255 pixels";
    at_most(text, args, 1, usage)?;
    let patch = match args.first() {
        Some(p) => number(text, p, usage)?,
        None => 11,
    };
    if !(3..=MAX_WINDOW_PX).contains(&patch) || patch % 2 == 0 {
        return Err(bad(text, usage));
    }
    Ok(MetricChoice::LocalNcc { patch })
}

fn grad_ncc(text: &str, args: &[&str]) -> Result<MetricChoice, Error> {
    let usage = "grad-ncc[:SIGMA] with a smoothing SIGMA from 0 to 64 pixels";
    at_most(text, args, 1, usage)?;
    let sigma_px: f64 = match args.first() {
        Some(p) => number(text, p, usage)?,
        None => 0.0,
    };
    if !(sigma_px.is_finite() && (0.0..=MAX_SIGMA_PX).contains(&sigma_px)) {
        return Err(bad(text, usage));
    }
    Ok(MetricChoice::GradientNcc { sigma_px })
}

fn mutual_information(text: &str, args: &[&str], normalized: bool) -> Result<MetricChoice, Error> {
    let usage = "mi[:BINS[:linear|parzen]] (or nmi) with 4 <= BINS <= 4096";
    at_most(text, args, 2, usage)?;
    let bins = match args.first() {
        Some(p) => number(text, p, usage)?,
        None => 64,
    };
    if !(4..=4096).contains(&bins) {
        return Err(bad(text, usage));
    }
    let binning = match args.get(1).copied() {
        None | Some("parzen") => Binning::Parzen,
        Some("linear") => Binning::Linear,
        Some(_) => return Err(bad(text, usage)),
    };
    Ok(MetricChoice::MutualInformation(MutualInformation {
        bins,
        binning,
        normalized,
    }))
}

fn pattern_intensity(text: &str, args: &[&str]) -> Result<MetricChoice, Error> {
    let usage = "pattern-intensity[:RADIUS[:SIGMA]] with RADIUS in 1..=32, SIGMA > 0";
    at_most(text, args, 2, usage)?;
    let mut p = PatternIntensity::default();
    if let Some(r) = args.first() {
        p.radius = number(text, r, usage)?;
    }
    if let Some(s) = args.get(1) {
        p.sigma_fraction = number(text, s, usage)?;
    }
    if !((1..=32).contains(&p.radius) && p.sigma_fraction.is_finite() && p.sigma_fraction > 0.0) {
        return Err(bad(text, usage));
    }
    Ok(MetricChoice::PatternIntensity(p))
}

fn multiscale_ncc(text: &str, args: &[&str]) -> Result<MetricChoice, Error> {
    let usage = "multiscale-ncc[:SCALE*WEIGHT,...] with SCALE = global or an odd \
                 window side from 3 to 255 and a finite WEIGHT > 0";
    at_most(text, args, 1, usage)?;
    let Some(list) = args.first() else {
        return Ok(MetricChoice::MultiscaleNcc(MultiscaleNcc::default()));
    };
    let mut scales = Vec::new();
    for item in list.split(',') {
        let (scale, weight) = item.split_once('*').ok_or_else(|| bad(text, usage))?;
        let weight: f64 = number(text, weight, usage)?;
        let scale = match scale {
            "global" => None,
            p => Some(number::<usize>(text, p, usage)?),
        };
        if !(weight.is_finite() && weight > 0.0)
            || scale.is_some_and(|p| !(3..=MAX_WINDOW_PX).contains(&p) || p % 2 == 0)
        {
            return Err(bad(text, usage));
        }
        scales.push((scale, weight));
    }
    Ok(MetricChoice::MultiscaleNcc(MultiscaleNcc { scales }))
}

impl FromStr for MetricChoice {
    type Err = Error;

    fn from_str(text: &str) -> Result<Self, Error> {
        let mut parts = text.trim().split(':');
        let name = parts.next().unwrap_or("");
        let args: Vec<&str> = parts.collect();
        let plain = |choice: MetricChoice| {
            at_most(text, &args, 0, name)?;
            Ok(choice)
        };
        match name {
            "ncc" => plain(MetricChoice::Ncc),
            "ssd" => plain(MetricChoice::Ssd),
            "grad-diff" => plain(MetricChoice::GradientDifference),
            "local-ncc" => local_ncc(text, &args),
            "grad-ncc" => grad_ncc(text, &args),
            "mi" => mutual_information(text, &args, false),
            "nmi" => mutual_information(text, &args, true),
            "pattern-intensity" => pattern_intensity(text, &args),
            "multiscale-ncc" => multiscale_ncc(text, &args),
            _ => Err(bad(
                text,
                "one of ncc, local-ncc, multiscale-ncc, grad-ncc, grad-diff, mi, nmi, ssd, \
                 pattern-intensity",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_parses_back_to_its_measure() {
        for m in MetricChoice::all_defaults() {
            let text = m.to_string();
            let back: MetricChoice = text.parse().unwrap();
            assert_eq!(back, m, "{text}");
        }
        let custom: MetricChoice = "multiscale-ncc:global*1,7*2,21*0.5".parse().unwrap();
        assert_eq!(custom.to_string().parse::<MetricChoice>().unwrap(), custom);
        assert_eq!(
            "mi:32:linear".parse::<MetricChoice>().unwrap(),
            MetricChoice::MutualInformation(MutualInformation {
                bins: 32,
                binning: Binning::Linear,
                normalized: false
            })
        );
    }

    #[test]
    fn bad_text_says_what_was_expected() {
        for (text, expected) in [
            ("nc", "one of ncc"),
            ("local-ncc:4", "odd PATCH"),
            ("local-ncc:x", "odd PATCH"),
            ("mi:2", "BINS"),
            ("mi:64:cubic", "linear|parzen"),
            ("ncc:3", "ncc"),
            ("multiscale-ncc:global", "SCALE*WEIGHT"),
            ("grad-ncc:-1", "SIGMA"),
            // Sizes that would allocate gigabytes are refused by the parser.
            ("grad-ncc:1e9", "from 0 to 64 pixels"),
            ("local-ncc:1000001", "from 3 to 255"),
            ("multiscale-ncc:100001*1", "from 3 to 255"),
        ] {
            let e = text.parse::<MetricChoice>().unwrap_err().to_string();
            assert!(e.contains(expected) && e.contains("metric"), "{text}: {e}");
        }
    }
}
