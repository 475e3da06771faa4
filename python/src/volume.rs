//! `Volume`: a CT (or any scalar volume) with its grid, and the readers.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

use fluoreg::{Grid3, HuToMu, Image2, Renderer, RendererChoice, VolumeValues};
use nalgebra::{Matrix3, Vector3};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::{io_error, value_error};

/// A renderer built once per volume and kind, shared by every DRR of it.
pub(crate) type SharedRenderer = Arc<dyn Renderer>;

/// A volume on its grid (LPS, mm), with how its values become attenuation.
///
/// `array` is `[k, j, i]` (z slowest, as SimpleITK's `GetArrayFromImage`), read-only and
/// without a copy. `values` is `"hu"` (converted with `mu_water`, `min_hu`) or `"mu"` (1/mm);
/// `centre_at_isocentre` says where the six pose parameters put the volume (the case file's
/// `[volume]` keys of the same names).
#[pyclass(module = "fluoreg", frozen)]
pub struct Volume {
    pub(crate) data: Arc<fluoreg::Volume<f32>>,
    pub(crate) values: VolumeValues,
    pub(crate) conversion: HuToMu,
    pub(crate) centre_at_isocentre: bool,
    mu: OnceLock<Arc<fluoreg::Volume<f32>>>,
    renderers: Mutex<Vec<(RendererChoice, SharedRenderer)>>,
}

impl Volume {
    /// A volume of the given values and conversion.
    pub(crate) fn wrap(
        data: fluoreg::Volume<f32>,
        values: VolumeValues,
        conversion: HuToMu,
        centre_at_isocentre: bool,
    ) -> Self {
        Self {
            data: Arc::new(data),
            values,
            conversion,
            centre_at_isocentre,
            mu: OnceLock::new(),
            renderers: Mutex::new(Vec::new()),
        }
    }

    /// The attenuation volume (1/mm), converted once.
    pub(crate) fn mu(&self) -> Arc<fluoreg::Volume<f32>> {
        self.mu
            .get_or_init(|| match self.values {
                // Attenuation already: shared, not copied.
                VolumeValues::Mu => self.data.clone(),
                _ => Arc::new(self.values.to_mu((*self.data).clone(), &self.conversion)),
            })
            .clone()
    }

    /// The renderer of this volume, built on first use (called without the GIL).
    pub(crate) fn renderer(&self, choice: RendererChoice) -> fluoreg::Result<SharedRenderer> {
        let mut cache = self.renderers.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((_, r)) = cache.iter().find(|(c, _)| *c == choice) {
            return Ok(r.clone());
        }
        let mu = self.mu();
        let r: SharedRenderer = Arc::from(choice.build(&mu, None)?);
        cache.push((choice, r.clone()));
        Ok(r)
    }
}

/// The values and conversion from their Python keywords (`mu_water = None`: the library's
/// default, 0.02 /mm).
pub(crate) fn conversion(
    values: &str,
    mu_water: Option<f64>,
    min_hu: Option<f64>,
) -> PyResult<(VolumeValues, HuToMu)> {
    let values: VolumeValues = values.parse().map_err(value_error)?;
    let mu_water = mu_water.unwrap_or(f64::from(HuToMu::default().mu_water));
    let conversion = HuToMu::new(mu_water, min_hu).map_err(value_error)?;
    Ok((values, conversion))
}

