//! How sure a registration is: per-parameter uncertainty and a failure detector, from 15
//! poses around the result at the finest level (15 DRRs per view).
//!
//! **Uncertainty** (Gauss-Newton, the least-squares covariance of the pose given the image
//! noise): per view, the target `y` is fitted by `a d + b` to the DRR `d` at the found pose
//! over the pixels the cost uses; the residual variance `s_k^2` of that fit is the view's
//! noise scale (what the DRR model does not explain: image noise, and model mismatch where
//! there is one, which makes the figure conservative). The DRR's derivatives `J_k` by central
//! differences at `+-h_i` (`h` = 10 x the finest level's stop tolerance, 1 mm and 0.6 degrees
//! by default) give the information `I = sum_k a_k^2 J_k^T J_k / s_k^2` (pixels taken as
//! independent), the covariance `I^-1`, standard deviations in mm and degrees, and the
//! worst-constrained translation (the largest eigenvector of the translation block), for
//! example the depth along the beam with one view. The source is the textbook covariance of
//! a nonlinear least-squares estimate (e.g. Press et al., Numerical Recipes, 15.5-15.6).
//!
//! **Failure detector** (each test a reason; thresholds in [`ConfidenceThresholds`]):
//! - *residual*: per view, the fit's residual variance over the noise the target itself shows
//!   (Immerkaer's estimator, "Fast noise variance estimation", CVIU 1996, on the used pixels),
//!   `s_k^2 / (n_k^2 + 1e-3 var(y_k))`; near 1 where the DRR explains all but the noise;
//! - *minimum*: the cost at the 12 nearby poses `+-h_i` is not below the found cost;
//! - *depth*: the found cost against the mean cost at the 2 distant poses `p +- 5 h`;
//! - *agreement*: each view's own Gauss-Newton step from the found pose (the pose change
//!   that view alone would want), in that view's own standard deviations, when the step is
//!   also longer than half the derivative step (noise-free targets make the deviations tiny,
//!   and a move of a few stop tolerances is no sign of failure);
//! - *residual depth* (real radiographs only): `1 - s^2 / s_far^2`, the found pose's residual
//!   variance over the mean of the two distant poses' (least-squares fits of the target,
//!   histogram-matched to each DRR): a measure-independent depth that sees a false minimum of
//!   the measure;
//! - *uncertainty*: the standard deviations;
//! - *one real radiograph*: its depth is never trusted (the imaging chain biases the
//!   magnification cue by millimetres, far beyond the noise deviation).
//!
//! The module judges images, masks and numbers only: the registration renders the 15 poses
//! and hands over one [`ViewEvidence`] per view ([`Evidence`]); [`assess`] is the one place
//! that decides the verdict, the search's stop at its bound included.
//!
//! A view given as a real radiograph (`IntensityModel::Raw` or `Processed`: not a line
//! integral)
//! is first mapped onto the DRR's values by histogram matching (the monotone map between
//! them), so that the covariance is in the DRR's units; its residual and agreement tests are
//! not applied: a real radiograph differs from any DRR by more than noise (scatter, beam
//! hardening, blur, unsharp masking, the tone curve: 10-33 x the noise at the true pose in the
//! realistic phantom study, docs/experiments/realistic-phantom-*), so those two tests would
//! measure the mismatch, not the pose; the residual depth test stands in for them.

use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3, Vector6};

use crate::metric::Mask;
use crate::volume::Image2;

crate::closed_choice! {
    /// How far a registration result can be trusted (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum Verdict as "confidence verdict" {
        /// Every test passed.
        #[default]
        Ok = "ok",
        /// Some test is borderline: check the result.
        Doubtful = "doubtful",
        /// The result is very likely wrong.
        Failed = "failed",
    }
}

