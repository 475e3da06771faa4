//! The paper's evaluation protocols and their statistics: seeded cases that every optimiser
//! sees identically, per-run outcomes, success rates per initial-error bin and the capture
//! range.
//!
//! A case depends only on the setup, the protocol, the experiment seed and the run index (each
//! run draws from its own ChaCha8 stream), so runs can be done in any order, in parallel, in
//! shards on different machines, or resumed after an interruption, and still be the same.

use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::eval::setup::{TwoViewCase, TwoViewSetup};
use crate::eval::{mean_tre, random_offset, random_unit};
use crate::geometry::{angles_deg_from_rotation, Pose, PoseParams};
use crate::global::SearchRegion;

crate::closed_choice! {
    /// An evaluation protocol (a closed choice).
    #[non_exhaustive]
    pub enum Protocol as "protocol" {
        /// Orthogonal AP and lateral targets; offsets up to 30 mm and 18 degrees (the paper's
        /// two-view experiment, Figure 4).
        TwoView = "two-view",
        /// One AP target; offsets up to 15 mm and 14 degrees (the paper's one-view
        /// experiment, Figure 5), where the projection error matters beside the TRE.
        OneView = "one-view",
        /// AP and lateral targets, starts spread evenly over bins of initial mTRE from 0 to a
        /// maximum (van de Kraats et al., IEEE TMI 24(9), 2005): the capture range is read
        /// from the success rate per bin.
        CaptureRange = "capture-range",
        /// No start: true poses drawn uniformly over a search region (rotations uniform over
        /// its rotations, head-first and feet-first equally likely, translations uniform over
        /// its box), some outside it when asked; registered by the global search.
        Global = "global",
    }
}

impl Protocol {
    /// The largest offset `(translation mm, rotation degrees)` of the paper's protocol. For the
    /// capture range this is the direction mix: rotation degrees per translation mm is their
    /// ratio, and the size comes from the target initial mTRE.
    pub fn default_offsets(self) -> (f64, f64) {
        match self {
            Protocol::TwoView | Protocol::CaptureRange => (30.0, 18.0),
            Protocol::OneView => (15.0, 14.0),
            Protocol::Global => (0.0, 0.0),
        }
    }

    /// How many of the setup's cameras (AP first, then lateral) the protocol uses.
    pub fn view_count(self) -> usize {
        match self {
            Protocol::OneView => 1,
            Protocol::TwoView | Protocol::CaptureRange | Protocol::Global => 2,
        }
    }
}

/// What an experiment's cases are drawn from, besides the volume and cameras.
#[derive(Clone, Debug, PartialEq)]
pub struct CasePlan {
    /// The protocol.
    pub protocol: Protocol,
    /// The experiment's seed; run `k` draws from stream `k` of `ChaCha8(seed)`.
    pub seed: u64,
    /// Largest translation of an offset, mm (capture range: sets the direction mix only).
    pub max_translation_mm: f64,
    /// Largest rotation of an offset, degrees (capture range: sets the direction mix only).
    pub max_rotation_deg: f64,
    /// Uniform noise added to each target, as a fraction of its range (the paper: 0.2).
    pub noise_fraction: f64,
    /// Capture range: initial mTRE is spread over `[0, capture_max_mm]`.
    pub capture_max_mm: f64,
    /// Width of the initial-mTRE bins, mm (capture range and the success-per-bin plot).
    pub bin_mm: f64,
    /// The global protocol's region, views (1: AP only; 2: AP and lateral) and the fraction
    /// of truths drawn just outside the region.
    pub global: Option<GlobalPlan>,
}

/// What the global protocol's cases are drawn from.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GlobalPlan {
    /// The region the truths are drawn from (and the search explores).
    pub region: SearchRegion,
    /// Views: 1 (AP) or 2 (AP and lateral).
    pub views: usize,
    /// Fraction of the runs whose truth lies just outside the region
    /// ([`SearchRegion::sample_outside`]).
    pub outside_fraction: f64,
}

