//! `fluoreg experiment tracking`: seeded sequences of the experiment's setup (the phantom or
//! `--volume`, AP + lateral, DRR or realistic targets) under irregular breathing, a drift and
//! optionally a jump, each followed by `fluoreg::Tracker` once per optimiser (the optimiser
//! registers the first frame and re-acquires lost ones; the frames between are the tracker's
//! own search): error per frame, latency as if fed at the frame rate, losses and recoveries.
//!
//! Sequence `k` draws from stream `k` of ChaCha8(`--seed`): its base pose (within 5 mm and 3
//! degrees of the identity), its breathing (10-20 mm peak to peak along the superior axis,
//! period 3-5 s, irregularity 0.25), its drift (1-2 mm/s in a random direction), its start
//! (within 5 mm and 3 degrees of the truth) and its targets' noise. Latency is computed from
//! each frame's measured processing time as if the frames were fed at `--fps` (frame `k` due
//! `(k - 1) / fps` after the first frame's registration; a frame waits for the one before):
//! the same rule as `fluoreg track --realtime`, without its waits. Runs are not resumed or
//! sharded; every output is written when all runs are done.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use fluoreg::eval::setup::TwoViewSetup;
use fluoreg::eval::{default_target_points, random_offset, score};
use fluoreg::{
    BreathingMotion, FrameStatus, Image2, OptimizerChoice, Pose, SequenceMotion, Start,
    TrackOptions, Tracker, Verdict, View,
};
use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::{check_args, ExperimentArgs};
use crate::method::usage;
use crate::plot::{save_plot, Plot, Series};

/// Arguments of `fluoreg experiment tracking`.
#[derive(Args, Debug)]
pub struct TrackingArgs {
    /// The experiment's settings (--runs is the number of sequences).
    #[command(flatten)]
    pub common: ExperimentArgs,
    /// Frames per sequence.
    #[arg(long, default_value_t = 45)]
    pub frames: usize,
    /// Frames per second.
    #[arg(long, default_value_t = 15.0)]
    pub fps: f64,
    /// A sudden shift of every sequence, mm, along the world's x at --jump-at-s (0: none).
    #[arg(long, default_value_t = 0.0)]
    pub jump_mm: f64,
    /// When the jump happens, s.
    #[arg(long, default_value_t = 1.5)]
    pub jump_at_s: f64,
}

/// One tracked frame of one sequence and optimiser (frames.jsonl).
#[derive(Serialize)]
struct FrameLine {
    run: usize,
    optimizer: OptimizerChoice,
    frame: usize,
    time_s: f64,
    status: FrameStatus,
    lost: bool,
    verdict: Verdict,
    tre_mm: f64,
    prediction_tre_mm: f64,
    wall_ms: f64,
    latency_ms: f64,
    drrs_per_view: usize,
}

/// A seeded sequence: the truth and the targets of every frame.
struct Sequence {
    truths: Vec<Pose>,
    frames: Vec<Vec<View>>,
    start: Pose,
}

fn sequence(args: &TrackingArgs, setup: &TwoViewSetup, k: usize) -> Sequence {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.common.seed);
    rng.set_stream(k as u64);
    let centre = setup.volume.grid.centre_in_ct();
    let base = Pose::new(random_offset(&mut rng, 5.0, 3.0), centre);
    let angle: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
    let speed: f64 = rng.gen_range(1.0..2.0);
    let motion = SequenceMotion {
        breathing: Some(BreathingMotion {
            peak_to_peak_mm: rng.gen_range(10.0..20.0),
            period_s: rng.gen_range(3.0..5.0),
            irregularity: 0.25,
            direction: [0.0, 0.0, 1.0],
        }),
        drift_mm_per_s: [speed * angle.cos(), speed * angle.sin(), 0.0],
        jumps: if args.jump_mm != 0.0 {
            vec![(args.jump_at_s, [args.jump_mm, 0.0, 0.0])]
        } else {
            Vec::new()
        },
        seed: rng.gen(),
    };
    let start = base.offset(&random_offset(&mut rng, 5.0, 3.0));
    let (mut truths, mut frames) = (Vec::new(), Vec::new());
    for f in 0..args.frames {
        let s = motion.translation_mm(f as f64 / args.fps);
        let truth = base.offset(&[s[0], s[1], s[2], 0.0, 0.0, 0.0]);
        frames.push(setup.views_at(&truth, args.common.noise, &mut rng));
        truths.push(truth);
    }
    Sequence {
        truths,
        frames,
        start,
    }
}

