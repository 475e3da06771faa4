//! The Python module `fluoreg`: volumes, cameras, DRRs and registrations from Python, with the
//! command line's frames, units, defaults and messages.
//!
//! Arrays use SimpleITK's index order: a volume is `[k, j, i]` (z slowest), an image
//! `[row, column]`. Frames are fluoreg's (docs/result-json.md, `conventions`): the CT frame is
//! the volume file's LPS frame, the world is the C-arm's; millimetres and degrees throughout.
//! Every computation releases the GIL.

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;

mod arrays;
mod camera;
mod case;
mod drr;
mod pose;
mod register;
mod track;
mod volume;

/// A library error (a bad value: the message names the field) as `ValueError`.
pub(crate) fn value_error(e: fluoreg::Error) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A file error as `OSError` (`FileNotFoundError` when the file is missing), with the CLI's
/// message naming the file and the field.
pub(crate) fn io_error(e: fluoreg_io::IoError) -> PyErr {
    let missing = |e: &fluoreg_io::IoError| {
        matches!(e, fluoreg_io::IoError::Io { error, .. }
            if error.kind() == std::io::ErrorKind::NotFound)
    };
    let not_found = match &e {
        fluoreg_io::IoError::Named { error, .. } => missing(error),
        other => missing(other),
    };
    if not_found {
        PyFileNotFoundError::new_err(e.to_string())
    } else {
        PyOSError::new_err(e.to_string())
    }
}

/// Run `work` without the GIL under a [`fluoreg::Cancel`] token that polls Python's signals
/// (so that Ctrl-C, `KeyboardInterrupt`, stops it within one batch of DRRs) and that `work`
/// may cancel itself (a progress callback that raised). Returns `work`'s value, or the
/// interrupt that stopped it.
pub(crate) fn interruptible<T: Send>(
    py: Python<'_>,
    work: impl FnOnce(&fluoreg::Cancel) -> T + Send,
) -> PyResult<T> {
    let interrupt: std::sync::Arc<std::sync::Mutex<Option<PyErr>>> = Default::default();
    let seen = interrupt.clone();
    let token = fluoreg::Cancel::with_poll(move || {
        // Signals are handled on the main thread only; elsewhere this asks nothing.
        match Python::attach(|py| py.check_signals()) {
            Ok(()) => false,
            Err(e) => {
                *seen.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                true
            }
        }
    });
    let value = py.detach(|| token.run(|| work(&token)));
    let raised = interrupt.lock().unwrap_or_else(|p| p.into_inner()).take();
    match raised {
        Some(e) => Err(e),
        None => Ok(value),
    }
}

/// The `fluoreg` module.
#[pymodule]
#[pyo3(name = "fluoreg")]
fn fluoreg_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<volume::Volume>()?;
    m.add_class::<camera::Camera>()?;
    m.add_class::<camera::CArm>()?;
    m.add_class::<register::View>()?;
    m.add_class::<register::Result>()?;
    m.add_class::<case::Case>()?;
    m.add_class::<track::Tracker>()?;
    m.add_function(wrap_pyfunction!(volume::read_volume, m)?)?;
    m.add_function(wrap_pyfunction!(volume::read_image, m)?)?;
    m.add_function(wrap_pyfunction!(volume::phantom, m)?)?;
    m.add_function(wrap_pyfunction!(drr::drr, m)?)?;
    m.add_function(wrap_pyfunction!(drr::time_drr, m)?)?;
    m.add_function(wrap_pyfunction!(register::register, m)?)?;
    m.add_function(wrap_pyfunction!(case::load_case, m)?)?;
    m.add_function(wrap_pyfunction!(case::register_case, m)?)?;
    Ok(())
}