#[pymethods]
impl Volume {
    /// A volume from a `[k, j, i]` array (copied once into the volume), its spacing and origin
    /// `(x, y, z)` mm and its direction (3x3, columns the i, j, k axes in LPS).
    #[new]
    #[pyo3(signature = (array, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), direction=None, *, values="hu", mu_water=None, min_hu=None, centre_at_isocentre=true))]
    #[allow(
        clippy::too_many_arguments,
        reason = "the Python constructor takes the volume's keywords one by one"
    )]
    fn new(
        py: Python<'_>,
        array: &Bound<'_, PyAny>,
        spacing: (f64, f64, f64),
        origin: (f64, f64, f64),
        direction: Option<&Bound<'_, PyAny>>,
        values: &str,
        mu_water: Option<f64>,
        min_hu: Option<f64>,
        centre_at_isocentre: bool,
    ) -> PyResult<Self> {
        let (values, conversion) = conversion(values, mu_water, min_hu)?;
        let array = crate::arrays::float_array::<f32>(py, array)?;
        let array = array.cast::<PyArray3<f32>>().map_err(|_| {
            PyValueError::new_err(format!(
                "invalid array: expected a 3D array [k, j, i], got {} dimension(s)",
                array.ndim()
            ))
        })?;
        let shape = array.shape();
        let dims = [shape[2], shape[1], shape[0]];
        let direction = match direction {
            None => Matrix3::identity(),
            Some(d) => crate::arrays::matrix3(py, "direction", d)?,
        };
        let data = array.readonly().as_slice()?.to_vec();
        let grid = Grid3::new(
            dims,
            Vector3::new(spacing.0, spacing.1, spacing.2),
            Vector3::new(origin.0, origin.1, origin.2),
            direction,
        )
        .map_err(value_error)?;
        let volume = fluoreg::Volume::new(grid, data).map_err(value_error)?;
        volume.check_finite().map_err(value_error)?;
        Ok(Self::wrap(volume, values, conversion, centre_at_isocentre))
    }

    /// The same as the constructor: `Volume.from_array(array, spacing, origin, direction, ...)`.
    #[classmethod]
    #[pyo3(signature = (*args, **kwargs))]
    fn from_array<'py>(
        cls: &Bound<'py, pyo3::types::PyType>,
        args: &Bound<'py, pyo3::types::PyTuple>,
        kwargs: Option<&Bound<'py, pyo3::types::PyDict>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        cls.call(args, kwargs)
    }

    /// The values, `[k, j, i]` (float32), read-only, sharing the volume's memory.
    #[getter]
    fn array<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let v = &slf.get().data;
        let [ni, nj, nk] = v.grid.dims;
        crate::arrays::shared_view(slf.as_any(), &v.data, [nk, nj, ni])
    }

    /// `(k, j, i)` voxels, as numpy's shape.
    #[getter]
    fn shape(&self) -> (usize, usize, usize) {
        let [ni, nj, nk] = self.data.grid.dims;
        (nk, nj, ni)
    }

    /// Voxel spacing `(x, y, z)` (along i, j, k), mm.
    #[getter]
    fn spacing(&self) -> (f64, f64, f64) {
        let s = self.data.grid.spacing_mm;
        (s.x, s.y, s.z)
    }

    /// The centre of voxel (0, 0, 0), LPS, mm.
    #[getter]
    fn origin(&self) -> (f64, f64, f64) {
        let o = self.data.grid.origin_mm;
        (o.x, o.y, o.z)
    }

    /// 3x3, columns the directions of the i, j, k axes in LPS (as SimpleITK's `GetDirection`
    /// read row by row).
    #[getter]
    fn direction<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let d = &self.data.grid.direction;
        crate::arrays::matrix_to_numpy(py, 3, 3, |r, c| d[(r, c)])
    }

    /// `"hu"` or `"mu"`.
    #[getter]
    fn values(&self) -> &'static str {
        self.values.name()
    }

    /// Attenuation of water, 1/mm (used when `values` is `"hu"`).
    #[getter]
    fn mu_water(&self) -> f64 {
        f64::from(self.conversion.mu_water)
    }

    /// HU at or below this are air (`None`: none clipped).
    #[getter]
    fn min_hu(&self) -> Option<f64> {
        self.conversion.min_hu.map(f64::from)
    }

    /// Whether the zero pose puts the grid centre on the isocentre (else the CT file's own
    /// coordinates are world coordinates).
    #[getter]
    fn centre_at_isocentre(&self) -> bool {
        self.centre_at_isocentre
    }

    /// The centre of the grid (the rotation centre of every pose), LPS, mm.
    #[getter]
    fn centre(&self) -> (f64, f64, f64) {
        let c = self.data.grid.centre_in_ct();
        (c.x, c.y, c.z)
    }

    /// Write the volume (its values as they are) as `.nrrd`, `.mha` or `.nii`/`.nii.gz`,
    /// atomically.
    fn write(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let name = path.to_string_lossy().to_ascii_lowercase();
        let data = self.data.clone();
        py.detach(|| {
            if name.ends_with(".nrrd") {
                fluoreg_io::write_nrrd_volume(&path, &data)
            } else if name.ends_with(".mha") {
                fluoreg_io::write_mha_volume(&path, &data)
            } else if name.ends_with(".nii") || name.ends_with(".nii.gz") {
                fluoreg_io::write_nifti(&path, &data)
            } else {
                Err(fluoreg_io::IoError::format(
                    &path,
                    "file name: expected .nrrd, .mha, .nii or .nii.gz",
                ))
            }
        })
        .map_err(io_error)
    }

    fn __repr__(&self) -> String {
        let g = &self.data.grid;
        format!(
            "Volume(shape=(k={}, j={}, i={}), spacing={:?} mm, origin={:?} mm, values={:?})",
            g.dims[2],
            g.dims[1],
            g.dims[0],
            self.spacing(),
            self.origin(),
            self.values.name()
        )
    }
}