impl CasePlan {
    /// The paper's settings for a protocol: its offsets, 20 % noise, capture range 0..40 mm in
    /// bins of 2 mm.
    pub fn new(protocol: Protocol, seed: u64) -> Self {
        let (max_translation_mm, max_rotation_deg) = protocol.default_offsets();
        Self {
            protocol,
            seed,
            max_translation_mm,
            max_rotation_deg,
            noise_fraction: 0.2,
            capture_max_mm: 40.0,
            bin_mm: 2.0,
            global: (protocol == Protocol::Global).then(|| GlobalPlan {
                region: SearchRegion::default(),
                views: 2,
                outside_fraction: 0.0,
            }),
        }
    }

    /// Check the numbers: offsets and noise finite and non-negative, bins positive.
    pub fn validate(&self) -> Result<()> {
        let checks = [
            ("max_translation_mm", self.max_translation_mm, false),
            ("max_rotation_deg", self.max_rotation_deg, false),
            ("noise_fraction", self.noise_fraction, false),
            ("capture_max_mm", self.capture_max_mm, true),
            ("bin_mm", self.bin_mm, true),
        ];
        for (field, value, positive) in checks {
            let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
            if !ok {
                return Err(Error::invalid(
                    field,
                    if positive {
                        "a finite value > 0"
                    } else {
                        "a finite value >= 0"
                    },
                    value,
                ));
            }
        }
        if let Some(g) = &self.global {
            g.region.validate()?;
            if !(1..=2).contains(&g.views) {
                return Err(Error::invalid(
                    "views",
                    "1 (AP) or 2 (AP and lateral)",
                    g.views,
                ));
            }
            if !(g.outside_fraction.is_finite() && (0.0..=1.0).contains(&g.outside_fraction)) {
                return Err(Error::invalid(
                    "outside_region",
                    "a fraction from 0 to 1",
                    g.outside_fraction,
                ));
            }
        }
        if self.protocol == Protocol::CaptureRange
            && self.max_translation_mm == 0.0
            && self.max_rotation_deg == 0.0
        {
            return Err(Error::invalid(
                "max_translation_mm",
                "a non-zero translation or rotation mix for the capture range",
                0.0,
            ));
        }
        Ok(())
    }
}

/// The target points of every experiment: the paper's 200 mm cube with a 10 mm step about the
/// volume's centre.
pub fn experiment_points(setup: &TwoViewSetup) -> Vec<Point3<f64>> {
    super::default_target_points(&setup.volume.grid)
}

/// Case `run` of an experiment: the true pose (a random offset from the identity), the start
/// (the identity) and the protocol's noisy targets.
pub fn experiment_case(
    setup: &TwoViewSetup,
    plan: &CasePlan,
    points: &[Point3<f64>],
    run: usize,
) -> TwoViewCase {
    let mut rng = ChaCha8Rng::seed_from_u64(plan.seed);
    rng.set_stream(run as u64);
    let centre = setup.volume.grid.centre_in_ct();
    if let (Protocol::Global, Some(global)) = (plan.protocol, &plan.global) {
        return global_case(setup, plan, global, &mut rng, centre);
    }
    let offset = match plan.protocol {
        Protocol::TwoView | Protocol::OneView => {
            random_offset(&mut rng, plan.max_translation_mm, plan.max_rotation_deg)
        }
        Protocol::Global => [0.0; 6],
        Protocol::CaptureRange => {
            let bins = bin_count(plan.capture_max_mm, plan.bin_mm);
            let bin = run % bins;
            let lo = bin as f64 * plan.bin_mm;
            let hi = (lo + plan.bin_mm).min(plan.capture_max_mm);
            let target_mm = rng.gen_range(lo..=hi);
            offset_with_tre(&mut rng, plan, centre, points, target_mm)
        }
    };
    let truth = Pose::new(offset, centre);
    let cameras = &setup.cameras[..plan.protocol.view_count().min(setup.cameras.len())];
    let views = setup.targets(cameras, &truth, plan.noise_fraction, &mut rng);
    TwoViewCase {
        truth,
        start: Pose::new([0.0; 6], centre),
        views,
    }
}