/// The failure detector's thresholds (see the module documentation for each test).
#[derive(Clone, Debug, PartialEq)]
pub struct ConfidenceThresholds {
    /// A view's residual-to-noise ratio above this is a failure.
    pub residual_failed: f64,
    /// A view's residual-to-noise ratio above this is doubtful.
    pub residual_doubtful: f64,
    /// The distant poses' mean cost rise over the found cost, relative to the larger of their
    /// magnitudes, below this is doubtful (a shallow minimum).
    pub depth_doubtful: f64,
    /// A view's own step longer than this many of its own standard deviations is doubtful...
    pub disagreement_sd: f64,
    /// ... when it is also longer than this fraction of the derivative step `h` (in mm or in
    /// degrees): a smaller move is within what the registration resolves (5 stop tolerances
    /// by default), however small the noise makes the standard deviations.
    pub disagreement_min_step: f64,
    /// A real radiograph's residual depth (`Confidence::residual_depth`) below this is
    /// doubtful: the found pose explains the image hardly better than poses `5 h` away.
    pub residual_depth_doubtful: f64,
    /// A translation standard deviation above this (mm) is doubtful.
    pub sd_mm: f64,
    /// A rotation standard deviation above this (degrees) is doubtful.
    pub sd_deg: f64,
}

impl Default for ConfidenceThresholds {
    fn default() -> Self {
        Self {
            residual_failed: 4.0,
            residual_doubtful: 1.5,
            depth_doubtful: 0.02,
            disagreement_sd: 8.0,
            disagreement_min_step: 0.5,
            residual_depth_doubtful: 0.1,
            sd_mm: 1.0,
            sd_deg: 1.0,
        }
    }
}

/// What a result's confidence assessment found.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub struct Confidence {
    /// `ok`, `doubtful` or `failed`.
    pub verdict: Verdict,
    /// Why, one sentence per test that did not pass (empty when `ok`).
    pub reasons: Vec<String>,
    /// Standard deviation per parameter: tx, ty, tz (mm), rx, ry, rz (degrees).
    pub sd: [f64; 6],
    /// The worst-constrained translation direction (world frame, unit).
    pub worst_direction: [f64; 3],
    /// Its standard deviation, mm.
    pub worst_sd_mm: f64,
    /// Per view: residual variance over the target's own noise variance (`None`: the view's
    /// DRR is blank).
    pub residual_to_noise: Vec<Option<f64>>,
    /// Per view: the length of the view's own Gauss-Newton step, mm and degrees.
    pub view_step: Vec<Option<[f64; 2]>>,
    /// Per view: that step in the view's own standard deviations.
    pub view_step_sd: Vec<Option<f64>>,
    /// Per view: `1 - s^2 / s_far^2`, how much less of the target the DRR at the found pose
    /// leaves unexplained than the DRRs at the two distant poses do (least-squares fits of the
    /// target, histogram-matched to each DRR for a real radiograph): whatever the measure, a
    /// right pose explains the image clearly better than poses `5 h` away.
    #[serde(default)]
    pub residual_depth: Vec<Option<f64>>,
    /// The distant poses' mean cost rise over the found cost, relative.
    pub depth: f64,
    /// DRRs rendered for the assessment (all views).
    pub drr_count: usize,
    /// Wall time of the assessment, seconds.
    pub wall_s: f64,
}

/// Immerkaer's noise variance estimate over the pixels whose 3x3 neighbourhood is used:
/// `sigma = sqrt(pi / 2) mean |N * I| / 6` with `N = [1 -2 1; -2 4 -2; 1 -2 1]`.
pub fn noise_variance(image: &Image2<f32>, used: &dyn Fn(usize) -> bool) -> f64 {
    let (w, h) = (image.width, image.height);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for v in 1..h.saturating_sub(1) {
        for u in 1..w.saturating_sub(1) {
            let i = v * w + u;
            let around = [
                i - w - 1,
                i - w,
                i - w + 1,
                i - 1,
                i,
                i + 1,
                i + w - 1,
                i + w,
                i + w + 1,
            ];
            if !around.iter().all(|&j| used(j)) {
                continue;
            }
            let p = |j: usize| f64::from(image.data[j]);
            let l = p(around[0]) - 2.0 * p(around[1]) + p(around[2]) - 2.0 * p(around[3])
                + 4.0 * p(around[4])
                - 2.0 * p(around[5])
                + p(around[6])
                - 2.0 * p(around[7])
                + p(around[8]);
            sum += l.abs();
            n += 1;
        }
    }
    if n == 0 {
        return 0.0;
    }
    let sigma = (std::f64::consts::PI / 2.0).sqrt() * sum / (6.0 * n as f64);
    sigma * sigma
}

