//! Poses between Python and fluoreg: the two forms of a pose (six parameters or a 4x4
//! `world_from_ct`), and the volume's placement.

use fluoreg::{Pose, PoseParams};
use nalgebra::Matrix4;
use numpy::{PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::arrays::float_array;
use crate::value_error;
use crate::volume::Volume;

/// A pose as Python gives it: six parameters `[tx, ty, tz, rx, ry, rz]` (mm, degrees; the
/// volume's placement applied, as the case file's `start`) or a 4x4 `world_from_ct` matrix.
pub(crate) fn pose(py: Python<'_>, volume: &Volume, obj: &Bound<'_, PyAny>) -> PyResult<Pose> {
    let a = float_array::<f64>(py, obj)?;
    let v = a.readonly().as_slice()?.to_vec();
    let placement = placement(volume);
    match a.shape() {
        [6] => {
            let p: PoseParams = std::array::from_fn(|i| v[i]);
            if let Some(i) = p.iter().position(|x| !x.is_finite()) {
                return Err(PyValueError::new_err(format!(
                    "invalid pose[{i}]: expected a finite number, got {}",
                    p[i]
                )));
            }
            Ok(placement.pose(p))
        }
        [4, 4] => {
            Pose::from_world_from_ct_matrix(&Matrix4::from_row_slice(&v), placement.centre_in_ct)
                .map_err(value_error)
        }
        shape => Err(PyValueError::new_err(format!(
            "invalid pose: expected six parameters [tx, ty, tz, rx, ry, rz] (mm, degrees) or a \
             4x4 world_from_ct matrix, got shape {shape:?}"
        ))),
    }
}

/// The volume's placement (where the six parameters put it).
pub(crate) fn placement(volume: &Volume) -> fluoreg::Placement {
    fluoreg::Placement::new(&volume.data.grid, volume.centre_at_isocentre)
}