/// Track one sequence with one optimiser: a line per frame.
fn track(
    args: &TrackingArgs,
    setup: &TwoViewSetup,
    seq: &Sequence,
    run: usize,
    optimizer: OptimizerChoice,
) -> Result<Vec<FrameLine>> {
    let options = TrackOptions {
        registration: args.common.method.options()?.with_optimizer(optimizer),
        ..TrackOptions::default()
    };
    let mut tracker = Tracker::new(setup.volume.clone(), &seq.frames[0], options)?;
    let cameras: Vec<&fluoreg::Camera> = setup.cameras.iter().map(|c| &c.1).collect();
    let points = default_target_points(&setup.volume.grid);
    let tre = |t: &Pose, p: &Pose| score(t, p, cameras.iter().copied(), &points).tre_mm;
    let images =
        |f: usize| -> Vec<Image2<f32>> { seq.frames[f].iter().map(|v| v.image.clone()).collect() };
    let interval = 1.0 / args.fps;
    // The queue: when the tracker is free again, seconds after the first frame's end.
    let mut free = 0.0f64;
    let mut lines = Vec::with_capacity(args.frames);
    for f in 0..args.frames {
        let time_s = f as f64 * interval;
        let frame = if f == 0 {
            tracker.start(&images(0), time_s, &Start::Pose(seq.start), &mut |_| {})?
        } else {
            tracker.update(&images(f), time_s)?
        };
        let latency_ms = if f == 0 {
            frame.wall_ms
        } else {
            let due = (f - 1) as f64 * interval;
            free = free.max(due) + frame.wall_ms / 1e3;
            1e3 * (free - due)
        };
        lines.push(FrameLine {
            run,
            optimizer,
            frame: f,
            time_s,
            status: frame.status,
            lost: frame.lost,
            verdict: frame.confidence.verdict,
            tre_mm: tre(&seq.truths[f], &frame.pose),
            prediction_tre_mm: tre(&seq.truths[f], &frame.predicted),
            wall_ms: frame.wall_ms,
            latency_ms,
            drrs_per_view: frame.drrs_per_view,
        });
    }
    Ok(lines)
}