/// One view's share of the assessment.
struct ViewFit {
    /// `a^2 J^T J / s^2`.
    information: Matrix6<f64>,
    /// `a^2 J^T J` and `a J^T r` for the view's own step.
    jtj: Matrix6<f64>,
    jtr: Vector6<f64>,
    /// The view's residual variance `s^2`.
    s2: f64,
    residual_to_noise: f64,
}

/// Fit one view: `drrs[0]` at the found pose, `drrs[1 + 2i]` at `+h_i`, `drrs[2 + 2i]` at
/// `-h_i`; `None` when the DRR is constant over the used pixels (the CT is out of view).
fn fit_view(
    target: &Image2<f32>,
    used: &[usize],
    drrs: &[Vec<f32>],
    h: &[f64; 6],
) -> Option<ViewFit> {
    let n = used.len() as f64;
    let y: Vec<f64> = used.iter().map(|&i| f64::from(target.data[i])).collect();
    let d: Vec<f64> = used.iter().map(|&i| f64::from(drrs[0][i])).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / n;
    let (my, md) = (mean(&y), mean(&d));
    let var_d = d.iter().map(|x| (x - md).powi(2)).sum::<f64>() / n;
    let var_y = y.iter().map(|x| (x - my).powi(2)).sum::<f64>() / n;
    if var_d <= 1e-12 * (md * md).max(f64::MIN_POSITIVE) || n < 16.0 {
        return None;
    }
    let cov_yd = y
        .iter()
        .zip(&d)
        .map(|(a, b)| (a - my) * (b - md))
        .sum::<f64>()
        / n;
    let a = cov_yd / var_d;
    let r: Vec<f64> = y
        .iter()
        .zip(&d)
        .map(|(yi, di)| (yi - my) - a * (di - md))
        .collect();
    let s2 = (r.iter().map(|x| x * x).sum::<f64>() / (n - 2.0)).max(f64::MIN_POSITIVE);
    // Jacobian columns, centred (the offset b absorbs a constant change).
    let columns: Vec<Vec<f64>> = (0..6)
        .map(|k| {
            let col: Vec<f64> = used
                .iter()
                .map(|&i| {
                    a * (f64::from(drrs[1 + 2 * k][i]) - f64::from(drrs[2 + 2 * k][i]))
                        / (2.0 * h[k])
                })
                .collect();
            let m = mean(&col);
            col.into_iter().map(|c| c - m).collect()
        })
        .collect();
    let jtj = Matrix6::from_fn(|p, q| {
        columns[p]
            .iter()
            .zip(&columns[q])
            .map(|(x, y)| x * y)
            .sum::<f64>()
    });
    let jtr = Vector6::from_fn(|p, _| columns[p].iter().zip(&r).map(|(x, y)| x * y).sum());
    let mut inside = vec![false; target.data.len()];
    for &i in used {
        inside[i] = true;
    }
    let noise = noise_variance(target, &|j| inside[j]);
    Some(ViewFit {
        information: jtj / s2,
        jtj,
        jtr,
        s2,
        residual_to_noise: s2 / (noise + 1e-3 * var_y),
    })
}

/// The fraction of `target`'s variance over `idx` that the best linear map of `drr` leaves.
fn unexplained(target: &Image2<f32>, idx: &[usize], drr: &[f32]) -> Option<f64> {
    let values: Vec<f64> = idx.iter().map(|&i| f64::from(target.data[i])).collect();
    let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len().max(1) as f64;
    (var > 0.0).then_some(())?;
    Some(residual_variance(target, idx, drr)? / var)
}