/// A global case: the truth drawn over the region (or just outside it, for the plan's
/// fraction of the runs), the identity as the start the initial error is measured from.
fn global_case(
    setup: &TwoViewSetup,
    plan: &CasePlan,
    global: &GlobalPlan,
    rng: &mut ChaCha8Rng,
    centre: Point3<f64>,
) -> TwoViewCase {
    let cameras = &setup.cameras[..global.views.min(setup.cameras.len())];
    let all: Vec<_> = cameras.iter().map(|(_, c)| c).collect();
    let outside = rng.gen::<f64>() < global.outside_fraction;
    let drawn = if outside {
        global.region.sample_outside(rng, centre, &all)
    } else {
        global.region.sample(rng, centre, &all)
    };
    let truth = drawn.unwrap_or_else(|| Pose::new([0.0; 6], centre));
    let views = setup.targets(cameras, &truth, plan.noise_fraction, rng);
    TwoViewCase {
        truth,
        start: Pose::new([0.0; 6], centre),
        views,
    }
}

/// An offset in a random direction (translation direction and rotation axis uniform, the
/// plan's rotation-to-translation mix) scaled so that its mTRE from the identity is
/// `target_mm`, by bisection on the scale (mTRE grows with it).
fn offset_with_tre(
    rng: &mut impl Rng,
    plan: &CasePlan,
    centre: Point3<f64>,
    points: &[Point3<f64>],
    target_mm: f64,
) -> PoseParams {
    let t_dir = random_unit(rng).into_inner();
    let axis = random_unit(rng);
    let params_at = |s: f64| -> PoseParams {
        let t: Vector3<f64> = t_dir * (plan.max_translation_mm * s);
        let r = Rotation3::from_axis_angle(&axis, (plan.max_rotation_deg * s).to_radians());
        let [rx, ry, rz] = angles_deg_from_rotation(r.matrix());
        [t.x, t.y, t.z, rx, ry, rz]
    };
    let identity = Pose::new([0.0; 6], centre).world_from_ct();
    let tre_at = |s: f64| {
        mean_tre(
            &identity,
            &Pose::new(params_at(s), centre).world_from_ct(),
            points,
        )
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    // Rotations past 180 degrees wrap around: grow the bracket only while that cannot happen.
    while tre_at(hi) < target_mm && plan.max_rotation_deg * hi * 2.0 < 180.0 && hi < 1e6 {
        hi *= 2.0;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if tre_at(mid) < target_mm {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    params_at(0.5 * (lo + hi))
}

fn bin_count(max_mm: f64, bin_mm: f64) -> usize {
    ((max_mm / bin_mm).ceil() as usize).max(1)
}

/// What the statistics need from one registration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOutcome {
    /// mTRE of the start, mm.
    pub initial_tre_mm: f64,
    /// mTRE of the result, mm.
    pub final_tre_mm: f64,
    /// Mean projection error of the result over the views, pixels.
    pub final_pe_px: f64,
    /// Wall time of the registration, seconds.
    pub wall_s: f64,
}

/// The runs whose initial mTRE falls in `[lo_mm, hi_mm)`, and how many of them succeeded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TreBin {
    /// Lower edge, mm.
    pub lo_mm: f64,
    /// Upper edge, mm.
    pub hi_mm: f64,
    /// Runs in the bin.
    pub runs: usize,
    /// Runs with a final mTRE below the success threshold.
    pub successes: usize,
}

/// Success counts per bin of initial mTRE: bins of `bin_mm` from 0 up to the largest initial
/// mTRE seen (at least one bin). `success_mm` is the threshold on the final mTRE.
pub fn success_by_bin(outcomes: &[RunOutcome], success_mm: f64, bin_mm: f64) -> Vec<TreBin> {
    let largest = outcomes
        .iter()
        .map(|o| o.initial_tre_mm)
        .fold(0.0f64, f64::max);
    let n = ((largest / bin_mm).floor() as usize + 1).max(1);
    let mut bins: Vec<TreBin> = (0..n)
        .map(|b| TreBin {
            lo_mm: b as f64 * bin_mm,
            hi_mm: (b + 1) as f64 * bin_mm,
            runs: 0,
            successes: 0,
        })
        .collect();
    for o in outcomes {
        let b = ((o.initial_tre_mm / bin_mm).floor().max(0.0) as usize).min(n - 1);
        bins[b].runs += 1;
        bins[b].successes += (o.final_tre_mm < success_mm) as usize;
    }
    bins
}

/// The capture range, mm: the upper edge of the last bin in the unbroken sequence of bins from
/// 0 mm in which at least `min_rate` of the runs succeed (van de Kraats et al. 2005 use 95 %).
/// Empty bins neither break the sequence nor extend it; 0 when the first occupied bin fails.
pub fn capture_range(bins: &[TreBin], min_rate: f64) -> f64 {
    let mut range = 0.0;
    for bin in bins {
        if bin.runs == 0 {
            continue;
        }
        if (bin.successes as f64) < min_rate * bin.runs as f64 {
            break;
        }
        range = bin.hi_mm;
    }
    range
}

/// One optimiser's summary over an experiment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// Runs.
    pub runs: usize,
    /// Runs with a final mTRE below `success_mm`.
    pub successes: usize,
    /// Runs with a final mTRE below 1 mm.
    pub successes_below_1mm: usize,
    /// Mean final mTRE of the successes, mm (`None` without any).
    pub mean_success_tre_mm: Option<f64>,
    /// Median final mTRE of the successes, mm (`None` without any).
    pub median_success_tre_mm: Option<f64>,
    /// Median final projection error of the successes, px (`None` without any).
    pub median_success_pe_px: Option<f64>,
    /// The capture range (95 % success per bin of `bin_mm`), mm.
    pub capture_range_mm: f64,
    /// Median wall time per registration, s.
    pub median_wall_s: f64,
}

