//! `Tracker`: a fluoroscopy sequence followed frame by frame (`fluoreg::Tracker`,
//! docs/tracking.md).

use fluoreg::{Image2, Placement, Start, TrackOptions, TrackedFrame};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::matrix_to_numpy;
use crate::register::{image_of, options, start_of, View};
use crate::value_error;
use crate::volume::Volume;

/// A tracker of `volume` seen by `views` (their cameras, masks, weights and intensity models;
/// their images are the first frame's). `update(images, time_s)` takes one frame, an image
/// per view in the views' order: the first registers from `start` (six parameters, a 4x4
/// `world_from_ct`, or `"global"` over `region`), every later one is tracked from the frame
/// before (re-acquired after a lost frame). `method` as `register`'s; `rays` the sampled
/// views' rays per pose; `max_iterations` the search's bound per frame.
#[pyclass(module = "fluoreg")]
pub struct Tracker {
    tracker: fluoreg::Tracker,
    start: Start,
    placement: Placement,
    started: bool,
    frames: usize,
}

#[pymethods]
impl Tracker {
    #[new]
    #[pyo3(signature = (volume, views, start, method=None, region=None, rays=1024, max_iterations=5))]
    #[allow(
        clippy::too_many_arguments,
        reason = "the Python constructor's parameters, each a keyword of its signature"
    )]
    fn new(
        py: Python<'_>,
        volume: &Bound<'_, Volume>,
        views: Vec<Bound<'_, View>>,
        start: &Bound<'_, PyAny>,
        method: Option<&Bound<'_, PyAny>>,
        region: Option<&Bound<'_, PyAny>>,
        rays: usize,
        max_iterations: usize,
    ) -> PyResult<Self> {
        let v = volume.get();
        let registration = options(py, method)?;
        let start = start_of(py, v, start, region)?;
        let track = TrackOptions {
            rays_per_view: rays,
            max_iterations,
            region: start.region().cloned().unwrap_or_default(),
            registration,
            ..TrackOptions::default()
        };
        let views: Vec<fluoreg::View> = views.iter().map(|view| view.get().view.clone()).collect();
        let mu = py.detach(|| v.mu());
        let tracker = py
            .detach(|| fluoreg::Tracker::new((*mu).clone(), &views, track))
            .map_err(value_error)?;
        Ok(Self {
            tracker,
            start,
            placement: crate::pose::placement(v),
            started: false,
            frames: 0,
        })
    }

    /// Track one frame: `images`, one 2D array `[row, column]` per view, taken at `time_s`
    /// seconds (default: the frame's index, one a second). Returns a dict: `frame`, `time_s`,
    /// `status` ("registered", "tracked", "reacquired"), `lost`, `verdict`, `reasons`,
    /// `pose` (the case convention), `world_from_ct` (4x4), `predicted_pose`, `cost`,
    /// `iterations`, `drrs_per_view`, `sd`, `wall_ms`.
    #[pyo3(signature = (images, time_s=None))]
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        images: Vec<Bound<'py, PyAny>>,
        time_s: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let time_s = time_s.unwrap_or(self.frames as f64);
        let cameras = self.tracker.cameras().to_vec();
        if images.len() != cameras.len() {
            return Err(PyValueError::new_err(format!(
                "invalid images: expected one per view ({}), got {}",
                cameras.len(),
                images.len()
            )));
        }
        let images: Vec<Image2<f32>> = images
            .iter()
            .zip(&cameras)
            .map(|(image, camera)| image_of::<f32>(py, "image", image, camera))
            .collect::<PyResult<_>>()?;
        let start = &self.start;
        let started = self.started;
        let tracker = &mut self.tracker;
        let frame = crate::interruptible(py, |_| {
            if started {
                tracker.update(&images, time_s)
            } else {
                tracker.start(&images, time_s, start, &mut |_| {})
            }
        })?
        .map_err(value_error)?;
        self.started = true;
        self.frames += 1;
        frame_dict(py, &frame, &self.placement)
    }

    /// Whether the last frame lost the track (the next is re-acquired).
    #[getter]
    fn lost(&self) -> bool {
        self.tracker.is_lost()
    }
}

/// One frame's outcome as a dict.
fn frame_dict<'py>(
    py: Python<'py>,
    f: &TrackedFrame,
    placement: &Placement,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("frame", f.frame)?;
    d.set_item("time_s", f.time_s)?;
    d.set_item("status", f.status.to_string())?;
    d.set_item("lost", f.lost)?;
    d.set_item("verdict", f.confidence.verdict.to_string())?;
    d.set_item("reasons", f.confidence.reasons.clone())?;
    d.set_item("pose", placement.user_params(&f.pose).to_vec())?;
    let m = f.pose.world_from_ct_matrix();
    d.set_item("world_from_ct", matrix_to_numpy(py, 4, 4, |r, c| m[(r, c)]))?;
    d.set_item(
        "predicted_pose",
        placement.user_params(&f.predicted).to_vec(),
    )?;
    d.set_item("cost", f.cost)?;
    d.set_item("iterations", f.iterations)?;
    d.set_item("drrs_per_view", f.drrs_per_view)?;
    d.set_item("sd", f.confidence.sd.to_vec())?;
    d.set_item("wall_ms", f.wall_ms)?;
    Ok(d)
}
