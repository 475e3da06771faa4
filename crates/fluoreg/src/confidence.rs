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
//! A view given as a real radiograph (`IntensityModel::Raw` or `Processed`, `linear` false)
//! is first mapped onto the DRR's values by histogram matching (the monotone map between
//! them), so that the covariance is in the DRR's units; its residual and agreement tests are
//! not applied: a real radiograph differs from any DRR by more than noise (scatter, beam
//! hardening, blur, unsharp masking, the tone curve: 10-33 x the noise at the true pose in the
//! realistic phantom study, docs/experiments/realistic-phantom-*), so those two tests would
//! measure the mismatch, not the pose; the residual depth test stands in for them.

use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3, Vector6};

use crate::metric::Mask;
use crate::register::RegistrationObjective;
use crate::render::Renderer;
use crate::volume::Image2;

crate::closed_choice! {
    /// How far a registration result can be trusted (a closed choice).
    #[derive(Default)]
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

/// Assess view `k` from its DRRs at the 15 poses of [`stencil`]; `model_holds` is false for a
/// real radiograph (histogram-matched first; residual and agreement tests not applied).
fn assess_view(
    k: usize,
    target: &Image2<f32>,
    model_holds: bool,
    used: Option<&Mask>,
    drrs: &[Vec<f32>],
    step: &[f64; 6],
    thresholds: &ConfidenceThresholds,
) -> ViewAssessment {
    let idx: Vec<usize> = match used {
        Some(m) => (0..m.data.len()).filter(|&i| m.data[i]).collect(),
        None => (0..target.data.len()).collect(),
    };
    // A real radiograph is first mapped onto the DRR's values by matching their histograms,
    // so that the fit's linear model holds as well as it can; its pixels' rank order is the
    // same for every DRR it is matched to.
    let order = (!model_holds).then(|| rank_order(target, &idx));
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
        if !model_holds && depth < thresholds.residual_depth_doubtful {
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
    if model_holds && fit.residual_to_noise > thresholds.residual_failed {
        out.flags.push((Verdict::Failed, residual));
    } else if model_holds && fit.residual_to_noise > thresholds.residual_doubtful {
        out.flags.push((Verdict::Doubtful, residual));
    }
    let resolved = step_len[0]
        > thresholds.disagreement_min_step * step[0].max(step[1]).max(step[2])
        || step_len[1] > thresholds.disagreement_min_step * step[3].max(step[4]).max(step[5]);
    if model_holds && chi > thresholds.disagreement_sd && resolved {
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
/// `p +- 5 h` (every parameter moved at once).
fn stencil(params: &[f64], h: &[f64; 6]) -> Vec<Vec<f64>> {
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

/// Assess a result `params` at the finest level's `objective`, whose views' targets are
/// `targets` and whose used pixels are `used` (`None`: all); `linear[k]` says whether view
/// `k` is DRR-like (given as line integrals) or a real radiograph (see the module
/// documentation). `step` is `h` (mm, degrees).
pub fn assess<R: Renderer>(
    objective: &RegistrationObjective<R>,
    targets: &[Image2<f32>],
    linear: &[bool],
    used: &[Option<Mask>],
    params: &[f64],
    step: &[f64; 6],
    thresholds: &ConfidenceThresholds,
) -> Confidence {
    let started = std::time::Instant::now();
    let drrs_before = objective.drr_count();
    let points = stencil(params, step);
    let (drrs, view_costs) = objective.view_drrs_and_costs(&points);
    let costs = objective.combine(&view_costs);
    let mut reasons = Vec::new();
    let mut verdict = Verdict::Ok;
    let mut flag = |v: Verdict, reason: String, reasons: &mut Vec<String>| {
        if v == Verdict::Failed || verdict == Verdict::Ok {
            verdict = v;
        }
        reasons.push(reason);
    };
    let mut information = Matrix6::zeros();
    let mut views = Vec::new();
    for (k, target) in targets.iter().enumerate() {
        let model_holds = linear.get(k).copied().unwrap_or(true);
        let view = assess_view(
            k,
            target,
            model_holds,
            used[k].as_ref(),
            &drrs[k],
            step,
            thresholds,
        );
        information += view.information;
        for (v, reason) in &view.flags {
            flag(*v, reason.clone(), &mut reasons);
        }
        views.push(view);
    }
    let (depth, shape_flags) = cost_shape(&costs, step, thresholds);
    for (v, reason) in shape_flags {
        flag(v, reason, &mut reasons);
    }
    let cov = inverse_floored(&information);
    let sd: [f64; 6] = std::array::from_fn(|i| cov[(i, i)].max(0.0).sqrt());
    let translation: Matrix3<f64> = cov.fixed_view::<3, 3>(0, 0).into_owned();
    let e = SymmetricEigen::new(translation);
    let worst = e.eigenvalues.imax();
    let dir = e.eigenvectors.column(worst).into_owned();
    // A sign that reads well: the largest component positive.
    let dir = if dir[dir.iamax()] < 0.0 { -dir } else { dir };
    let worst_sd_mm = e.eigenvalues[worst].max(0.0).sqrt();
    if sd[..3].iter().any(|s| *s > thresholds.sd_mm)
        || sd[3..].iter().any(|s| *s > thresholds.sd_deg)
    {
        flag(
            Verdict::Doubtful,
            format!(
                "poorly constrained: sd {:.2} mm along ({:.2}, {:.2}, {:.2}); rotations sd {:.2}, {:.2}, {:.2} degrees",
                worst_sd_mm, dir[0], dir[1], dir[2], sd[3], sd[4], sd[5]
            ),
            &mut reasons,
        );
    }
    // One real radiograph fixes the depth along its beam by magnification alone, and the
    // imaging chain (scatter, blur, processing) biases that cue: 4-13 mm off in every one of
    // the realistic one-view runs (docs/confidence.md), far beyond the noise deviation above.
    if targets.len() == 1 && !linear.first().copied().unwrap_or(true) {
        flag(
            Verdict::Doubtful,
            format!(
                "one real radiograph: the depth along ({:.2}, {:.2}, {:.2}) rests on \
                 magnification, which scatter, blur and processing bias by millimetres; add a \
                 second view",
                dir[0], dir[1], dir[2]
            ),
            &mut reasons,
        );
    }
    Confidence {
        verdict,
        reasons,
        sd,
        worst_direction: [dir[0], dir[1], dir[2]],
        worst_sd_mm,
        residual_to_noise: views.iter().map(|v| v.residual_to_noise).collect(),
        view_step: views.iter().map(|v| v.step).collect(),
        view_step_sd: views.iter().map(|v| v.step_sd).collect(),
        residual_depth: views.iter().map(|v| v.residual_depth).collect(),
        depth,
        drr_count: objective.drr_count() - drrs_before,
        wall_s: started.elapsed().as_secs_f64(),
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

#[cfg(test)]
mod assessment_tests {
    use super::*;
    use crate::eval::protocol::TwoViewSetup;
    use crate::geometry::Pose;
    use crate::render::{DrrValue, RayMarcher};
    use crate::View;
    use rand::SeedableRng;

    /// The 64^3 phantom of 3 mm voxels, AP and lateral 64^2 targets with 20 % noise at `truth`.
    fn setup(truth: [f64; 6]) -> (TwoViewSetup, Vec<View>, Pose) {
        let setup = TwoViewSetup::new(64, 3.0, 64, 4.0).unwrap();
        let truth = Pose::new(truth, setup.volume.grid.centre_in_ct());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let views = setup.views_at(&truth, 0.2, &mut rng);
        (setup, views, truth)
    }

    fn assess_at(setup: &TwoViewSetup, views: &[View], params: [f64; 6]) -> Confidence {
        let metric = crate::RegistrationOptions::default().metric.build();
        let objective = RegistrationObjective::new(
            RayMarcher::new(&setup.volume, None).unwrap(),
            views,
            metric.as_ref(),
            setup.volume.grid.centre_in_ct(),
            DrrValue::LineIntegral,
        )
        .unwrap();
        let targets: Vec<Image2<f32>> = views.iter().map(|v| v.image.clone()).collect();
        let used: Vec<Option<Mask>> = views.iter().map(|v| v.mask.clone()).collect();
        let linear: Vec<bool> = views
            .iter()
            .map(|v| v.intensity == crate::register::IntensityModel::LineIntegral)
            .collect();
        assess(
            &objective,
            &targets,
            &linear,
            &used,
            &params,
            &[1.0, 1.0, 1.0, 0.6, 0.6, 0.6],
            &ConfidenceThresholds::default(),
        )
    }

    #[test]
    fn processed_radiographs_are_judged_without_the_linear_model_tests() {
        let truth = [3.0, -2.0, 4.0, 2.0, -1.0, 1.5];
        let setup = TwoViewSetup::new(64, 3.0, 64, 4.0)
            .unwrap()
            .realistic(0.02, &crate::simulate::XraySettings::default())
            .unwrap();
        let pose = Pose::new(truth, setup.volume.grid.centre_in_ct());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let views: Vec<View> = setup
            .views_at(&pose, 0.0, &mut rng)
            .iter()
            .map(View::as_registration_target)
            .collect();
        let at_truth = assess_at(&setup, &views, truth);
        assert_eq!(at_truth.verdict, Verdict::Ok, "{:?}", at_truth.reasons);
        // The residual is far above the noise (the processing), and would fail the view as a
        // line integral.
        assert!(at_truth.residual_to_noise.iter().all(|r| r.unwrap() > 4.0));
        let as_drr: Vec<View> = views
            .iter()
            .map(|v| {
                v.clone()
                    .with_intensity(crate::register::IntensityModel::LineIntegral)
            })
            .collect();
        assert_eq!(assess_at(&setup, &as_drr, truth).verdict, Verdict::Failed);
        // A pose 6 mm off is still caught (not at a minimum).
        let mut off = truth;
        off[0] += 6.0;
        let wrong = assess_at(&setup, &views, off);
        assert_ne!(wrong.verdict, Verdict::Ok, "{:?}", wrong.reasons);
        // The residual depth: at the truth the DRR explains the radiograph far better than
        // poses 5 mm / 3 degrees away; at a pose far off, hardly better, which is flagged.
        assert!(
            at_truth.residual_depth.iter().all(|d| d.unwrap() > 0.3),
            "{:?}",
            at_truth.residual_depth
        );
        let mut far = truth;
        far[0] += 40.0;
        far[2] -= 30.0;
        // One real radiograph alone: its depth is not trusted, even at the truth.
        let alone = assess_at(&setup, &views[..1], truth);
        assert_eq!(alone.verdict, Verdict::Doubtful, "{:?}", alone.reasons);
        assert!(alone
            .reasons
            .iter()
            .any(|r| r.starts_with("one real radiograph")));
        let lost = assess_at(&setup, &views, far);
        assert!(
            lost.reasons
                .iter()
                .any(|r| r.contains("better than at poses")),
            "{:?} {:?}",
            lost.residual_depth,
            lost.reasons
        );
    }

    #[test]
    fn the_true_pose_is_trusted_and_a_wrong_one_is_flagged() {
        let truth = [3.0, -2.0, 4.0, 2.0, -1.0, 1.5];
        let (setup, views, _) = setup(truth);
        let at_truth = assess_at(&setup, &views, truth);
        assert_eq!(at_truth.verdict, Verdict::Ok, "{:?}", at_truth.reasons);
        // The residual is the noise: near 1 in both views.
        assert!(
            at_truth
                .residual_to_noise
                .iter()
                .all(|r| r.is_some_and(|r| (0.7..1.3).contains(&r))),
            "{at_truth:?}"
        );
        assert!(at_truth.sd.iter().all(|s| *s < 0.5), "{:?}", at_truth.sd);
        assert_eq!(at_truth.drr_count, 15 * 2);
        let mut wrong = truth;
        wrong[0] += 12.0;
        wrong[4] += 6.0;
        let off = assess_at(&setup, &views, wrong);
        assert_ne!(off.verdict, Verdict::Ok, "{off:?}");
    }

    #[test]
    fn noise_free_targets_do_not_make_a_converged_result_doubtful() {
        // Without noise the standard deviations are tiny, so a result one stop tolerance off
        // the truth (what a converged registration returns) is many of them away; the
        // agreement test must not call that a disagreement, while a clearly wrong pose is
        // still flagged.
        let truth = [3.0, -2.0, 4.0, 2.0, -1.0, 1.5];
        let setup = TwoViewSetup::new(64, 3.0, 64, 4.0).unwrap();
        let pose = Pose::new(truth, setup.volume.grid.centre_in_ct());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let views = setup.views_at(&pose, 0.0, &mut rng);
        let mut near = truth;
        near[0] += 0.1;
        near[4] += 0.06;
        let c = assess_at(&setup, &views, near);
        let chi = c
            .view_step_sd
            .iter()
            .flatten()
            .fold(0.0f64, |a, &b| a.max(b));
        assert!(
            chi > ConfidenceThresholds::default().disagreement_sd,
            "{c:?}"
        );
        assert_eq!(c.verdict, Verdict::Ok, "{:?}", c.reasons);
        let mut wrong = truth;
        wrong[0] += 4.0;
        wrong[4] += 2.0;
        assert_ne!(assess_at(&setup, &views, wrong).verdict, Verdict::Ok);
    }

    #[test]
    fn a_view_the_ct_misses_is_a_failure_and_the_record_reads_back() {
        let truth = [0.0; 6];
        let (setup, views, _) = setup(truth);
        let mut away = truth;
        away[0] = 900.0;
        let c = assess_at(&setup, &views, away);
        assert_eq!(c.verdict, Verdict::Failed, "{c:?}");
        assert!(c.residual_to_noise.iter().any(Option::is_none));
        assert!(
            c.reasons.iter().any(|r| r.contains("blank")),
            "{:?}",
            c.reasons
        );
        let json = serde_json::to_string(&c).unwrap();
        let back: Confidence = serde_json::from_str(&json).unwrap();
        assert_eq!(back.verdict, c.verdict);
        assert_eq!(back.residual_to_noise, c.residual_to_noise);
    }

    #[test]
    fn one_view_leaves_the_depth_along_its_beam_worst_constrained() {
        let truth = [0.0; 6];
        let (setup, views, _) = setup(truth);
        // The AP view alone: its beam runs along the world y axis.
        let c = assess_at(&setup, &views[..1], truth);
        let along_y = c.worst_direction[1].abs();
        assert!(along_y > 0.95, "{c:?}");
        assert!(c.worst_sd_mm > 5.0 * c.sd[0].max(c.sd[2]), "{c:?}");
        assert!(c.sd[1] > 3.0 * c.sd[0], "{:?}", c.sd);
    }
}
