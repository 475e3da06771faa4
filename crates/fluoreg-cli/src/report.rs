//! Turning library values into JSON for result files.

use std::path::Path;

use fluoreg::viz::edge_overlay;
use fluoreg::{render, DrrValue, Pose, RegistrationResult, Renderer, View};
use nalgebra::{Matrix3x4, Matrix4};
use serde_json::{json, Value};

/// A view's pictures in `out`: `target_NAME.png`, and for each labelled pose its DRR
/// (`drr_NAME_LABEL.png`) and an overlay of the DRR's edges in its colour on the target
/// (`overlay_NAME_LABEL.png`).
pub fn write_view_pictures(
    out: &Path,
    renderer: &dyn Renderer,
    view: &View,
    poses: &[(&str, Pose, [u8; 3])],
) -> Result<(), fluoreg_io::IoError> {
    let name = &view.name;
    fluoreg_io::write_preview_png(&out.join(format!("target_{name}.png")), &view.image)?;
    for (label, pose, colour) in poses {
        let drr = render(
            renderer,
            &view.camera,
            &pose.world_from_ct(),
            DrrValue::LineIntegral,
        );
        fluoreg_io::write_preview_png(&out.join(format!("drr_{name}_{label}.png")), &drr)?;
        fluoreg_io::write_png_rgb(
            &out.join(format!("overlay_{name}_{label}.png")),
            &edge_overlay(&view.image, &drr, *colour),
        )?;
    }
    Ok(())
}

/// A registration's result: found pose (library parameters and `world_from_ct`), final cost,
/// counts, timings, one entry per level and the per-iteration history.
pub fn registration_json(res: &RegistrationResult) -> Value {
    json!({
        "found_params": res.pose.params,
        "found_world_from_ct": matrix4(&res.pose.world_from_ct_matrix()),
        "final_cost": res.final_cost,
        "drr_count": res.drr_count,
        "cost_evaluations": res.cost_evaluations,
        "wall_s": res.wall_s,
        "levels": res.levels.iter().map(|l| json!({
            "level": l.level,
            "detector_px": [l.detector.0, l.detector.1],
            "voxel_mm": l.voxel_mm,
            "iterations": l.iterations,
            "drr_count": l.drr_count,
            "wall_s": l.wall_s,
        })).collect::<Vec<_>>(),
        "history": res.history.iter().map(|h| json!({
            "level": h.level,
            "iteration": h.iteration,
            "cost": h.cost,
            "params": h.params,
            "scale": h.scale,
            "evaluations": h.evaluations,
        })).collect::<Vec<_>>(),
    })
}

/// A 4x4 matrix as row-major nested arrays.
pub fn matrix4(m: &Matrix4<f64>) -> Value {
    json!((0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<_>>())
        .collect::<Vec<_>>())
}

/// A 3x4 matrix as row-major nested arrays.
pub fn matrix3x4(m: &Matrix3x4<f64>) -> Value {
    json!((0..3)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<_>>())
        .collect::<Vec<_>>())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrices_are_row_major() {
        let m = Matrix4::from_fn(|r, c| (r * 10 + c) as f64);
        assert_eq!(matrix4(&m)[1][3], json!(13.0));
        let p = Matrix3x4::from_fn(|r, c| (r * 10 + c) as f64);
        assert_eq!(matrix3x4(&p)[2][0], json!(20.0));
    }
}