/// Why a line-integral view's residual test failed when the model, not the pose, is wrong:
/// at the found pose another model explains the image at least twice as well as the line
/// integral's linear map does: `raw` (its log, linear) or `processed` (without the borders,
/// marks and clipped pixels the image shows, through the best monotone tone curve: the
/// histogram matching of a radiograph's assessment). `None` when neither does: then the
/// pose is the likelier cause.
fn model_mismatch(target: &Image2<f32>, idx: &[usize], drr: &[f32]) -> Option<String> {
    use crate::register::IntensityModel;
    let linear = unexplained(target, idx, drr)?;
    let used = crate::metric::Mask::new(target.width, target.height, {
        let mut m = vec![false; target.data.len()];
        for &i in idx {
            m[i] = true;
        }
        m
    })
    .ok()?;
    let log = IntensityModel::Raw.registration_target(target, Some(&used));
    let raw = unexplained(&log, idx, drr).unwrap_or(1.0);
    let anatomy = IntensityModel::Processed.registration_mask(target, Some(&used))?;
    let kept: Vec<usize> = idx.iter().copied().filter(|&i| anatomy.data[i]).collect();
    let processed = if kept.len() >= 16 {
        let matched = rank_matched(target, &rank_order(target, &kept), drr, &kept);
        unexplained(&matched, &kept, drr).unwrap_or(1.0)
    } else {
        1.0
    };
    let (better, name, what) = if raw <= processed {
        (raw, "raw", "detector counts")
    } else {
        (processed, "processed", "a display-ready radiograph")
    };
    (better < 0.5 * linear).then(|| {
        format!(
            "it does not behave like a line integral: at the found pose a linear map of the DRR \
             leaves {:.1} % of it unexplained, the `{name}` model {:.1} % (the model, not the \
             pose, is wrong); if it is {what}, set intensity = \"{name}\"",
            100.0 * linear,
            100.0 * better
        )
    })
}

/// The residual variance of the least-squares fit `y = a d + b` over the used pixels
/// (denominator `n - 2`), or `None` when `d` is constant there.
fn residual_variance(target: &Image2<f32>, used: &[usize], drr: &[f32]) -> Option<f64> {
    let n = used.len() as f64;
    if n < 16.0 {
        return None;
    }
    let (mut sy, mut sd) = (0.0, 0.0);
    for &i in used {
        sy += f64::from(target.data[i]);
        sd += f64::from(drr[i]);
    }
    let (my, md) = (sy / n, sd / n);
    let (mut vyy, mut vdd, mut vyd) = (0.0, 0.0, 0.0);
    for &i in used {
        let (y, d) = (f64::from(target.data[i]) - my, f64::from(drr[i]) - md);
        vyy += y * y;
        vdd += d * d;
        vyd += y * d;
    }
    if vdd <= 1e-12 * n * (md * md).max(f64::MIN_POSITIVE) {
        return None;
    }
    Some(((vyy - vyd * vyd / vdd) / (n - 2.0)).max(0.0))
}

/// The tests on the cost's shape about the found pose, from the costs at the 15 poses of
/// [`stencil`]: the minimum (no neighbour `+-h_i` clearly lower) and its depth (the distant
/// poses' mean cost rise, relative), which is returned with the flags.
fn cost_shape(
    costs: &[f64],
    step: &[f64; 6],
    thresholds: &ConfidenceThresholds,
) -> (f64, Vec<(Verdict, String)>) {
    let mut flags = Vec::new();
    let far_mean = 0.5 * (costs[13] + costs[14]);
    let names = ["tx", "ty", "tz", "rx", "ry", "rz"];
    // A neighbour counts as lower when it gains more than 1 % of the distant poses' rise:
    // an optimiser that stopped within its tolerance of the minimum is at the minimum.
    let margin = 0.01 * (far_mean - costs[0]).abs();
    for i in 0..6 {
        for (j, sign) in [(1 + 2 * i, "+"), (2 + 2 * i, "-")] {
            if costs[j] < costs[0] - margin {
                flags.push((
                    Verdict::Doubtful,
                    format!(
                        "not at a minimum: the cost is lower at {sign}{} {}",
                        step[i], names[i]
                    ),
                ));
            }
        }
    }
    let depth = (far_mean - costs[0]) / far_mean.abs().max(costs[0].abs()).max(1e-300);
    if depth < thresholds.depth_doubtful {
        flags.push((
            Verdict::Doubtful,
            format!(
                "a shallow minimum: poses {} mm / {} degrees away in every parameter cost only \
                 {:.1} % more",
                5.0 * step[0],
                5.0 * step[3],
                100.0 * depth
            ),
        ));
    }
    (depth, flags)
}

