//! Case files (examples/case.toml) from Python: `load_case`, `register_case`.

use std::path::PathBuf;

use fluoreg::Start;
use fluoreg::{HuToMu, Pose, RegistrationOptions, VolumeValues};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::io_error;
use crate::register::{run, Result, View};
use crate::volume::Volume;

/// A case file loaded and checked as `fluoreg register` loads it: the volume (attenuation,
/// `values = "mu"`, the case's placement and region of interest applied), the views with
/// their images, the start, the truth if given, and the method settings.
#[pyclass(module = "fluoreg", frozen)]
pub struct Case {
    path: PathBuf,
    volume: Py<Volume>,
    views: Vec<fluoreg::View>,
    start: Start,
    truth: Option<Pose>,
    options: RegistrationOptions,
    placement: fluoreg::Placement,
}

#[pymethods]
impl Case {
    /// The case file.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// The attenuation volume (1/mm) in the CT file's frame.
    #[getter]
    fn volume(&self, py: Python<'_>) -> Py<Volume> {
        self.volume.clone_ref(py)
    }

    /// The views, images loaded.
    #[getter]
    fn views(&self) -> Vec<View> {
        self.views
            .iter()
            .map(|v| View { view: v.clone() })
            .collect()
    }

    /// The start `[tx, ty, tz, rx, ry, rz]` in the case's placement (the file's `[start]`),
    /// or the search's name (`"global"`, `"multistart"`) when the case has no start pose.
    #[getter]
    fn start(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        match &self.start {
            Start::Pose(pose) => Ok(self
                .placement
                .user_params(pose)
                .into_pyobject(py)?
                .into_any()
                .unbind()),
            search => Ok(search
                .search()
                .name()
                .into_pyobject(py)?
                .into_any()
                .unbind()),
        }
    }

    /// The truth in the case's placement, or `None`.
    #[getter]
    fn truth(&self) -> Option<[f64; 6]> {
        self.truth.map(|t| self.placement.user_params(&t))
    }

    /// The method settings as a dict of the `[method]` keys (every default filled in).
    #[getter]
    fn method<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&self.options)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        py.import("json")?.call_method1("loads", (text,))
    }

    fn __repr__(&self) -> String {
        format!(
            "Case({:?}, {} view(s))",
            self.path.display().to_string(),
            self.views.len()
        )
    }
}

/// Load and check a case file (TOML, examples/case.toml); errors name the file, the table
/// and the field, as `fluoreg register` says them.
#[pyfunction]
pub fn load_case(py: Python<'_>, path: PathBuf) -> PyResult<Case> {
    let case = py
        .detach(|| fluoreg_io::case::load_case(&path))
        .map_err(io_error)?;
    // The placement the six parameters of the case use (both are the same when the grid
    // centre is the CT origin).
    let centre_at_isocentre = case.placement == fluoreg::Placement::isocentre(&case.volume.grid);
    let volume = Volume::wrap(
        case.volume,
        VolumeValues::Mu,
        HuToMu::default(),
        centre_at_isocentre,
    );
    Ok(Case {
        path: case.path,
        volume: Py::new(py, volume)?,
        views: case.views,
        start: case.start,
        truth: case.truth,
        options: case.options,
        placement: case.placement,
    })
}

/// Register a case: `load_case(path)` (or a loaded `Case`) then `register` with its start,
/// method and truth, as `fluoreg register` does (`progress` as for `register`).
#[pyfunction]
#[pyo3(signature = (case, progress=None))]
pub fn register_case(
    py: Python<'_>,
    case: &Bound<'_, PyAny>,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<Result> {
    let loaded;
    let case: &Case = match case.cast::<Case>() {
        Ok(c) => c.get(),
        Err(_) => {
            loaded = load_case(py, case.extract::<PathBuf>()?)?;
            &loaded
        }
    };
    let mu = case.volume.bind(py).get().mu();
    run(
        py,
        mu,
        case.placement,
        &case.views,
        &case.start,
        case.truth,
        &case.options,
        progress,
    )
}