/// Run `fluoreg experiment tracking`.
pub fn run(args: &TrackingArgs) -> Result<()> {
    check_args(&args.common)?;
    if args.frames < 2 || args.frames > 100_000 {
        return Err(usage(format!(
            "--frames: expected 2 to 100000, got {}",
            args.frames
        )));
    }
    if !(args.fps.is_finite() && args.fps > 0.0 && args.fps <= 1000.0) {
        return Err(usage(format!(
            "--fps: expected (0, 1000] frames per second, got {}",
            args.fps
        )));
    }
    if !(args.jump_mm.is_finite() && args.jump_at_s.is_finite()) {
        return Err(usage("--jump-mm and --jump-at-s: expected finite numbers"));
    }
    let out = args
        .common
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("fluoreg-experiment-tracking"));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output folder {}", out.display()))?;
    let setup = super::runner::build_setup(&args.common)?;
    let bar = indicatif::ProgressBar::new((args.common.runs * args.common.optimizers.len()) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("tracking {pos}/{len} sequences {wide_bar} {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut lines = Vec::new();
    for run in 0..args.common.runs {
        let seq = sequence(args, &setup, run);
        for &optimizer in &args.common.optimizers {
            lines.extend(track(args, &setup, &seq, run, optimizer)?);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    write_outputs(&out, args, &lines)
}

/// frames.jsonl, summary.md (printed too) and the error plot.
fn write_outputs(out: &Path, args: &TrackingArgs, lines: &[FrameLine]) -> Result<()> {
    let mut text = String::new();
    for line in lines {
        text.push_str(&serde_json::to_string(line)?);
        text.push('\n');
    }
    fluoreg_io::atomic_write(&out.join("frames.jsonl"), |w| w.write_all(text.as_bytes()))?;
    let summary = summary_table(args, lines);
    fluoreg_io::atomic_write(&out.join("summary.md"), |w| w.write_all(summary.as_bytes()))?;
    say!("{summary}");
    let series = args
        .common
        .optimizers
        .iter()
        .flat_map(|&o| {
            (0..args.common.runs.min(3)).map(move |run| Series {
                name: format!("{o} run {run}"),
                points: lines
                    .iter()
                    .filter(|l| l.optimizer == o && l.run == run)
                    .map(|l| (l.time_s, l.tre_mm))
                    .collect(),
            })
        })
        .collect();
    save_plot(
        &out.join("tracking_error"),
        &Plot::Lines {
            title: "mTRE per frame".into(),
            x_label: "time (s)".into(),
            y_label: "mTRE (mm)".into(),
            series,
            truth: Vec::new(),
            marks: (
                lines.iter().filter(|l| l.lost).map(|l| l.time_s).collect(),
                "lost frame".into(),
            ),
        },
    )?;
    tell!("wrote {}", out.display());
    Ok(())
}

/// The `q`-quantile (nearest rank).
fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// One row per optimiser: latency over tracked frames, mTRE over every frame, the prediction
/// alone, losses, re-acquisitions and how many lost frames were back within 1 mm in 5 frames.
fn summary_table(args: &TrackingArgs, lines: &[FrameLine]) -> String {
    let mut t = format!(
        "{} sequences of {} frames at {} fps{}\n\n| optimizer | latency median | p99 | mTRE median | p99 | worst tracked | prediction median | lost | re-acquired | back within 1 mm in 5 frames |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        args.common.runs,
        args.frames,
        args.fps,
        if args.jump_mm != 0.0 {
            format!(", a {} mm jump at {} s", args.jump_mm, args.jump_at_s)
        } else {
            String::new()
        }
    );
    for &o in &args.common.optimizers {
        let mine: Vec<&FrameLine> = lines.iter().filter(|l| l.optimizer == o).collect();
        let tracked: Vec<&&FrameLine> = mine
            .iter()
            .filter(|l| l.status == FrameStatus::Tracked)
            .collect();
        let latency: Vec<f64> = tracked.iter().map(|l| l.latency_ms).collect();
        let tre: Vec<f64> = mine.iter().map(|l| l.tre_mm).collect();
        let tracked_tre: Vec<f64> = tracked.iter().map(|l| l.tre_mm).collect();
        let predicted: Vec<f64> = tracked.iter().map(|l| l.prediction_tre_mm).collect();
        let lost: Vec<&&FrameLine> = mine.iter().filter(|l| l.lost).collect();
        let back = lost
            .iter()
            .filter(|l| {
                mine.iter().any(|m| {
                    m.run == l.run && m.frame > l.frame && m.frame <= l.frame + 5 && m.tre_mm <= 1.0
                })
            })
            .count();
        t.push_str(&format!(
            "| {o} | {:.1} ms | {:.1} ms | {:.2} mm | {:.2} mm | {:.2} mm | {:.2} mm | {} | {} | {back} of {} |\n",
            quantile(&latency, 0.5),
            quantile(&latency, 0.99),
            quantile(&tre, 0.5),
            quantile(&tre, 0.99),
            quantile(&tracked_tre, 1.0),
            quantile(&predicted, 0.5),
            lost.len(),
            mine.iter().filter(|l| l.status == FrameStatus::Reacquired).count(),
            lost.len()
        ));
    }
    t
}