/// One view's part of the assessment: its information and figures, and the verdicts of the
/// per-view tests (residual, blank, agreement, residual depth) with their reasons.
#[derive(Default)]
struct ViewAssessment {
    information: Matrix6<f64>,
    residual_to_noise: Option<f64>,
    step: Option<[f64; 2]>,
    step_sd: Option<f64>,
    residual_depth: Option<f64>,
    flags: Vec<(Verdict, String)>,
}

/// Assess view `k` from its DRRs at the 15 poses of [`stencil`]; a real radiograph (not a
/// line integral) is histogram-matched first, and the residual and agreement tests are not
/// applied to it.
fn assess_view(
    k: usize,
    view: &ViewEvidence,
    step: &[f64; 6],
    thresholds: &ConfidenceThresholds,
) -> ViewAssessment {
    let (target, line_integral, drrs) = (&view.target, view.line_integral, &view.drrs);
    let idx: Vec<usize> = match &view.used {
        Some(m) => (0..m.data.len()).filter(|&i| m.data[i]).collect(),
        None => (0..target.data.len()).collect(),
    };
    // A real radiograph is first mapped onto the DRR's values by matching their histograms,
    // so that the fit's linear model holds as well as it can; its pixels' rank order is the
    // same for every DRR it is matched to.
    let order = (!line_integral).then(|| rank_order(target, &idx));
    let matched = |drr: &[f32]| match &order {
        None => std::borrow::Cow::Borrowed(target),
        Some(order) => std::borrow::Cow::Owned(rank_matched(target, order, drr, &idx)),
    };
    let mut out = ViewAssessment::default();
    let Some(fit) = fit_view(&matched(&drrs[0]), &idx, &drrs[..13], step) else {
        out.flags.push((
            Verdict::Failed,
            format!("view {k}: the DRR is blank where the target is used (the CT is out of view)"),
        ));
        return out;
    };
    out.information = fit.information;
    let own = inverse_floored(&fit.jtj) * fit.jtr;
    let step_len = [
        Vector3::new(own[0], own[1], own[2]).norm(),
        Vector3::new(own[3], own[4], own[5]).norm(),
    ];
    // The step in the view's own standard deviations: sqrt(g^T I^-1 g) with the score
    // g = J^T r / s^2 and the information I = J^T J / s^2. Noise alone gives about sqrt(6);
    // a view that disagrees with the others gives much more.
    let chi = (fit.jtr.dot(&own) / fit.s2).max(0.0).sqrt();
    out.residual_to_noise = Some(fit.residual_to_noise);
    out.step = Some(step_len);
    out.step_sd = Some(chi);
    let far: Vec<f64> = drrs[13..15]
        .iter()
        .filter_map(|d| residual_variance(&matched(d), &idx, d))
        .collect();
    // The found pose's residual variance is the fit's `s^2` (the same least-squares fit).
    if let &[a, b] = &far[..] {
        let depth = 1.0 - fit.s2 / (0.5 * (a + b)).max(f64::MIN_POSITIVE);
        out.residual_depth = Some(depth);
        // A real radiograph has no noise reference for its residual (the residual test), but
        // poses 5 h away are one: at a right pose the DRR explains the image clearly better
        // than there, at a false minimum of the measure hardly at all.
        if !line_integral && depth < thresholds.residual_depth_doubtful {
            out.flags.push((
                Verdict::Doubtful,
                format!(
                    "view {k}: the DRR explains the radiograph only {:.1} % better than at poses \
                     {} mm / {} degrees away (a false minimum of the measure?)",
                    100.0 * depth,
                    5.0 * step[0],
                    5.0 * step[3]
                ),
            ));
        }
    }
    // A real radiograph is not a DRR up to noise and a linear map (scatter, beam hardening,
    // processing): its residual and its own step measure that mismatch, not the pose, so
    // those two tests apply to DRR-like (line-integral) views only.
    let residual = format!(
        "view {k}: the DRR leaves {:.1} x the image noise unexplained",
        fit.residual_to_noise
    );
    if line_integral && fit.residual_to_noise > thresholds.residual_failed {
        let residual = match model_mismatch(target, &idx, &drrs[0]) {
            Some(cause) => format!("{residual}: {cause}"),
            None => residual,
        };
        out.flags.push((Verdict::Failed, residual));
    } else if line_integral && fit.residual_to_noise > thresholds.residual_doubtful {
        out.flags.push((Verdict::Doubtful, residual));
    }
    let resolved = step_len[0]
        > thresholds.disagreement_min_step * step[0].max(step[1]).max(step[2])
        || step_len[1] > thresholds.disagreement_min_step * step[3].max(step[4]).max(step[5]);
    if line_integral && chi > thresholds.disagreement_sd && resolved {
        out.flags.push((
            Verdict::Doubtful,
            format!(
                "view {k} disagrees: alone it would move the pose {:.2} mm and {:.2} degrees, \
                 {chi:.1} of its own standard deviations",
                step_len[0], step_len[1]
            ),
        ));
    }
    out
}

