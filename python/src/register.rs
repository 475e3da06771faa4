//! `View`, `register` and its `Result`.

use std::path::PathBuf;
use std::sync::Arc;

use fluoreg::eval::{default_target_points, score};
use fluoreg::{Image2, Placement, Pose, RegistrationOptions};
use fluoreg::{IntensityModel, Progress, SearchRegion, Start, StartSearch};
use fluoreg_io::report::{RunRecord, TruthScore};
use nalgebra::Matrix4;
use numpy::{PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{float_array, matrix_to_numpy};
use crate::camera::{camera_of, Camera};
use crate::volume::{image_to_numpy, Volume};
use crate::{io_error, value_error};

/// One X-ray view: its name, camera, target image (`[row, column]`, copied once), an
/// optional mask of the pixels to use (`True` = used) and the view's weight and intensity
/// model (`"line-integral"`, `"raw"` or `"processed"`; docs/realistic-xrays.md), as a case
/// file's `[[view]]`.
#[pyclass(module = "fluoreg", frozen)]
#[derive(Clone)]
pub struct View {
    pub(crate) view: fluoreg::View,
}

/// A 2D array of `width x height` as an image.
pub(crate) fn image_of<T: numpy::Element + Copy>(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
    camera: &fluoreg::Camera,
) -> PyResult<Image2<T>> {
    let a = float_array::<T>(py, obj)?;
    let (w, h) = (camera.width(), camera.height());
    if a.shape() != [h, w] {
        return Err(PyValueError::new_err(format!(
            "invalid {name}: expected the camera's [row, column] shape ({h}, {w}), got {:?}",
            a.shape()
        )));
    }
    let data = a.readonly().as_slice()?.to_vec();
    Image2::new(w, h, data).map_err(value_error)
}

#[pymethods]
impl View {
    #[new]
    #[pyo3(signature = (name, camera, image, mask=None, weight=1.0, intensity="line-integral"))]
    fn new(
        py: Python<'_>,
        name: String,
        camera: &Bound<'_, PyAny>,
        image: &Bound<'_, PyAny>,
        mask: Option<&Bound<'_, PyAny>>,
        weight: f64,
        intensity: &str,
    ) -> PyResult<Self> {
        let camera = camera_of(camera)?;
        let image = image_of::<f32>(py, "image", image, &camera)?;
        let intensity: IntensityModel = intensity.parse().map_err(value_error)?;
        let mut view = fluoreg::View::new(name, camera.clone(), image)
            .with_weight(weight)
            .with_intensity(intensity);
        if let Some(m) = mask {
            let m = image_of::<u8>(
                py,
                "mask",
                &py.import("numpy")?.call_method1("not_equal", (m, 0))?,
                &camera,
            )?;
            view = view.with_mask(m.map(|v| v != 0));
        }
        Ok(Self { view })
    }

    /// The view's name.
    #[getter]
    fn name(&self) -> &str {
        &self.view.name
    }

    /// The view's camera.
    #[getter]
    fn camera(&self) -> Camera {
        Camera {
            camera: self.view.camera.clone(),
        }
    }

    /// The target image, `[row, column]` float32 (a copy).
    #[getter]
    fn image<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        image_to_numpy(py, self.view.image.clone())
    }

    /// The mask (`True` = used), or `None`.
    #[getter]
    fn mask<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<bool>>>> {
        self.view
            .mask
            .as_ref()
            .map(|m| numpy::PyArray1::from_vec(py, m.data.clone()).reshape([m.height, m.width]))
            .transpose()
    }

    /// The view's weight in the summed cost.
    #[getter]
    fn weight(&self) -> f64 {
        self.view.weight
    }

    /// The intensity model's name.
    #[getter]
    fn intensity(&self) -> &'static str {
        self.view.intensity.name()
    }

    fn __repr__(&self) -> String {
        format!(
            "View({:?}, {} x {} px, weight {}, {})",
            self.view.name,
            self.view.camera.width(),
            self.view.camera.height(),
            self.view.weight,
            self.view.intensity
        )
    }
}

