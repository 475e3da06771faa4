//! A case's sequences (`[[view]] sequence`, `[sequence]`): the views' frames taken together,
//! paired by index or, for views of different lengths, by their acquisition times, and each
//! frame's truth.

use std::path::Path;

use fluoreg::{Placement, Pose};
use serde::Deserialize;

use super::{bad, named, resolve, user_pose, view_name, CaseFile, PoseSpec};
use crate::sequence::ImageSequence;
use crate::IoError;

/// A case's sequences: one per view, of one length (frame `k` of each view taken together).
#[derive(Debug)]
pub struct CaseSequence {
    /// One per view, in the views' order.
    pub views: Vec<ImageSequence>,
    /// Frames per second, when `[sequence] fps` gives it.
    pub fps: Option<f64>,
    /// Each frame's true pose (library parameters, placement included) and time, when
    /// `[sequence] truth` gives them.
    pub truth: Option<Vec<(f64, Pose)>>,
    /// Views of different lengths that state their acquisition times, paired by time: per
    /// frame, each view's frame index and the frame's time (`None`: frame `k` of every view).
    pub paired: Option<Vec<(f64, Vec<usize>)>>,
}

impl CaseSequence {
    /// Frames (taken together, one per view).
    pub fn frames(&self) -> usize {
        match &self.paired {
            Some(p) => p.len(),
            None => self.views.first().map_or(0, ImageSequence::len),
        }
    }

    /// Frame `k`'s time, seconds: the paired frames' time, else `k / fps`, else the truth's,
    /// else `k` (one frame a second, said where it matters).
    pub fn time_s(&self, k: usize) -> f64 {
        match (&self.paired, &self.fps, &self.truth) {
            (Some(p), _, _) if k < p.len() => p[k].0,
            (_, Some(fps), _) => k as f64 / fps,
            (_, None, Some(truth)) if k < truth.len() => truth[k].0,
            _ => k as f64,
        }
    }

    /// View `v`'s image of frame `k`.
    pub fn frame(&self, v: usize, k: usize) -> Result<crate::XrayImage, IoError> {
        let index = self
            .paired
            .as_ref()
            .map_or(Some(k), |p| p.get(k).map(|f| f.1[v]));
        let seq = &self.views[v];
        seq.frame(index.unwrap_or(usize::MAX))
    }
}

/// Views of different lengths paired by their acquisition times: the view with the fewest
/// frames sets the clock, each other view gives its frame nearest in time
/// ([`crate::sequence::pair_by_time`]); a clock frame another view has no frame near is left
/// out. `None` when a view states no times.
fn pair_views(views: &[ImageSequence]) -> Option<Vec<(f64, Vec<usize>)>> {
    let times: Vec<&Vec<f64>> = views
        .iter()
        .map(|v| v.times_s.as_ref())
        .collect::<Option<_>>()?;
    let clock = (0..views.len()).min_by_key(|&v| times[v].len())?;
    let partners: Vec<Vec<Option<usize>>> = times
        .iter()
        .map(|t| crate::sequence::pair_by_time(times[clock], t))
        .collect();
    Some(
        (0..times[clock].len())
            .filter_map(|k| {
                let frames: Option<Vec<usize>> = partners.iter().map(|p| p[k]).collect();
                frames.map(|f| (times[clock][k], f))
            })
            .collect(),
    )
}

/// The views' sequences with `[sequence]`: every view a sequence or none, one length, a
/// positive frame rate, and a truth line per frame.
pub(super) fn load_sequences(
    case: &Path,
    file: &CaseFile,
    sequences: Vec<Option<ImageSequence>>,
    placement: &Placement,
) -> Result<Option<CaseSequence>, IoError> {
    let given = sequences.iter().filter(|s| s.is_some()).count();
    if given == 0 {
        if file.sequence.is_some() {
            return Err(bad(
                case,
                "[sequence]",
                "the views are single images: give each [[view]] a `sequence` (or remove [sequence])",
            ));
        }
        return Ok(None);
    }
    if given < sequences.len() {
        return Err(bad(
            case,
            "[[view]] sequence",
            "expected a sequence in every view (frames are taken together, frame k of each view)",
        ));
    }
    let views: Vec<ImageSequence> = sequences.into_iter().flatten().collect();
    let counts: Vec<usize> = views.iter().map(ImageSequence::len).collect();
    let paired = if counts.iter().any(|&c| c != counts[0]) {
        pair_views(&views)
    } else {
        None
    };
    if paired.is_none() && counts.iter().any(|&c| c != counts[0]) {
        let listed: Vec<String> = (0..counts.len())
            .map(|k| format!("{} has {}", view_name(file, k), counts[k]))
            .collect();
        return Err(bad(
            case,
            "[[view]] sequence",
            format!(
                "the views' sequences differ in length ({}) and do not all state their \
                 acquisition times (a cine DICOM's FrameTime): frame k of every view is taken \
                 together, so each view needs one frame per acquisition",
                listed.join(", ")
            ),
        ));
    }
    let spec = file.sequence.as_ref();
    let fps = spec.and_then(|s| s.fps);
    if let Some(fps) = fps {
        if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) {
            return Err(bad(
                case,
                "[sequence] fps",
                format!("expected frames per second in (0, 1000], got {fps}"),
            ));
        }
    }
    let truth = match spec.and_then(|s| s.truth.as_ref()) {
        None => None,
        Some(p) => {
            let path = resolve(case, p);
            let frames = paired.as_ref().map_or(counts[0], Vec::len);
            let truth = read_truth_lines(&path, frames, placement)
                .map_err(|e| named(case, "[sequence] truth", e))?;
            Some(truth)
        }
    };
    Ok(Some(CaseSequence {
        views,
        fps,
        truth,
        paired,
    }))
}

/// One line of a sequence's truth file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TruthLine {
    frame: usize,
    time_s: f64,
    translation_mm: [f64; 3],
    rotation_deg: [f64; 3],
}

/// A truth file: one line per frame, frames 0.. in order, finite values.
fn read_truth_lines(
    path: &Path,
    frames: usize,
    placement: &Placement,
) -> Result<Vec<(f64, Pose)>, IoError> {
    let text = crate::limits::read_text(path)?;
    let mut out = Vec::new();
    for (n, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let at = |m: String| IoError::format(path, format!("line {}: {m}", n + 1));
        let t: TruthLine = serde_json::from_str(line).map_err(|e| at(e.to_string()))?;
        if t.frame != out.len() {
            return Err(at(format!(
                "frame: expected {}, got {}",
                out.len(),
                t.frame
            )));
        }
        let pose = PoseSpec {
            translation_mm: t.translation_mm,
            rotation_deg: t.rotation_deg,
        };
        let params = user_pose(&pose).map_err(at)?;
        if !t.time_s.is_finite() {
            return Err(at(format!(
                "time_s: expected a finite time, got {}",
                t.time_s
            )));
        }
        out.push((t.time_s, placement.pose(params)));
    }
    // More lines than frames are allowed: a sequence still being acquired (`track --follow`).
    if out.len() < frames {
        return Err(IoError::format(
            path,
            format!(
                "frames: expected a line for each of the {frames} frames, got {}",
                out.len()
            ),
        ));
    }
    Ok(out)
}
