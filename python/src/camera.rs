//! `Camera` (a calibrated X-ray view's pinhole model) and `CArm` (fluoreg's C-arm builder).

use numpy::{PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::arrays::{float_array, matrix_rows, matrix_to_numpy};
use crate::value_error;

/// A pinhole X-ray camera in the world frame (mm): the source, the detector's pixels and the
/// projection `P = K [R | t]` from world points to homogeneous pixels (column, row; integers
/// are pixel centres). Make one with `CArm(...).camera()`, `Camera.from_projection_matrix` or
/// `Camera.from_positioner`.
#[pyclass(module = "fluoreg", frozen)]
#[derive(Clone)]
pub struct Camera {
    pub(crate) camera: fluoreg::Camera,
}

/// A pixel spacing given as one number or `(between columns, between rows)`.
#[derive(FromPyObject)]
pub(crate) enum Spacing {
    One(f64),
    Two((f64, f64)),
}

impl Spacing {
    fn pair(&self) -> [f64; 2] {
        match *self {
            Spacing::One(s) => [s, s],
            Spacing::Two((a, b)) => [a, b],
        }
    }
}

#[pymethods]
impl Camera {
    /// A camera from any 3x4 projection matrix (world mm to homogeneous pixels), decomposed by
    /// RQ; the sign puts the world origin (the isocentre) in front of the source.
    #[staticmethod]
    fn from_projection_matrix(
        py: Python<'_>,
        p: &Bound<'_, PyAny>,
        width: usize,
        height: usize,
        pixel_spacing_mm: Spacing,
    ) -> PyResult<Self> {
        let v = matrix_rows(py, "projection matrix", p, 3, 4)?;
        let p = nalgebra::Matrix3x4::from_row_slice(&v);
        fluoreg::Camera::from_projection_matrix(&p, width, height, pixel_spacing_mm.pair())
            .map(|camera| Self { camera })
            .map_err(value_error)
    }

    /// A camera from DICOM's C-arm geometry (docs/carm-geometry.md): DistanceSourceToPatient
    /// and DistanceSourceToDetector in mm, the detector's primary (LAO positive) and secondary
    /// (cranial positive) angles in degrees, the image heads-up as a radiograph is viewed.
    #[staticmethod]
    fn from_positioner(
        source_to_patient_mm: f64,
        source_to_detector_mm: f64,
        primary_deg: f64,
        secondary_deg: f64,
        width: usize,
        height: usize,
        pixel_spacing_mm: Spacing,
    ) -> PyResult<Self> {
        let positioner = fluoreg::Positioner {
            source_to_isocentre_mm: source_to_patient_mm,
            source_to_detector_mm,
            primary_deg,
            secondary_deg,
            width,
            height,
            pixel_spacing_mm: pixel_spacing_mm.pair(),
            orientation: None,
        };
        positioner
            .camera()
            .map(|camera| Self { camera })
            .map_err(value_error)
    }

    /// Detector columns.
    #[getter]
    fn width(&self) -> usize {
        self.camera.width()
    }

    /// Detector rows.
    #[getter]
    fn height(&self) -> usize {
        self.camera.height()
    }

    /// `(between columns, between rows)`, mm.
    #[getter]
    fn pixel_spacing_mm(&self) -> (f64, f64) {
        let [a, b] = self.camera.pixel_spacing_mm();
        (a, b)
    }

    /// Source-to-detector distance along the principal ray, mm.
    #[getter]
    fn sdd_mm(&self) -> f64 {
        self.camera.sdd_mm()
    }

    /// The X-ray source in the world, mm.
    #[getter]
    fn source_mm(&self) -> (f64, f64, f64) {
        let s = self.camera.source_in_world();
        (s.x, s.y, s.z)
    }

    /// The 3x4 projection matrix `P = K [R | t]`.
    #[getter]
    fn projection_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let p = self.camera.projection_matrix();
        matrix_to_numpy(py, 3, 4, |r, c| p[(r, c)])
    }

    /// The pixels `(column, row)` of world points (`N x 3`, mm) as `N x 2`; NaN for a point
    /// not in front of the source.
    fn project<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let a = float_array::<f64>(py, points)?;
        let shape = a.shape().to_vec();
        if shape.len() != 2 || shape[1] != 3 {
            return Err(PyValueError::new_err(format!(
                "invalid points: expected an N x 3 array of world points, got shape {shape:?}"
            )));
        }
        let v = a.readonly().as_slice()?.to_vec();
        let px: Vec<[f64; 2]> = v
            .chunks(3)
            .map(|p| {
                self.camera
                    .project(&nalgebra::Point3::new(p[0], p[1], p[2]))
                    .map_or([f64::NAN; 2], |q| [q.x, q.y])
            })
            .collect();
        Ok(matrix_to_numpy(py, px.len(), 2, |r, c| px[r][c]))
    }

    fn __repr__(&self) -> String {
        let s = self.source_mm();
        format!(
            "Camera({} x {} px of {:?} mm, source at ({:.1}, {:.1}, {:.1}) mm, SDD {:.1} mm)",
            self.width(),
            self.height(),
            self.pixel_spacing_mm(),
            s.0,
            s.1,
            s.2,
            self.sdd_mm()
        )
    }
}