/// A registration's outcome: the found pose (six parameters in the volume's placement, and
/// matrices), cost, counts, timings, the per-level figures and history, the confidence and,
/// when a truth was given, the TRE and projection error. `to_dict()` is the run record of
/// `result.json` (docs/result-json.md).
#[pyclass(module = "fluoreg", frozen)]
pub struct Result {
    record: String,
    pose: Pose,
    user: [f64; 6],
}

impl Result {
    fn field<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        Ok(self
            .to_dict(py)?
            .get_item(key)?
            .unwrap_or_else(|| py.None().into_bound(py)))
    }
}

#[pymethods]
impl Result {
    /// The found pose `[tx, ty, tz, rx, ry, rz]` (mm, degrees) in the volume's placement (as
    /// the start was given).
    #[getter]
    fn pose(&self) -> (f64, f64, f64, f64, f64, f64) {
        let p = self.user;
        (p[0], p[1], p[2], p[3], p[4], p[5])
    }

    /// The found `world_from_ct`, 4x4.
    #[getter]
    fn world_from_ct<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let m = self.pose.world_from_ct_matrix();
        matrix_to_numpy(py, 4, 4, |r, c| m[(r, c)])
    }

    /// The found `ct_from_world` (the inverse; what `write_tfm` writes), 4x4.
    #[getter]
    fn ct_from_world<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let m: Matrix4<f64> = self.pose.world_from_ct().inverse().to_homogeneous();
        matrix_to_numpy(py, 4, 4, |r, c| m[(r, c)])
    }

    /// The mean cost over views at the found pose, finest level.
    #[getter]
    fn final_cost<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "final_cost")
    }

    /// DRRs rendered (all views and levels).
    #[getter]
    fn drr_count<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "drr_count")
    }

    /// Wall time, seconds.
    #[getter]
    fn wall_s<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "wall_s")
    }

    /// How sure the result is: `verdict` (`ok`, `doubtful`, `failed`), `reasons`, standard
    /// deviations (docs/confidence.md).
    #[getter]
    fn confidence<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "confidence")
    }

    /// The confidence verdict: `"ok"`, `"doubtful"` or `"failed"`.
    #[getter]
    fn verdict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.confidence(py)?.get_item("verdict")
    }

    /// One dict per pyramid level (run order, coarse to fine): iterations, DRRs, time.
    #[getter]
    fn levels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "levels")
    }

    /// One dict per optimiser iteration, all levels: the cost and the pose.
    #[getter]
    fn history<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "history")
    }

    /// Mean TRE at the found pose, mm (`None` without a truth).
    #[getter]
    fn tre_mm<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "final_tre_mm")
    }

    /// Mean TRE at the start, mm (`None` without a truth).
    #[getter]
    fn initial_tre_mm<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "initial_tre_mm")
    }

    /// Mean projection error over views at the found pose, pixels (`None` without a truth).
    #[getter]
    fn pe_px<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.field(py, "final_pe_px")
    }

    /// The run record of `result.json` as a dict (a new one each call).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        Ok(py
            .import("json")?
            .call_method1("loads", (&self.record,))?
            .cast_into::<PyDict>()?)
    }

    /// Write the found pose as an ITK transform file (`ct_from_world`, LPS; what 3D Slicer
    /// needs to move the CT onto the views; docs/slicer.md), atomically.
    fn write_tfm(&self, path: PathBuf) -> PyResult<()> {
        fluoreg_io::write_itk_transform(&path, &self.pose.world_from_ct()).map_err(io_error)
    }

    fn __repr__(&self) -> String {
        let p = self.user;
        format!(
            "Result(pose=[{:.3}, {:.3}, {:.3}, {:.3}, {:.3}, {:.3}])",
            p[0], p[1], p[2], p[3], p[4], p[5]
        )
    }
}

