//! `drr`: one DRR, as `fluoreg drr` renders it; `time_drr`: the Rust call alone, timed.

use std::time::Instant;

use fluoreg::{render, DrrValue, RendererChoice};
use numpy::PyArray2;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::camera::camera_of;
use crate::value_error;
use crate::volume::{image_to_numpy, Volume};

/// What a DRR's pixels hold: the line integral, or `i0 exp(-L)`.
fn drr_value(intensity_i0: Option<f32>) -> PyResult<DrrValue> {
    match intensity_i0 {
        None => Ok(DrrValue::LineIntegral),
        Some(i0) if i0.is_finite() && i0 > 0.0 => Ok(DrrValue::Intensity { i0 }),
        Some(i0) => Err(PyValueError::new_err(format!(
            "invalid intensity_i0: expected a finite intensity > 0, got {i0}"
        ))),
    }
}

/// A DRR of `volume` seen by `camera` (a `Camera` or a `CArm`) at `pose` (six parameters or a
/// 4x4 `world_from_ct`): `[row, column]` float32 line integrals of mu (or `intensity_i0 *
/// exp(-L)`). `renderer` is `"siddon"` (exact) or `"trilinear"`; the renderer is built once
/// per volume and reused.
#[pyfunction]
#[pyo3(signature = (volume, camera, pose, renderer="siddon", intensity_i0=None))]
pub fn drr<'py>(
    py: Python<'py>,
    volume: &Bound<'py, Volume>,
    camera: &Bound<'py, PyAny>,
    pose: &Bound<'py, PyAny>,
    renderer: &str,
    intensity_i0: Option<f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let volume = volume.get();
    let choice: RendererChoice = renderer.parse().map_err(value_error)?;
    let camera = camera_of(camera)?;
    let pose = crate::pose::pose(py, volume, pose)?;
    let value = drr_value(intensity_i0)?;
    let image = py.detach(|| -> fluoreg::Result<_> {
        let renderer = volume.renderer(choice)?;
        Ok(render(
            renderer.as_ref(),
            &camera,
            &pose.world_from_ct(),
            value,
        ))
    });
    image_to_numpy(py, image.map_err(value_error)?)
}

/// The seconds of `repeats` renderings of the DRR that `drr` makes, timed inside Rust (the
/// renderer built first, outside the timing): the Rust call without Python, to measure what
/// the binding adds (python/bench/drr_overhead.py).
#[pyfunction]
#[pyo3(signature = (volume, camera, pose, renderer="siddon", repeats=10))]
pub fn time_drr(
    py: Python<'_>,
    volume: &Bound<'_, Volume>,
    camera: &Bound<'_, PyAny>,
    pose: &Bound<'_, PyAny>,
    renderer: &str,
    repeats: usize,
) -> PyResult<Vec<f64>> {
    let volume = volume.get();
    let choice: RendererChoice = renderer.parse().map_err(value_error)?;
    let camera = camera_of(camera)?;
    let world_from_ct = crate::pose::pose(py, volume, pose)?.world_from_ct();
    py.detach(|| -> fluoreg::Result<Vec<f64>> {
        let renderer = volume.renderer(choice)?;
        Ok((0..repeats)
            .map(|_| {
                let started = Instant::now();
                let image = render(
                    renderer.as_ref(),
                    &camera,
                    &world_from_ct,
                    DrrValue::LineIntegral,
                );
                let s = started.elapsed().as_secs_f64();
                drop(image);
                s
            })
            .collect())
    })
    .map_err(value_error)
}
