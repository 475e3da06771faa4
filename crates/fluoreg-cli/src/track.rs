//! `fluoreg track`: follow a fluoroscopy sequence (`fluoreg::Tracker`), frame after frame,
//! from a case file whose views are sequences; a line per frame in track.jsonl as it is done,
//! then track.csv, the parameters against time (PNG + SVG) and an animated overlay per view.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use fluoreg::eval::{default_target_points, score};
use fluoreg::{
    edge_overlay, Image2, Pose, Prediction, TrackOptions, TrackedFrame, Tracker, Verdict,
};
use fluoreg_io::case::{Case, CaseSequence};
use fluoreg_io::report::{matrix4, Matrix4Rows};
use serde::Serialize;

use crate::method::{parse_text, usage};
use crate::plot::{save_plot, Plot, Series};
use crate::reporter::Reporter;

fn defaults() -> TrackOptions {
    TrackOptions::default()
}

/// Arguments of `fluoreg track`.
#[derive(Args, Debug)]
pub struct TrackArgs {
    /// The case file; each [[view]] gives a `sequence` (a folder of frames, a multi-frame
    /// DICOM or a multi-page TIFF), timed by `[sequence] fps`, with the truth per frame when
    /// `[sequence] truth` names it. The first frame starts from the case's [start].
    pub case: PathBuf,
    /// Output folder: track.jsonl (a line per frame, written as each is done), track.csv,
    /// track_summary.json, track_translation / track_rotation (.png, .svg) and
    /// VIEW_overlay.png (an animated PNG of the DRR's edges on each frame).
    #[arg(long)]
    pub out: PathBuf,
    /// Feed the frames at the sequence's frame rate, as a live acquisition would: frame k
    /// (k >= 1) is due (k - 1) / fps seconds after the first frame's registration ends, and its
    /// latency runs from then (the wait behind earlier frames included). Without it, each
    /// frame is taken when the one before is done.
    #[arg(long)]
    pub realtime: bool,
    /// Follow folders that a live acquisition writes: a frame is tracked once every view's
    /// folder holds it complete (not empty, and written over 50 ms ago or of one size at two
    /// looks 2 ms apart; names ending .part or .tmp and hidden names are never frames), until
    /// --until-frames, the end marker or the idle time-out; a JSON line per frame on stdout.
    /// Latency runs from when the frame was seen complete.
    #[arg(long)]
    pub follow: bool,
    /// Stop after this many frames (the first included).
    #[arg(long)]
    pub until_frames: Option<usize>,
    /// --follow: a file of this name in the first view's folder ends the sequence.
    #[arg(long, default_value = "END")]
    pub end_marker: String,
    /// --follow: no new frame for this many seconds ends the sequence.
    #[arg(long, default_value_t = 10.0)]
    pub idle_timeout_s: f64,
    /// Rays per view and pose of the tracker's pixel sample.
    #[arg(long, default_value_t = defaults().rays_per_view)]
    pub rays: usize,
    /// Gauss-Newton iterations per frame at most (one DRR per view each).
    #[arg(long, default_value_t = defaults().max_iterations)]
    pub max_iterations: usize,
    /// Motion prediction: constant-velocity or hold.
    #[arg(long, default_value_t = defaults().prediction, value_parser = parse_text::<Prediction>)]
    pub prediction: Prediction,
    /// A frame is lost when its cost rises above this many times the median of the last good
    /// frames'.
    #[arg(long, default_value_t = defaults().lost_ratio)]
    pub lost_ratio: f64,
    /// Do not write the animated overlays.
    #[arg(long)]
    pub no_overlay: bool,
}

/// One frame as track.jsonl records it (docs/tracking.md).
#[derive(Serialize)]
struct FrameRecord {
    frame: usize,
    time_s: f64,
    status: String,
    lost: bool,
    verdict: Verdict,
    reasons: Vec<String>,
    /// The case file's convention (placement removed).
    params_user: [f64; 6],
    world_from_ct: Matrix4Rows,
    predicted_params_user: [f64; 6],
    cost: f64,
    iterations: usize,
    drrs_per_view: usize,
    sd: [f64; 6],
    /// From the frame's arrival (see --realtime, --follow) to its pose, reading included.
    latency_ms: f64,
    /// The tracker's own time for the frame.
    wall_ms: f64,
    read_ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    truth_params_user: Option<[f64; 6]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tre_mm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    prediction_tre_mm: Option<f64>,
}