/// The method settings from `None` (the defaults), an optimiser's name or a dict of the case
/// file's `[method]` keys.
/// A search region from Python: `None` (the default region) or a dict of the case file's
/// `[start.region]` keys (`orientation`, `tilt_deg`, `roll_deg`, `translation_mm`).
fn region(py: Python<'_>, region: Option<&Bound<'_, PyAny>>) -> PyResult<SearchRegion> {
    let Some(region) = region else {
        return Ok(SearchRegion::default());
    };
    if region.cast::<PyDict>().is_err() {
        return Err(PyValueError::new_err(
            "invalid region: expected None or a dict of the case file's [start.region] keys",
        ));
    }
    let text: String = py
        .import("json")?
        .call_method1("dumps", (region,))?
        .extract()?;
    let region: SearchRegion = serde_json::from_str(&text)
        .map_err(|e| PyValueError::new_err(format!("invalid region: {e}")))?;
    region.validate().map_err(value_error)?;
    Ok(region)
}

pub(crate) fn options(
    py: Python<'_>,
    method: Option<&Bound<'_, PyAny>>,
) -> PyResult<RegistrationOptions> {
    let Some(method) = method else {
        return Ok(RegistrationOptions::default());
    };
    let options = if let Ok(name) = method.extract::<String>() {
        RegistrationOptions::default().with_optimizer(name.parse().map_err(value_error)?)
    } else if let Ok(dict) = method.cast::<PyDict>() {
        let keys: Vec<String> = dict
            .keys()
            .iter()
            .filter_map(|k| k.extract::<String>().ok())
            .collect();
        for warning in fluoreg::deprecated_method_keys(keys.iter().map(String::as_str)) {
            let category = py.get_type::<pyo3::exceptions::PyDeprecationWarning>();
            py.import("warnings")?
                .call_method1("warn", (warning, category, 2))?;
        }
        let text: String = py
            .import("json")?
            .call_method1("dumps", (method,))?
            .extract()?;
        serde_json::from_str(&text)
            .map_err(|e| PyValueError::new_err(format!("invalid method: {e}")))?
    } else {
        return Err(PyValueError::new_err(
            "invalid method: expected None, an optimizer's name or a dict of the case file's [method] keys",
        ));
    };
    options.validate().map_err(value_error)?;
    Ok(options)
}

/// A progress event as a dict: `{"event": "level", ...}` or `{"event": "iteration", ...}`.
fn event_dict<'py>(py: Python<'py>, e: &Progress<'_>) -> PyResult<Bound<'py, PyDict>> {
    match e {
        Progress::Level {
            level,
            levels,
            detector,
            voxel_mm,
        } => {
            let d = PyDict::new(py);
            d.set_item("event", "level")?;
            d.set_item("level", level)?;
            d.set_item("levels", levels)?;
            d.set_item("detector_px", detector)?;
            d.set_item("voxel_mm", voxel_mm)?;
            Ok(d)
        }
        Progress::Iteration(record) => {
            let text =
                serde_json::to_string(record).map_err(|e| PyValueError::new_err(e.to_string()))?;
            let d = py
                .import("json")?
                .call_method1("loads", (text,))?
                .cast_into::<PyDict>()?;
            d.set_item("event", "iteration")?;
            Ok(d)
        }
        Progress::Global { stage } => {
            let d = PyDict::new(py);
            d.set_item("event", "global")?;
            d.set_item("stage", stage)?;
            Ok(d)
        }
        // An event added to the library after this binding: named, without its fields.
        _ => {
            let d = PyDict::new(py);
            d.set_item("event", "other")?;
            Ok(d)
        }
    }
}