/// The used pixels (`idx`) in increasing order of the target's values.
fn rank_order(target: &Image2<f32>, idx: &[usize]) -> Vec<usize> {
    let mut by_target: Vec<usize> = idx.to_vec();
    by_target.sort_by(|&a, &b| target.data[a].total_cmp(&target.data[b]));
    by_target
}

/// `target` with its used pixels (`idx`) replaced by the values of `drr` of the same rank
/// (histogram matching, ties in the target given the mean of their ranks' values): the
/// monotone map that best turns the target into the DRR's units. `by_target` is
/// [`rank_order`]`(target, idx)`.
fn rank_matched(
    target: &Image2<f32>,
    by_target: &[usize],
    drr: &[f32],
    idx: &[usize],
) -> Image2<f32> {
    let mut values: Vec<f32> = idx.iter().map(|&i| drr[i]).collect();
    values.sort_by(f32::total_cmp);
    let mut out = target.clone();
    let mut start = 0;
    while start < by_target.len() {
        let level = target.data[by_target[start]];
        let mut end = start;
        while end < by_target.len() && target.data[by_target[end]] == level {
            end += 1;
        }
        let mean = values[start..end]
            .iter()
            .map(|&v| f64::from(v))
            .sum::<f64>()
            / (end - start) as f64;
        for &i in &by_target[start..end] {
            out.data[i] = mean as f32;
        }
        start = end;
    }
    out
}

/// `m^-1` through its eigenvalues, each floored at `1e-12` of the largest (a direction with
/// no information gets a huge, finite variance).
fn inverse_floored(m: &Matrix6<f64>) -> Matrix6<f64> {
    let e = SymmetricEigen::new(*m);
    let top = e.eigenvalues.max().max(f64::MIN_POSITIVE);
    let inv = e.eigenvalues.map(|l| 1.0 / l.max(1e-12 * top));
    e.eigenvectors * Matrix6::from_diagonal(&inv) * e.eigenvectors.transpose()
}

/// The 15 poses of the assessment: the found pose, `+-h_i`, then the two distant poses
/// `p +- 5 h` (every parameter moved at once). The order [`ViewEvidence`] follows.
pub fn stencil(params: &[f64], h: &[f64; 6]) -> Vec<Vec<f64>> {
    let mut points = vec![params.to_vec()];
    for i in 0..6 {
        for sign in [1.0, -1.0] {
            let mut p = params.to_vec();
            p[i] += sign * h[i];
            points.push(p);
        }
    }
    for sign in [1.0, -1.0] {
        points.push(
            params
                .iter()
                .zip(h)
                .map(|(p, h)| p + sign * 5.0 * h)
                .collect(),
        );
    }
    points
}

