//! Arrays between Python and fluoreg: numpy conversion, and the module's one `unsafe`, a
//! read-only view of a volume's memory.

use nalgebra::Matrix3;
use numpy::{Element, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// `numpy.ascontiguousarray(obj, dtype)`: any array-like as a C-ordered array of `T` (no copy
/// when it already is one).
pub(crate) fn float_array<'py, T: Element>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let np = py.import("numpy")?;
    let dtype = numpy::dtype::<T>(py);
    let array = np
        .call_method1("ascontiguousarray", (obj, dtype))
        .map_err(|e| PyValueError::new_err(format!("expected a numeric array: {e}")))?;
    Ok(array.cast_into::<PyArrayDyn<T>>()?)
}

/// The entries, row by row, of a `rows x cols` matrix given as any array-like; another shape
/// is an error naming `name`.
pub(crate) fn matrix_rows(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
    rows: usize,
    cols: usize,
) -> PyResult<Vec<f64>> {
    let a = float_array::<f64>(py, obj)?;
    if a.shape() != [rows, cols] {
        return Err(PyValueError::new_err(format!(
            "invalid {name}: expected a {rows}x{cols} matrix, got shape {:?}",
            a.shape()
        )));
    }
    Ok(a.readonly().as_slice()?.to_vec())
}

/// A 3x3 matrix from any array-like.
pub(crate) fn matrix3(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
) -> PyResult<Matrix3<f64>> {
    Ok(Matrix3::from_row_slice(&matrix_rows(py, name, obj, 3, 3)?))
}

/// A `rows x cols` float64 array of `f(r, c)`.
pub(crate) fn matrix_to_numpy(
    py: Python<'_>,
    rows: usize,
    cols: usize,
    f: impl Fn(usize, usize) -> f64,
) -> Bound<'_, PyArray2<f64>> {
    let data: Vec<Vec<f64>> = (0..rows)
        .map(|r| (0..cols).map(|c| f(r, c)).collect())
        .collect();
    PyArray2::from_vec2(py, &data).expect("rows of equal length")
}

/// A read-only `[k, j, i]` array over `data`, kept alive by `owner` (the `Volume` holding it).
pub(crate) fn shared_view<'py>(
    owner: &Bound<'py, PyAny>,
    data: &[f32],
    shape: [usize; 3],
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let view = numpy::ndarray::ArrayView3::from_shape(shape, data)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    // SAFETY: `data` is the `Vec` inside the `Arc<fluoreg::Volume>` of a frozen `Volume`,
    // which is never mutated nor replaced after construction, so the memory stays valid and
    // unchanged for as long as `owner` lives; numpy keeps `owner` as the array's base object.
    // The array is made read-only below, so Python cannot write through it either.
    #[allow(
        unsafe_code,
        reason = "a zero-copy, read-only numpy view of a frozen volume"
    )]
    let array = unsafe { PyArray3::borrow_from_array(&view, owner.clone()) };
    let kwargs = PyDict::new(owner.py());
    kwargs.set_item("write", false)?;
    array.call_method("setflags", (), Some(&kwargs))?;
    Ok(array)
}