/// fluoreg's C-arm (the `[view.carm]` of a case file, `fluoreg drr`'s flags): the source
/// `sid_mm` from the isocentre, the detector `sdd_mm` from the source, `width x height`
/// pixels of `pixel_mm`; the primary angle turns the source towards the patient's left (+x),
/// the secondary towards the head (+z), both degrees.
#[pyclass(module = "fluoreg", get_all, frozen)]
#[derive(Clone)]
pub struct CArm {
    sid_mm: f64,
    sdd_mm: f64,
    width: usize,
    height: usize,
    pixel_mm: f64,
    primary_deg: f64,
    secondary_deg: f64,
    principal_point_px: Option<(f64, f64)>,
}

#[pymethods]
impl CArm {
    #[new]
    #[pyo3(signature = (sid_mm, sdd_mm, width, height, pixel_mm, primary_deg=0.0, secondary_deg=0.0, principal_point_px=None))]
    #[allow(
        clippy::too_many_arguments,
        reason = "the Python constructor takes the C-arm's keywords one by one"
    )]
    fn new(
        sid_mm: f64,
        sdd_mm: f64,
        width: usize,
        height: usize,
        pixel_mm: f64,
        primary_deg: f64,
        secondary_deg: f64,
        principal_point_px: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        let carm = Self {
            sid_mm,
            sdd_mm,
            width,
            height,
            pixel_mm,
            primary_deg,
            secondary_deg,
            principal_point_px,
        };
        carm.camera()?;
        Ok(carm)
    }

    /// The camera of this C-arm position.
    fn camera(&self) -> PyResult<Camera> {
        let mut carm = fluoreg::CArm::new(
            self.sid_mm,
            self.sdd_mm,
            self.width,
            self.height,
            self.pixel_mm,
        )
        .with_angles(self.primary_deg, self.secondary_deg);
        carm.principal_point_px = self.principal_point_px.map(|(u, v)| [u, v]);
        carm.camera()
            .map(|camera| Camera { camera })
            .map_err(value_error)
    }

    fn __repr__(&self) -> String {
        format!(
            "CArm(sid_mm={}, sdd_mm={}, width={}, height={}, pixel_mm={}, primary_deg={}, secondary_deg={})",
            self.sid_mm, self.sdd_mm, self.width, self.height, self.pixel_mm, self.primary_deg, self.secondary_deg
        )
    }
}

/// A `Camera` or a `CArm` (whose camera is taken).
pub(crate) fn camera_of(obj: &Bound<'_, PyAny>) -> PyResult<fluoreg::Camera> {
    if let Ok(c) = obj.cast::<Camera>() {
        return Ok(c.get().camera.clone());
    }
    if let Ok(c) = obj.cast::<CArm>() {
        return Ok(c.get().camera()?.camera);
    }
    Err(PyTypeError::new_err(format!(
        "invalid camera: expected a fluoreg.Camera or fluoreg.CArm, got {}",
        obj.get_type().name()?
    )))
}