/// Register and score: the one path of `register` and `register_case`.
#[allow(
    clippy::too_many_arguments,
    reason = "the one path behind both Python entry points, each argument one they parsed"
)]
pub(crate) fn run(
    py: Python<'_>,
    mu: Arc<fluoreg::Volume<f32>>,
    placement: Placement,
    views: &[fluoreg::View],
    start: &Start,
    truth: Option<Pose>,
    options: &RegistrationOptions,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<Result> {
    let callback = progress.map(|p| p.clone().unbind());
    let mut failure: Option<PyErr> = None;
    // A callback that raises cancels the registration; its exception is what is raised.
    let outcome = crate::interruptible(py, |token| {
        let progress = &mut |e: Progress<'_>| {
            let Some(cb) = &callback else { return };
            if failure.is_some() {
                return;
            }
            Python::attach(|py| {
                if let Err(err) = event_dict(py, &e).and_then(|d| cb.call1(py, (d,))) {
                    failure = Some(err);
                    token.cancel();
                }
            });
        };
        fluoreg::register_from(&mu, views, start, options, progress)
    })?;
    if let Some(err) = failure {
        return Err(err);
    }
    let result = outcome.map_err(value_error)?;
    let points = default_target_points(&mu.grid);
    let cameras = || views.iter().map(|v| &v.camera);
    // Without a start pose the initial error is measured from the placement's zero.
    let initial = start
        .pose()
        .copied()
        .unwrap_or_else(|| placement.pose([0.0; 6]));
    let truth_score = truth.map(|t| {
        TruthScore::new(
            &score(&t, &initial, cameras(), &points),
            &score(&t, &result.pose, cameras(), &points),
        )
    });
    let user = placement.user_params(&result.pose);
    let record = RunRecord::new(options.optimizer, &result, Some(user), truth_score);
    let record =
        serde_json::to_string(&record).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(Result {
        record,
        pose: result.pose,
        user,
    })
}

/// Register `volume` to `views` (a list of `View`) from `start` (six parameters or a 4x4
/// `world_from_ct`), or from no start: `start="global"` (the global search over `region`, a
/// dict of the case file's `[start.region]` keys, default `fluoreg::SearchRegion`'s) or
/// `"multistart"` (the baseline). `method`: `None` (the defaults), an optimiser's name or a dict of the
/// case file's `[method]` keys. `truth` (a pose) adds the TRE and projection error to the
/// result. `progress(event)` is called with a dict per level and per iteration; an exception
/// it raises stops the registration (within one batch of DRRs) and is raised. Ctrl-C
/// (`KeyboardInterrupt`) stops it as promptly and is raised.
/// Where a registration starts: six parameters or a 4x4 `world_from_ct`, or `"global"` /
/// `"multistart"` over `region` (a dict of the case file's `[start.region]` keys).
pub(crate) fn start_of(
    py: Python<'_>,
    v: &Volume,
    start: &Bound<'_, PyAny>,
    region: Option<&Bound<'_, PyAny>>,
) -> PyResult<Start> {
    Ok(match start.extract::<String>() {
        Ok(text) => match text.parse::<StartSearch>().map_err(value_error)? {
            StartSearch::Local => {
                return Err(PyValueError::new_err(
                    "start='local' needs a pose: give six parameters or a 4x4 world_from_ct",
                ))
            }
            search => Start::search_over(search, self::region(py, region)?)
                .expect("a search without a start"),
        },
        Err(_) if region.is_some() => {
            return Err(PyValueError::new_err(
                "region applies to a search without a start: give start=\"global\"",
            ))
        }
        Err(_) => Start::Pose(crate::pose::pose(py, v, start)?),
    })
}

#[pyfunction]
#[pyo3(signature = (volume, views, start, method=None, truth=None, progress=None, region=None))]
#[allow(
    clippy::too_many_arguments,
    reason = "the Python function's parameters, each a keyword of its signature"
)]
pub fn register(
    py: Python<'_>,
    volume: &Bound<'_, Volume>,
    views: Vec<Bound<'_, View>>,
    start: &Bound<'_, PyAny>,
    method: Option<&Bound<'_, PyAny>>,
    truth: Option<&Bound<'_, PyAny>>,
    progress: Option<&Bound<'_, PyAny>>,
    region: Option<&Bound<'_, PyAny>>,
) -> PyResult<Result> {
    let v = volume.get();
    let options = options(py, method)?;
    let start = start_of(py, v, start, region)?;
    let truth = truth.map(|t| crate::pose::pose(py, v, t)).transpose()?;
    let views: Vec<fluoreg::View> = views.iter().map(|view| view.get().view.clone()).collect();
    let mu = py.detach(|| v.mu());
    run(
        py,
        mu,
        crate::pose::placement(v),
        &views,
        &start,
        truth,
        &options,
        progress,
    )
}
