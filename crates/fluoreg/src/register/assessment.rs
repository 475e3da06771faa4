//! The registration's side of the confidence assessment: render the 15 poses of
//! [`crate::confidence::stencil`] about the result at the finest level and hand the images to
//! [`crate::confidence::assess`], which judges them.

use std::time::Instant;

use super::RegistrationObjective;
use crate::confidence::{stencil, Evidence, ViewEvidence};
use crate::metric::Mask;
use crate::render::Renderer;
use crate::volume::Image2;

/// What the assessment needs of one view besides its DRRs: the target the objective scores,
/// the pixels it uses, and whether the view was given as line integrals (a raw view is
/// converted to line integrals for the cost, yet stays a real radiograph here).
pub(crate) struct AssessedView<'a> {
    pub target: &'a Image2<f32>,
    pub used: Option<&'a Mask>,
    pub line_integral: bool,
}

/// The evidence about `params` at the finest level's `objective`, one [`AssessedView`] per
/// objective view, with the stencil's step `step` (mm, degrees). `at_bound` is left false:
/// the registration sets it once the search is over.
pub(crate) fn render_evidence<R: Renderer>(
    objective: &RegistrationObjective<R>,
    views: &[AssessedView<'_>],
    params: &[f64],
    step: [f64; 6],
) -> Evidence {
    let started = Instant::now();
    let drrs_before = objective.drr_count();
    let points = stencil(params, &step);
    let (drrs, view_costs) = objective.view_drrs_and_costs(&points);
    let costs = objective.combine(&view_costs);
    let views = views
        .iter()
        .zip(drrs)
        .map(|(view, drrs)| ViewEvidence {
            target: view.target.clone(),
            used: view.used.cloned(),
            line_integral: view.line_integral,
            drrs,
        })
        .collect();
    Evidence {
        views,
        costs,
        step,
        at_bound: false,
        drr_count: objective.drr_count() - drrs_before,
        render_s: started.elapsed().as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::confidence::{assess, Confidence, ConfidenceThresholds, Verdict};
    use crate::eval::setup::TwoViewSetup;
    use crate::geometry::Pose;
    use crate::register::IntensityModel;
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
        let assessed: Vec<AssessedView> = views
            .iter()
            .map(|v| AssessedView {
                target: &v.image,
                used: v.mask.as_ref(),
                line_integral: v.intensity == IntensityModel::LineIntegral,
            })
            .collect();
        let step = [1.0, 1.0, 1.0, 0.6, 0.6, 0.6];
        let evidence = render_evidence(&objective, &assessed, &params, step);
        assess(&evidence, &ConfidenceThresholds::default())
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