/// The median (mean of the middle two for an even count); NaN for no values.
pub fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Summarise runs: success means a final mTRE below `success_mm` (van de Kraats et al.: 2 mm);
/// the capture range uses bins of `bin_mm` and a 95 % success rate.
pub fn summarize(outcomes: &[RunOutcome], success_mm: f64, bin_mm: f64) -> Summary {
    let successes: Vec<&RunOutcome> = outcomes
        .iter()
        .filter(|o| o.final_tre_mm < success_mm)
        .collect();
    let tres: Vec<f64> = successes.iter().map(|o| o.final_tre_mm).collect();
    let pes: Vec<f64> = successes.iter().map(|o| o.final_pe_px).collect();
    let times: Vec<f64> = outcomes.iter().map(|o| o.wall_s).collect();
    Summary {
        runs: outcomes.len(),
        successes: successes.len(),
        successes_below_1mm: outcomes.iter().filter(|o| o.final_tre_mm < 1.0).count(),
        mean_success_tre_mm: (!tres.is_empty())
            .then(|| tres.iter().sum::<f64>() / tres.len() as f64),
        median_success_tre_mm: (!tres.is_empty()).then(|| median(&tres)),
        median_success_pe_px: (!pes.is_empty()).then(|| median(&pes)),
        capture_range_mm: capture_range(&success_by_bin(outcomes, success_mm, bin_mm), 0.95),
        median_wall_s: median(&times),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(initial: f64, fin: f64) -> RunOutcome {
        RunOutcome {
            initial_tre_mm: initial,
            final_tre_mm: fin,
            final_pe_px: fin / 2.0,
            wall_s: 1.0,
        }
    }

    #[test]
    fn capture_range_is_the_last_bin_of_the_unbroken_successful_run() {
        // Bins of 2 mm: [0,2) 2/2, [2,4) empty, [4,6) 19/20 = 95 %, [6,8) 1/2, [8,10) 1/1.
        let mut runs = vec![outcome(0.5, 0.1), outcome(1.5, 0.2)];
        runs.extend((0..19).map(|_| outcome(5.0, 0.3)));
        runs.push(outcome(5.5, 9.0));
        runs.extend([outcome(6.5, 0.1), outcome(7.0, 12.0), outcome(9.0, 0.4)]);
        let bins = success_by_bin(&runs, 2.0, 2.0);
        assert_eq!(bins.len(), 5);
        assert_eq!((bins[2].runs, bins[2].successes), (20, 19));
        assert_eq!(bins[1].runs, 0);
        assert_eq!(capture_range(&bins, 0.95), 6.0);
        // A failing first bin gives no capture range.
        assert_eq!(
            capture_range(&success_by_bin(&[outcome(1.0, 5.0)], 2.0, 2.0), 0.95),
            0.0
        );
    }

    #[test]
    fn summary_counts_and_averages_only_the_successes() {
        let runs = [outcome(3.0, 0.5), outcome(4.0, 1.5), outcome(30.0, 25.0)];
        let s = summarize(&runs, 2.0, 2.0);
        assert_eq!((s.runs, s.successes, s.successes_below_1mm), (3, 2, 1));
        assert!((s.mean_success_tre_mm.unwrap() - 1.0).abs() < 1e-12);
        assert!((s.median_success_tre_mm.unwrap() - 1.0).abs() < 1e-12);
        assert!((s.median_success_pe_px.unwrap() - 0.5).abs() < 1e-12);
        // Without a success there is no success statistic (never NaN in an output).
        let none = summarize(&[], 2.0, 5.0);
        assert_eq!(none.median_success_tre_mm, None);
        assert_eq!(s.capture_range_mm, 6.0);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn cases_depend_only_on_seed_and_run_and_capture_starts_hit_their_bins() {
        let setup = TwoViewSetup::new(24, 8.0, 24, 8.0).unwrap();
        let points = experiment_points(&setup);
        let two = CasePlan::new(Protocol::TwoView, 7);
        let a = experiment_case(&setup, &two, &points, 3);
        let b = experiment_case(&setup, &two, &points, 3);
        let c = experiment_case(&setup, &two, &points, 4);
        assert_eq!(a.truth, b.truth);
        assert_eq!(a.views[1].image.data, b.views[1].image.data);
        assert_ne!(a.truth, c.truth);
        assert_eq!(a.views.len(), 2);
        let one = CasePlan::new(Protocol::OneView, 7);
        assert_eq!(experiment_case(&setup, &one, &points, 0).views.len(), 1);

        let capture = CasePlan::new(Protocol::CaptureRange, 7);
        for run in 0..25 {
            let case = experiment_case(&setup, &capture, &points, run);
            let tre = mean_tre(
                &case.start.world_from_ct(),
                &case.truth.world_from_ct(),
                &points,
            );
            let bin = (run % 20) as f64 * 2.0;
            assert!(
                tre >= bin - 1e-6 && tre <= bin + 2.0 + 1e-6,
                "run {run}: {tre}"
            );
        }
    }

    #[test]
    fn bad_plans_are_refused_with_the_field_named() {
        let mut plan = CasePlan::new(Protocol::TwoView, 1);
        plan.bin_mm = 0.0;
        assert!(plan.validate().unwrap_err().to_string().contains("bin_mm"));
        let mut plan = CasePlan::new(Protocol::OneView, 1);
        plan.noise_fraction = f64::NAN;
        assert!(plan
            .validate()
            .unwrap_err()
            .to_string()
            .contains("noise_fraction"));
        assert!(CasePlan::new(Protocol::CaptureRange, 1).validate().is_ok());
        assert_eq!("one-view".parse::<Protocol>(), Ok(Protocol::OneView));
        assert!("x".parse::<Protocol>().is_err());
    }
}