/// One view's evidence: its target, the pixels its cost uses, whether the target is a line
/// integral (a DRR-like image; `false` for a real radiograph, see the module documentation),
/// and its DRRs at the 15 poses of [`stencil`] (each the detector's size).
#[derive(Clone, Debug)]
pub struct ViewEvidence {
    /// The target image the cost compares with.
    pub target: Image2<f32>,
    /// The pixels the cost uses; `None`: all.
    pub used: Option<Mask>,
    /// Whether the target is a line integral (the linear-model tests apply).
    pub line_integral: bool,
    /// The view's DRRs at the stencil's poses, in its order.
    pub drrs: Vec<Vec<f32>>,
}

/// Everything the assessment judges, made by the registration at its finest level: one
/// record per view, the registration's cost at each stencil pose, the step `h`, and whether
/// the search ended at its bound.
#[derive(Clone, Debug)]
pub struct Evidence {
    /// One record per view.
    pub views: Vec<ViewEvidence>,
    /// The registration's cost (all views) at each of the 15 stencil poses.
    pub costs: Vec<f64>,
    /// The stencil's step `h` (mm, degrees).
    pub step: [f64; 6],
    /// Whether the search stopped at its bound (`search_bound`) rather than at a minimum.
    pub at_bound: bool,
    /// DRRs rendered to make the evidence (all views).
    pub drr_count: usize,
    /// Wall time spent making the evidence, seconds.
    pub render_s: f64,
}

/// The verdict and its reasons, as the tests raise them: a failure overrides everything, a
/// doubt overrides `ok`.
#[derive(Default)]
struct Findings {
    verdict: Verdict,
    reasons: Vec<String>,
}

impl Findings {
    fn flag(&mut self, verdict: Verdict, reason: String) {
        if verdict == Verdict::Failed || self.verdict == Verdict::Ok {
            self.verdict = verdict;
        }
        self.reasons.push(reason);
    }
}

impl Confidence {
    /// Raise the verdict with `reason`, as the tests raise it: a failure overrides everything,
    /// a doubt overrides `ok` (the tracker's own tests join the assessment's this way).
    pub(crate) fn flag(&mut self, verdict: Verdict, reason: String) {
        if verdict == Verdict::Failed || self.verdict == Verdict::Ok {
            self.verdict = verdict;
        }
        self.reasons.push(reason);
    }
}

/// The global search's ambiguity test: a rival answer `distance_mm` away (mean corner
/// displacement, further than the search's distinct distance) whose finest-level cost lies
/// within `margin` of the chosen one's, as the relative gap `gap = (c2 - c1) / (worst - c1)`,
/// makes an `ok` verdict `doubtful`, with the reason said (a near-symmetric anatomy, or views
/// that cannot tell the two apart). A `failed` verdict stays failed.
pub fn flag_ambiguity(confidence: &mut Confidence, gap: f64, distance_mm: f64, margin: f64) {
    if gap >= margin {
        return;
    }
    if confidence.verdict == Verdict::Ok {
        confidence.verdict = Verdict::Doubtful;
    }
    confidence.reasons.push(format!(
        "ambiguous: another pose {distance_mm:.0} mm away explains the images almost as well \
         (cost gap {:.2} % of the cost range, below {:.0} %); the anatomy may be nearly \
         symmetric or the views unable to tell the two apart: add or change a view, or narrow \
         the search region",
        100.0 * gap,
        100.0 * margin
    ));
}

/// The worst-constrained translation of a covariance: its unit direction (the largest
/// component positive, a sign that reads well) and its standard deviation, mm.
fn worst_translation(cov: &Matrix6<f64>) -> (Vector3<f64>, f64) {
    let translation: Matrix3<f64> = cov.fixed_view::<3, 3>(0, 0).into_owned();
    let e = SymmetricEigen::new(translation);
    let worst = e.eigenvalues.imax();
    let dir = e.eigenvectors.column(worst).into_owned();
    let dir = if dir[dir.iamax()] < 0.0 { -dir } else { dir };
    (dir, e.eigenvalues[worst].max(0.0).sqrt())
}

