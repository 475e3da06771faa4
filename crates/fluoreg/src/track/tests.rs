use rand::SeedableRng;

use super::*;
use crate::eval::setup::TwoViewSetup;
use crate::eval::{default_target_points, score};

/// The 64^3 phantom of 3 mm, AP and lateral views of 96 x 96 px of 3 mm.
fn setup() -> TwoViewSetup {
    TwoViewSetup::new(64, 3.0, 96, 3.0).unwrap()
}

fn options() -> TrackOptions {
    TrackOptions {
        registration: RegistrationOptions::default().with_levels(2),
        ..TrackOptions::default()
    }
}

/// The truth and the targets (DRRs with `noise` of their range) at `time_s` for a CT at
/// `base` moved by `motion`.
fn frame(
    setup: &TwoViewSetup,
    base: &Pose,
    motion: &SequenceMotion,
    time_s: f64,
    noise: f64,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> (Pose, Vec<Image2<f32>>) {
    let shift = motion.translation_mm(time_s);
    let truth = base.offset(&[shift[0], shift[1], shift[2], 0.0, 0.0, 0.0]);
    let images = setup
        .views_at(&truth, noise, rng)
        .into_iter()
        .map(|v| v.image)
        .collect();
    (truth, images)
}

fn tre(setup: &TwoViewSetup, truth: &Pose, found: &Pose) -> f64 {
    let points = default_target_points(&setup.volume.grid);
    score(truth, found, setup.cameras.iter().map(|c| &c.1), &points).tre_mm
}

/// A tracker started on the frame at time 0 from a start 3 mm off.
fn started(
    setup: &TwoViewSetup,
    base: &Pose,
    motion: &SequenceMotion,
    noise: f64,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Tracker {
    let (truth, images) = frame(setup, base, motion, 0.0, noise, rng);
    let views = setup.views_at(&truth, noise, rng);
    let mut tracker = Tracker::new(setup.volume.clone(), &views, options()).unwrap();
    let start = Start::Pose(truth.offset(&[3.0, -2.0, 1.0, 1.0, 0.0, -1.0]));
    let first = tracker.start(&images, 0.0, &start, &mut |_| {}).unwrap();
    assert_eq!(first.status, FrameStatus::Registered);
    assert!(tre(setup, &truth, &first.pose) < 1.0);
    tracker
}

#[test]
fn a_slow_breathing_motion_is_followed_within_the_targets_accuracy() {
    let setup = setup();
    let base = Pose::new(
        [2.0, -1.0, 3.0, 2.0, -1.0, 1.0],
        setup.volume.grid.centre_in_ct(),
    );
    let motion = SequenceMotion {
        breathing: Some(BreathingMotion {
            peak_to_peak_mm: 10.0,
            period_s: 3.0,
            irregularity: 0.2,
            direction: [0.0, 0.0, 1.0],
        }),
        drift_mm_per_s: [1.5, 0.0, 0.0],
        seed: 3,
        ..SequenceMotion::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut tracker = started(&setup, &base, &motion, 0.02, &mut rng);
    let fps = 15.0;
    let mut errors = Vec::new();
    for k in 1..30 {
        let t = f64::from(k) / fps;
        let (truth, images) = frame(&setup, &base, &motion, t, 0.02, &mut rng);
        let found = tracker.update(&images, t).unwrap();
        assert_eq!(found.status, FrameStatus::Tracked, "frame {k}");
        assert_eq!(found.frame, k as usize);
        assert!(
            found.drrs_per_view <= options().max_iterations + 1 + 15,
            "{}",
            found.drrs_per_view
        );
        let error = tre(&setup, &truth, &found.pose);
        assert!(
            error < 1.0 && found.confidence.verdict != Verdict::Failed,
            "frame {k}: {error} mm, {:?}",
            found.confidence.reasons
        );
        errors.push(error);
    }
    errors.sort_by(f64::total_cmp);
    assert!(errors[errors.len() / 2] < 0.5, "{errors:?}");
}

#[test]
fn a_frame_identical_to_the_previous_one_returns_its_pose_at_the_stated_cost() {
    let setup = setup();
    let base = Pose::new([0.0; 6], setup.volume.grid.centre_in_ct());
    let motion = SequenceMotion {
        drift_mm_per_s: [0.0, 0.0, 6.0],
        ..SequenceMotion::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut tracker = started(&setup, &base, &motion, 0.0, &mut rng);
    let (_, images) = frame(&setup, &base, &motion, 0.1, 0.0, &mut rng);
    let moved = tracker.update(&images, 0.1).unwrap();
    // The same images again: the prediction (constant velocity) moves on, the search comes
    // back to the previous pose.
    let again = tracker.update(&images, 0.2).unwrap();
    let apart = tre(&setup, &moved.pose, &again.pose);
    assert!(apart < 0.1, "{apart} mm");
    assert!(tre(&setup, &moved.pose, &again.predicted) > 0.5);
    // The cost stated: the prediction's DRR, one per trial step, the assessment's 15.
    assert!(again.iterations >= 1);
    assert!(
        (16..=again.iterations + 16).contains(&again.drrs_per_view),
        "{again:?}"
    );
}

#[test]
fn a_jump_beyond_the_local_search_is_reported_lost_then_reacquired() {
    let setup = setup();
    let base = Pose::new([0.0; 6], setup.volume.grid.centre_in_ct());
    let motion = SequenceMotion {
        jumps: vec![(0.25, [20.0, 0.0, 0.0])],
        ..SequenceMotion::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let mut tracker = started(&setup, &base, &motion, 0.02, &mut rng);
    let mut statuses = Vec::new();
    let mut last = None;
    for k in 1..8 {
        let t = f64::from(k) * 0.1;
        let (truth, images) = frame(&setup, &base, &motion, t, 0.02, &mut rng);
        let found = tracker.update(&images, t).unwrap();
        statuses.push((found.status, found.confidence.verdict));
        if t > 0.25 {
            assert_ne!(
                (found.status, found.confidence.verdict),
                (FrameStatus::Tracked, Verdict::Ok),
                "frame {k} tracked ok across the jump? {} mm",
                tre(&setup, &truth, &found.pose)
            );
            assert!(
                found.lost || found.status == FrameStatus::Reacquired,
                "{statuses:?}"
            );
            last = Some((truth, found));
            break;
        }
    }
    let (_, lost) = last.expect("the jump's frame");
    assert!(
        lost.lost && lost.confidence.verdict == Verdict::Failed,
        "{:?}",
        lost.confidence.reasons
    );
    assert!(tracker.is_lost());
    let t = 0.5;
    let (truth, images) = frame(&setup, &base, &motion, t, 0.02, &mut rng);
    let back = tracker.update(&images, t).unwrap();
    assert_eq!(back.status, FrameStatus::Reacquired);
    assert!(
        tre(&setup, &truth, &back.pose) < 1.0,
        "{}",
        tre(&setup, &truth, &back.pose)
    );
    assert!(!tracker.is_lost());
    // And tracking goes on from there.
    let (truth, images) = frame(&setup, &base, &motion, 0.6, 0.02, &mut rng);
    let next = tracker.update(&images, 0.6).unwrap();
    assert_eq!(next.status, FrameStatus::Tracked);
    assert!(tre(&setup, &truth, &next.pose) < 1.0);
}

#[test]
fn frames_that_do_not_fit_the_views_are_refused_and_update_needs_a_start() {
    let setup = setup();
    let base = Pose::new([0.0; 6], setup.volume.grid.centre_in_ct());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let views = setup.views_at(&base, 0.0, &mut rng);
    let mut tracker = Tracker::new(setup.volume.clone(), &views, options()).unwrap();
    let images: Vec<Image2<f32>> = views.iter().map(|v| v.image.clone()).collect();
    assert!(tracker.update(&images, 0.0).is_err());
    assert!(tracker
        .start(&images[..1], 0.0, &Start::Pose(base), &mut |_| {})
        .is_err());
    let small = vec![Image2::filled(10, 10, 1.0f32); 2];
    let err = tracker
        .start(&small, 0.0, &Start::Pose(base), &mut |_| {})
        .unwrap_err();
    assert!(err.to_string().contains("96 x 96"), "{err}");
}

#[test]
fn realistic_radiographs_are_followed_by_the_dense_local_measure() {
    // The 128^3 phantom of 1.5 mm, 128 px views of 3 mm: fine enough for a registration
    // within 1 mm of realistic radiographs.
    let setup = TwoViewSetup::new(128, 1.5, 128, 3.0)
        .unwrap()
        .realistic(0.02, &crate::simulate::XraySettings::default())
        .unwrap();
    let base = Pose::new(
        [1.0, 2.0, -1.0, 1.0, 0.0, -1.0],
        setup.volume.grid.centre_in_ct(),
    );
    let motion = SequenceMotion {
        drift_mm_per_s: [2.0, 0.0, 4.0],
        ..SequenceMotion::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let (truth, views) = {
        let t = base;
        (t, setup.views_at(&t, 0.0, &mut rng))
    };
    let mut tracker = Tracker::new(setup.volume.clone(), &views, options()).unwrap();
    let images: Vec<Image2<f32>> = views.iter().map(|v| v.image.clone()).collect();
    let start = Start::Pose(truth.offset(&[2.0, -2.0, 1.0, 0.0, 1.0, 0.0]));
    tracker.start(&images, 0.0, &start, &mut |_| {}).unwrap();
    let mut errors = Vec::new();
    for k in 1..12 {
        let t = f64::from(k) / 10.0;
        let s = motion.translation_mm(t);
        let truth = base.offset(&[s[0], s[1], s[2], 0.0, 0.0, 0.0]);
        let images: Vec<Image2<f32>> = setup
            .views_at(&truth, 0.0, &mut rng)
            .into_iter()
            .map(|v| v.image)
            .collect();
        let found = tracker.update(&images, t).unwrap();
        assert_eq!(found.status, FrameStatus::Tracked);
        errors.push(tre(&setup, &truth, &found.pose));
    }
    errors.sort_by(f64::total_cmp);
    // The realistic target: median within 1 mm, none lost on a slow drift.
    assert!(errors[errors.len() / 2] < 1.0, "{errors:?}");
    assert!(errors.iter().all(|e| *e < 2.0), "{errors:?}");
}