/// Read a volume: NIfTI, MetaImage, NRRD or a DICOM series folder (`series_uid` picks one),
/// in LPS. `values`, `mu_water`, `min_hu` and `centre_at_isocentre` as the case file's
/// `[volume]` keys.
#[pyfunction]
#[pyo3(signature = (path, series_uid=None, *, values="hu", mu_water=None, min_hu=None, centre_at_isocentre=true))]
pub fn read_volume(
    py: Python<'_>,
    path: PathBuf,
    series_uid: Option<String>,
    values: &str,
    mu_water: Option<f64>,
    min_hu: Option<f64>,
    centre_at_isocentre: bool,
) -> PyResult<Volume> {
    let (values, conversion) = conversion(values, mu_water, min_hu)?;
    let data = py
        .detach(|| fluoreg_io::read_volume(&path, series_uid.as_deref()))
        .map_err(io_error)?;
    Ok(Volume::wrap(data, values, conversion, centre_at_isocentre))
}

/// An image `[row, column]` and its pixel spacing `(between columns, between rows)`, if known.
type ImageAndSpacing<'py> = (Bound<'py, PyArray2<f32>>, Option<(f64, f64)>);

/// Read an X-ray image (PNG, TIFF, DICOM frame `frame`, 2D MetaImage): `(array [row,
/// column] float32, pixel_spacing_mm or None)`; the spacing `(between columns, between rows)`
/// when the file records it.
#[pyfunction]
#[pyo3(signature = (path, frame=0))]
pub fn read_image<'py>(
    py: Python<'py>,
    path: PathBuf,
    frame: u32,
) -> PyResult<ImageAndSpacing<'py>> {
    let x = py
        .detach(|| fluoreg_io::read_image(&path, frame))
        .map_err(io_error)?;
    let spacing = x.pixel_spacing_mm.map(|[a, b]| (a, b));
    Ok((image_to_numpy(py, x.image)?, spacing))
}

/// An image as a `[row, column]` array, without a copy.
pub(crate) fn image_to_numpy(
    py: Python<'_>,
    image: Image2<f32>,
) -> PyResult<Bound<'_, PyArray2<f32>>> {
    let (w, h) = (image.width, image.height);
    PyArray1::from_vec(py, image.data).reshape([h, w])
}

/// The built-in head phantom (`values = "mu"`, 1/mm; grid centre at the CT origin):
/// `dims` voxels per axis of `voxel_mm`, vessel trees from `seed`. The defaults are the
/// library's (`PhantomOptions`), which `fluoreg demo` uses.
#[pyfunction]
#[pyo3(signature = (seed=None, dims=None, voxel_mm=None))]
pub fn phantom(
    py: Python<'_>,
    seed: Option<u64>,
    dims: Option<(usize, usize, usize)>,
    voxel_mm: Option<f64>,
) -> PyResult<Volume> {
    let mut options = fluoreg::PhantomOptions::default();
    if let Some(s) = seed {
        options.seed = s;
    }
    if let Some((i, j, k)) = dims {
        options.dims = [i, j, k];
    }
    if let Some(v) = voxel_mm {
        options.voxel_mm = v;
    }
    let data = py
        .detach(|| fluoreg::head_phantom(&options))
        .map_err(value_error)?;
    Ok(Volume::wrap(
        data,
        VolumeValues::Mu,
        HuToMu::default(),
        true,
    ))
}