/// Assess a result from its [`Evidence`]: the one place that decides the verdict (see the
/// module documentation for each test).
pub fn assess(evidence: &Evidence, thresholds: &ConfidenceThresholds) -> Confidence {
    let started = std::time::Instant::now();
    let step = &evidence.step;
    let mut findings = Findings::default();
    let mut information = Matrix6::zeros();
    let mut views = Vec::new();
    for (k, view) in evidence.views.iter().enumerate() {
        let assessed = assess_view(k, view, step, thresholds);
        information += assessed.information;
        for (v, reason) in &assessed.flags {
            findings.flag(*v, reason.clone());
        }
        views.push(assessed);
    }
    let (depth, shape_flags) = cost_shape(&evidence.costs, step, thresholds);
    for (v, reason) in shape_flags {
        findings.flag(v, reason);
    }
    let cov = inverse_floored(&information);
    let sd: [f64; 6] = std::array::from_fn(|i| cov[(i, i)].max(0.0).sqrt());
    let (dir, worst_sd_mm) = worst_translation(&cov);
    if sd[..3].iter().any(|s| *s > thresholds.sd_mm)
        || sd[3..].iter().any(|s| *s > thresholds.sd_deg)
    {
        findings.flag(
            Verdict::Doubtful,
            format!(
                "poorly constrained: sd {:.2} mm along ({:.2}, {:.2}, {:.2}); rotations sd {:.2}, {:.2}, {:.2} degrees",
                worst_sd_mm, dir[0], dir[1], dir[2], sd[3], sd[4], sd[5]
            ),
        );
    }
    // One real radiograph fixes the depth along its beam by magnification alone, and the
    // imaging chain (scatter, blur, processing) biases that cue: 4-13 mm off in every one of
    // the realistic one-view runs (docs/confidence.md), far beyond the noise deviation above.
    if let [only] = &evidence.views[..] {
        if !only.line_integral {
            findings.flag(
                Verdict::Doubtful,
                format!(
                    "one real radiograph: the depth along ({:.2}, {:.2}, {:.2}) rests on \
                     magnification, which scatter, blur and processing bias by millimetres; \
                     add a second view",
                    dir[0], dir[1], dir[2]
                ),
            );
        }
    }
    if evidence.at_bound {
        findings.flag(
            Verdict::Failed,
            "the search stopped at its bound (search_bound, or the global search's region), \
             not at a minimum of the cost"
                .into(),
        );
    }
    Confidence {
        verdict: findings.verdict,
        reasons: findings.reasons,
        sd,
        worst_direction: [dir[0], dir[1], dir[2]],
        worst_sd_mm,
        residual_to_noise: views.iter().map(|v| v.residual_to_noise).collect(),
        view_step: views.iter().map(|v| v.step).collect(),
        view_step_sd: views.iter().map(|v| v.step_sd).collect(),
        residual_depth: views.iter().map(|v| v.residual_depth).collect(),
        depth,
        drr_count: evidence.drr_count,
        wall_s: evidence.render_s + started.elapsed().as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn immerkaers_estimate_finds_white_noise_on_a_smooth_image() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (w, h) = (120, 100);
        let sigma = 0.3;
        let normal = rand_distr::Normal::new(0.0, sigma).unwrap();
        let data = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f64, (i / w) as f64);
                let smooth = 5.0 + (u * 0.05).sin() + 0.01 * v;
                (smooth + rand::Rng::sample(&mut rng, normal)) as f32
            })
            .collect();
        let img = Image2::new(w, h, data).unwrap();
        let est = noise_variance(&img, &|_| true);
        assert!((est / (sigma * sigma) - 1.0).abs() < 0.05, "{est}");
        // No usable neighbourhood: zero.
        assert_eq!(noise_variance(&img, &|_| false), 0.0);
    }

    #[test]
    fn a_floored_inverse_inverts_and_keeps_null_directions_finite() {
        let m = Matrix6::from_diagonal(&Vector6::new(4.0, 2.0, 1.0, 8.0, 0.5, 0.0));
        let inv = inverse_floored(&m);
        assert!((inv[(0, 0)] - 0.25).abs() < 1e-12 && (inv[(4, 4)] - 2.0).abs() < 1e-12);
        assert!(inv[(5, 5)].is_finite() && inv[(5, 5)] > 1e9);
    }
}