/// Where the frames come from, and when each arrives.
struct Feed<'a> {
    sequence: &'a mut CaseSequence,
    args: &'a TrackArgs,
    /// With --realtime: when frame 1 is due, and the frame interval.
    clock: Option<(Instant, Duration)>,
    last_frame_at: Instant,
}

/// A frame's images and when it arrived.
struct Arrival {
    images: Vec<Image2<f32>>,
    arrived: Instant,
    read_ms: f64,
}

impl Feed<'_> {
    /// Frame `k` (k >= 1), or `None` at the end of the sequence.
    fn next(&mut self, k: usize) -> Result<Option<Arrival>> {
        if self.args.until_frames.is_some_and(|n| k >= n) {
            return Ok(None);
        }
        let arrived = if self.args.follow {
            match self.wait_for(k)? {
                Some(at) => at,
                None => return Ok(None),
            }
        } else {
            if k >= self.sequence.frames() {
                return Ok(None);
            }
            match self.clock {
                Some((first, interval)) => {
                    let due = first + interval * (k as u32 - 1);
                    if let Some(wait) = due.checked_duration_since(Instant::now()) {
                        std::thread::sleep(wait);
                    }
                    due
                }
                None => Instant::now(),
            }
        };
        let read = Instant::now();
        let images = (0..self.sequence.views.len())
            .map(|v| self.sequence.frame(v, k).map(|x| x.image))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Some(Arrival {
            images,
            arrived,
            read_ms: 1e3 * read.elapsed().as_secs_f64(),
        }))
    }

    /// --follow: wait until every view's folder holds frame `k` complete; `None` at the end
    /// marker (with frame `k` missing) or the idle time-out.
    fn wait_for(&mut self, k: usize) -> Result<Option<Instant>> {
        loop {
            if crate::signals::received().is_some() {
                return Ok(None);
            }
            let mut present = true;
            for seq in self.sequence.views.iter_mut() {
                present &= seq.refresh()? > k;
            }
            if present {
                let paths: Vec<PathBuf> = self
                    .sequence
                    .views
                    .iter()
                    .map(|s| s.frame_path(k))
                    .collect();
                if paths.iter().all(|p| is_complete(p)) {
                    self.last_frame_at = Instant::now();
                    return Ok(Some(Instant::now()));
                }
            } else {
                let marker = self.sequence.views[0].path.join(&self.args.end_marker);
                if marker.exists()
                    || self.last_frame_at.elapsed().as_secs_f64() > self.args.idle_timeout_s
                {
                    return Ok(None);
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// A frame file is complete when it is not empty and either was last written over 50 ms ago
/// or keeps its size over 2 ms (a writer that renames its file into place is always done).
fn is_complete(path: &Path) -> bool {
    let Ok(first) = std::fs::metadata(path) else {
        return false;
    };
    if first.len() == 0 {
        return false;
    }
    let settled = first
        .modified()
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|age| age > Duration::from_millis(50));
    if settled {
        return true;
    }
    std::thread::sleep(Duration::from_millis(2));
    std::fs::metadata(path).is_ok_and(|m| m.len() == first.len())
}

/// Run `fluoreg track`.
pub fn run(args: &TrackArgs) -> Result<()> {
    check_args(args)?;
    let mut case = fluoreg_io::case::load_case(&args.case)?;
    for w in &case.warnings {
        tell!("warning: {w}");
    }
    let Some(sequence) = case.sequence.take() else {
        bail!(
            "{}: its views are single images; give each [[view]] a `sequence` (a folder of \
             frames, a multi-frame DICOM or a multi-page TIFF) to track it",
            args.case.display()
        );
    };
    if args.realtime && sequence.fps.is_none() {
        return Err(usage(format!(
            "--realtime: {} gives no frame rate ([sequence] fps)",
            args.case.display()
        )));
    }
    refuse_output_in_sequence(&args.out, &sequence)?;
    let set = crate::outputs::begin(&args.out, "track")?;
    let tracked = track_into(args, case, sequence, &set);
    let frames = crate::outputs::finish(set, tracked)?;
    if crate::signals::received().is_some() {
        crate::signals::keep(format!(
            "the {frames} frames tracked before it are in {} (track.jsonl, track.csv, \
             track_summary.json, the plots; no overlay)",
            args.out.display()
        ));
    }
    Ok(())
}

/// Track the sequence, its outputs staged in `set`: the frames tracked.
fn track_into(
    args: &TrackArgs,
    case: Case,
    mut sequence: CaseSequence,
    set: &fluoreg_io::OutputSet,
) -> Result<usize> {
    let options = track_options(args, &case);
    let mut log = TrackLog::create(&args.out, set, &case, &sequence)?;
    tell!(
        "track.jsonl grows in {} as frames are tracked; the outputs move into {} at the end",
        log.file_path
            .parent()
            .map_or(Path::new("."), |p| p)
            .display(),
        args.out.display()
    );
    // The tracker owns the volume from here (a CT is not copied).
    let mut tracker = Tracker::new(case.volume, &case.views, options)?;
    let first_images: Vec<Image2<f32>> = case.views.iter().map(|v| v.image.clone()).collect();
    let reporter = Reporter::new("first frame", false);
    let started = Instant::now();
    let first = tracker.start(&first_images, sequence.time_s(0), &case.start, &mut |e| {
        reporter.event(e)
    })?;
    reporter.finish();
    log.record(&first, started, 0.0, args.follow)?;
    let interval = sequence.fps.map(|f| Duration::from_secs_f64(1.0 / f));
    let mut feed = Feed {
        args,
        clock: args
            .realtime
            .then(|| (Instant::now(), interval.expect("checked"))),
        last_frame_at: Instant::now(),
        sequence: &mut sequence,
    };
    let bar = progress_bar(args, feed.sequence.frames());
    let mut k = 1;
    // A signal ends the sequence here: the frames tracked so far get their table, summary
    // and plots (what `signals` then says was kept).
    while let Some(arrival) = feed.next(k)? {
        if crate::signals::received().is_some() {
            break;
        }
        let time_s = feed.sequence.time_s(k);
        let frame = match tracker.update(&arrival.images, time_s) {
            Err(fluoreg::Error::Cancelled) => break,
            other => other?,
        };
        log.record(&frame, arrival.arrived, arrival.read_ms, args.follow)?;
        bar.inc(1);
        k += 1;
    }
    bar.finish_and_clear();
    let interrupted = crate::signals::received().is_some();
    log.finish(args, &tracker, &sequence, interrupted)?;
    Ok(k)
}

/// An output folder inside a sequence's folder would add its pictures to the frames (and
/// `--follow` would read them): refused.
fn refuse_output_in_sequence(out: &Path, sequence: &CaseSequence) -> Result<()> {
    let out_resolved = fluoreg_io::resolved_path(out);
    for view in sequence.views.iter().filter(|v| v.is_folder()) {
        if out_resolved.starts_with(fluoreg_io::resolved_path(&view.path)) {
            return Err(usage(format!(
                "--out {}: inside the sequence folder {}, whose files are the frames; write the \
                 track elsewhere",
                out.display(),
                view.path.display()
            )));
        }
    }
    Ok(())
}

fn check_args(args: &TrackArgs) -> Result<()> {
    if !(args.idle_timeout_s.is_finite() && args.idle_timeout_s > 0.0) {
        return Err(usage(format!(
            "--idle-timeout-s: expected a finite time > 0, got {}",
            args.idle_timeout_s
        )));
    }
    if args.until_frames == Some(0) {
        return Err(usage("--until-frames: expected at least 1"));
    }
    if args.end_marker.is_empty() || args.end_marker.contains(['/', '\\']) {
        return Err(usage("--end-marker: expected a file name"));
    }
    // The tracker's flags, checked before the case is read (a bad flag is a usage error).
    TrackOptions {
        rays_per_view: args.rays,
        max_iterations: args.max_iterations,
        prediction: args.prediction,
        lost_ratio: args.lost_ratio,
        ..TrackOptions::default()
    }
    .validate()
    .map_err(|e| usage(format!("{e} (--rays, --max-iterations, --lost-ratio)")))?;
    Ok(())
}

/// The tracker's settings: the flags, the case's method for registrations and its region
/// for re-acquisitions.
fn track_options(args: &TrackArgs, case: &Case) -> TrackOptions {
    TrackOptions {
        rays_per_view: args.rays,
        max_iterations: args.max_iterations,
        prediction: args.prediction,
        lost_ratio: args.lost_ratio,
        registration: case.options.clone(),
        region: case.start.region().cloned().unwrap_or_default(),
        ..TrackOptions::default()
    }
}

fn progress_bar(args: &TrackArgs, frames: usize) -> indicatif::ProgressBar {
    if args.follow {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(frames.saturating_sub(1) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "tracking {pos}/{len} frames {wide_bar} {per_sec} [{elapsed}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// track.jsonl as it is written, and what the summary needs.
struct TrackLog {
    file: std::io::BufWriter<std::fs::File>,
    /// Its place in the output folder.
    path: PathBuf,
    /// Where it is written: the output set's staging folder.
    file_path: PathBuf,
    records: Vec<FrameRecord>,
    poses: Vec<Pose>,
    placement: fluoreg::Placement,
    truth: Option<Vec<(f64, Pose)>>,
    cameras: Vec<fluoreg::Camera>,
    names: Vec<String>,
    points: Vec<nalgebra::Point3<f64>>,
}

impl TrackLog {
    fn create(
        out: &Path,
        set: &fluoreg_io::OutputSet,
        case: &Case,
        sequence: &CaseSequence,
    ) -> Result<Self> {
        let path = out.join("track.jsonl");
        let file_path = set.staged_path(&path)?;
        let file = std::fs::File::create(&file_path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Self {
            file: std::io::BufWriter::new(file),
            path,
            file_path,
            records: Vec::new(),
            poses: Vec::new(),
            placement: case.placement,
            truth: sequence.truth.clone(),
            cameras: case.views.iter().map(|v| v.camera.clone()).collect(),
            names: case.views.iter().map(|v| v.name.clone()).collect(),
            points: default_target_points(&case.volume.grid),
        })
    }

    /// Record a frame: a line in track.jsonl (flushed), and on stdout with `echo`.
    fn record(
        &mut self,
        f: &TrackedFrame,
        arrived: Instant,
        read_ms: f64,
        echo: bool,
    ) -> Result<()> {
        let latency_ms = 1e3 * arrived.elapsed().as_secs_f64();
        let truth = self
            .truth
            .as_ref()
            .and_then(|t| t.get(f.frame))
            .map(|t| t.1);
        let tre = |p: &Pose, t: &Pose| score(t, p, &self.cameras, &self.points).tre_mm;
        let record = FrameRecord {
            frame: f.frame,
            time_s: f.time_s,
            status: f.status.to_string(),
            lost: f.lost,
            verdict: f.confidence.verdict,
            reasons: f.confidence.reasons.clone(),
            params_user: self.placement.user_params(&f.pose),
            world_from_ct: matrix4(&f.pose.world_from_ct_matrix()),
            predicted_params_user: self.placement.user_params(&f.predicted),
            cost: f.cost,
            iterations: f.iterations,
            drrs_per_view: f.drrs_per_view,
            sd: f.confidence.sd,
            latency_ms,
            wall_ms: f.wall_ms,
            read_ms,
            truth_params_user: truth.map(|t| self.placement.user_params(&t)),
            tre_mm: truth.map(|t| tre(&f.pose, &t)),
            prediction_tre_mm: truth.map(|t| tre(&f.predicted, &t)),
        };
        let line = serde_json::to_string(&record)?;
        writeln!(self.file, "{line}")
            .and_then(|()| self.file.flush())
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        if echo {
            say!("{line}");
        }
        self.records.push(record);
        self.poses.push(f.pose);
        Ok(())
    }

    /// The table, the summary, the plots and the overlays.
    fn finish(
        mut self,
        args: &TrackArgs,
        tracker: &Tracker,
        sequence: &CaseSequence,
        interrupted: bool,
    ) -> Result<()> {
        self.file.flush()?;
        write_csv(&args.out.join("track.csv"), &self.records)?;
        let summary = summarise(&self.records);
        let text = serde_json::to_string_pretty(&summary)?;
        fluoreg_io::atomic_write(&args.out.join("track_summary.json"), |w| {
            w.write_all(text.as_bytes())
        })?;
        tell!("{}", summary.sentence());
        plot_parameters(&args.out, &self.records)?;
        if !args.no_overlay && !interrupted {
            self.write_overlays(&args.out, tracker, sequence)?;
        }
        tell!(
            "wrote {} and the rest into {}",
            self.path.display(),
            args.out.display()
        );
        Ok(())
    }

    /// VIEW_overlay.png: the DRR's edges at each found pose on its frame, as an animation (at
    /// most 200 frames, every n-th of a longer track).
    fn write_overlays(&self, out: &Path, tracker: &Tracker, sequence: &CaseSequence) -> Result<()> {
        let every = self.poses.len().div_ceil(200).max(1);
        let delay_ms = sequence.fps.map_or(100.0, |f| 1000.0 * every as f64 / f);
        for (v, name) in self.names.iter().enumerate() {
            let frames = (0..self.poses.len())
                .step_by(every)
                .map(|k| {
                    let image = sequence.frame(v, k)?.image;
                    let drr = tracker.drr(v, &self.poses[k])?;
                    let colour = if self.records[k].lost {
                        [255, 60, 60]
                    } else {
                        [60, 255, 60]
                    };
                    Ok(edge_overlay(&image, &drr, colour))
                })
                .collect::<Result<Vec<_>>>()?;
            let path = out.join(format!("{name}_overlay.png"));
            fluoreg_io::write_apng_rgb(
                &path,
                &frames,
                delay_ms.round().clamp(1.0, 65535.0) as u16,
            )?;
        }
        Ok(())
    }
}

fn write_csv(path: &Path, records: &[FrameRecord]) -> Result<()> {
    let mut text = String::from(
        "frame,time_s,status,lost,verdict,tx_mm,ty_mm,tz_mm,rx_deg,ry_deg,rz_deg,cost,iterations,drrs_per_view,latency_ms,tre_mm,prediction_tre_mm\n",
    );
    let opt = |v: Option<f64>| v.map_or_else(String::new, |x| format!("{x:.4}"));
    for r in records {
        let p = r.params_user;
        text.push_str(&format!(
            "{},{:.4},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.6},{},{},{:.2},{},{}\n",
            r.frame,
            r.time_s,
            r.status,
            r.lost,
            r.verdict,
            p[0],
            p[1],
            p[2],
            p[3],
            p[4],
            p[5],
            r.cost,
            r.iterations,
            r.drrs_per_view,
            r.latency_ms,
            opt(r.tre_mm),
            opt(r.prediction_tre_mm)
        ));
    }
    fluoreg_io::atomic_write(path, |w| w.write_all(text.as_bytes()))?;
    Ok(())
}

/// A track's figures (track_summary.json).
#[derive(Serialize)]
struct Summary {
    frames: usize,
    tracked: usize,
    lost: usize,
    reacquired: usize,
    verdicts_ok: usize,
    /// Over tracked frames (not the registered or re-acquired ones).
    latency_ms_median: Option<f64>,
    latency_ms_p99: Option<f64>,
    latency_ms_max: Option<f64>,
    /// Re-acquired frames' latencies.
    reacquired_latency_ms: Vec<f64>,
    drrs_per_view_median: Option<f64>,
    tre_mm_median: Option<f64>,
    tre_mm_p99: Option<f64>,
    tre_mm_max_tracked: Option<f64>,
    prediction_tre_mm_median: Option<f64>,
}

impl Summary {
    fn sentence(&self) -> String {
        let ms = |v: Option<f64>| v.map_or_else(|| "-".into(), |x| format!("{x:.1} ms"));
        let mm = |v: Option<f64>| v.map_or_else(|| "-".into(), |x| format!("{x:.2} mm"));
        let mut s = format!(
            "{} frames: {} tracked, {} lost, {} re-acquired, {} ok; latency median {}, p99 {} (tracked frames)",
            self.frames,
            self.tracked,
            self.lost,
            self.reacquired,
            self.verdicts_ok,
            ms(self.latency_ms_median),
            ms(self.latency_ms_p99)
        );
        if self.tre_mm_median.is_some() {
            s.push_str(&format!(
                "; mTRE median {}, worst tracked {}; the prediction alone: median {}",
                mm(self.tre_mm_median),
                mm(self.tre_mm_max_tracked),
                mm(self.prediction_tre_mm_median)
            ));
        }
        s
    }
}

/// The `q`-quantile (nearest rank) of some values.
fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Some(v[rank - 1])
}

fn summarise(records: &[FrameRecord]) -> Summary {
    let tracked: Vec<&FrameRecord> = records.iter().filter(|r| r.status == "tracked").collect();
    let latency: Vec<f64> = tracked.iter().map(|r| r.latency_ms).collect();
    let tre: Vec<f64> = records.iter().filter_map(|r| r.tre_mm).collect();
    let tracked_tre: Vec<f64> = tracked.iter().filter_map(|r| r.tre_mm).collect();
    let predicted: Vec<f64> = tracked.iter().filter_map(|r| r.prediction_tre_mm).collect();
    let drrs: Vec<f64> = tracked.iter().map(|r| r.drrs_per_view as f64).collect();
    Summary {
        frames: records.len(),
        tracked: tracked.len(),
        lost: records.iter().filter(|r| r.lost).count(),
        reacquired: records.iter().filter(|r| r.status == "reacquired").count(),
        verdicts_ok: records.iter().filter(|r| r.verdict == Verdict::Ok).count(),
        latency_ms_median: quantile(&latency, 0.5),
        latency_ms_p99: quantile(&latency, 0.99),
        latency_ms_max: quantile(&latency, 1.0),
        reacquired_latency_ms: records
            .iter()
            .filter(|r| r.status == "reacquired")
            .map(|r| r.latency_ms)
            .collect(),
        drrs_per_view_median: quantile(&drrs, 0.5),
        tre_mm_median: quantile(&tre, 0.5),
        tre_mm_p99: quantile(&tre, 0.99),
        tre_mm_max_tracked: quantile(&tracked_tre, 1.0),
        prediction_tre_mm_median: quantile(&predicted, 0.5),
    }
}

/// track_translation and track_rotation: each parameter against time, its truth when known,
/// the lost frames marked.
fn plot_parameters(out: &Path, records: &[FrameRecord]) -> Result<()> {
    let marks: Vec<f64> = records
        .iter()
        .filter(|r| r.lost)
        .map(|r| r.time_s)
        .collect();
    for (stem, title, unit, range) in [
        ("track_translation", "Translation against time", "mm", 0..3),
        ("track_rotation", "Rotation against time", "degrees", 3..6),
    ] {
        let names = ["tx", "ty", "tz", "rx", "ry", "rz"];
        let series = range
            .clone()
            .map(|i| Series {
                name: names[i].into(),
                points: records
                    .iter()
                    .map(|r| (r.time_s, r.params_user[i]))
                    .collect(),
            })
            .collect();
        let truth = if records.iter().all(|r| r.truth_params_user.is_some()) {
            range
                .map(|i| Series {
                    name: format!("{} truth", names[i]),
                    points: records
                        .iter()
                        .filter_map(|r| r.truth_params_user.map(|t| (r.time_s, t[i])))
                        .collect(),
                })
                .collect()
        } else {
            Vec::new()
        };
        save_plot(
            &out.join(stem),
            &Plot::Lines {
                title: title.into(),
                x_label: "time (s)".into(),
                y_label: format!("parameter ({unit})"),
                series,
                truth,
                marks: (marks.clone(), "lost frame".into()),
            },
        )?;
    }
    Ok(())
}
