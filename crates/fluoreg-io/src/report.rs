//! The typed records of a result file (`result.json` of `fluoreg register` and `fluoreg demo`,
//! and the Python binding's `Result.to_dict()`): the conventions block, the views, the run
//! record and the truth scores. docs/result-json.md documents every field.

use fluoreg::eval::Score;
use fluoreg::IterationRecord;
use fluoreg::LevelSummary;
use fluoreg::{CArm, OptimizerChoice, Pose, PoseParams, RegistrationResult, View};
use nalgebra::{Matrix3x4, Matrix4};
use serde::Serialize;

/// A 4x4 matrix, row-major.
pub type Matrix4Rows = [[f64; 4]; 4];
/// A 3x4 matrix, row-major.
pub type Matrix3x4Rows = [[f64; 4]; 3];

/// The frames and units of every result file.
#[derive(Serialize)]
pub struct Conventions {
    world: &'static str,
    ct: &'static str,
    params: &'static str,
    params_user: &'static str,
    matrices: &'static str,
}

/// The one conventions block of demo and register.
pub const CONVENTIONS: Conventions = Conventions {
    world: "imaging system frame = patient LPS at the identity pose, mm; C-arm isocentre at the origin",
    ct: "the volume's own frame, LPS, mm (the CT file's; the phantom's has its grid centre at the origin)",
    params: "[tx, ty, tz] mm, [rx, ry, rz] deg; world_from_ct(x) = R (x - c) + c + t, R = Rx Ry Rz, c = rotation_centre_in_ct_mm",
    params_user: "the case file's convention: params minus isocentre_placement_mm (where the grid centre goes, relative to the isocentre)",
    matrices: "row-major nested arrays",
};

/// One view's geometry.
#[derive(Serialize)]
pub struct ViewRecord {
    name: String,
    width_px: usize,
    height_px: usize,
    pixel_spacing_mm: [f64; 2],
    projection_matrix: Matrix3x4Rows,
    weight: f64,
    /// The view's intensity model.
    intensity: fluoreg::IntensityModel,
    /// How the model was chosen (a case file's view: the key, the file's statement or the
    /// detection, and for a detection what the found pose showed).
    #[serde(skip_serializing_if = "Option::is_none")]
    intensity_reason: Option<String>,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    carm: Option<CArmRecord>,
}

/// A C-arm's settings, when the view was made from one.
#[derive(Serialize)]
struct CArmRecord {
    sid_mm: f64,
    sdd_mm: f64,
    primary_deg: f64,
    secondary_deg: f64,
}

impl ViewRecord {
    /// The record with how its intensity model was chosen.
    pub fn with_intensity_reason(mut self, reason: String) -> Self {
        self.intensity_reason = Some(reason);
        self
    }

    /// The record of a view, with its C-arm when known.
    pub fn new(view: &View, carm: Option<&CArm>) -> Self {
        Self {
            name: view.name.clone(),
            width_px: view.camera.width(),
            height_px: view.camera.height(),
            pixel_spacing_mm: view.camera.pixel_spacing_mm(),
            projection_matrix: matrix3x4(&view.camera.projection_matrix()),
            weight: view.weight,
            intensity: view.intensity,
            intensity_reason: None,
            carm: carm.map(|c| CArmRecord {
                sid_mm: c.sid_mm,
                sdd_mm: c.sdd_mm,
                primary_deg: c.primary_deg,
                secondary_deg: c.secondary_deg,
            }),
        }
    }
}

/// The scores of a run against a known truth.
#[derive(Clone, Serialize)]
pub struct TruthScore {
    /// Mean TRE at the start, mm.
    pub initial_tre_mm: f64,
    /// Mean over views, pixels.
    pub final_pe_px: f64,
    /// Mean TRE at the found pose, mm.
    pub final_tre_mm: f64,
    final_pe_px_per_view: Vec<f64>,
    final_rotation_error_deg: f64,
    final_translation_error_mm: f64,
}

impl TruthScore {
    /// From the scores of the start and of the found pose.
    pub fn new(initial: &Score, found: &Score) -> Self {
        Self {
            initial_tre_mm: initial.tre_mm,
            final_pe_px: found.mean_pe_px(),
            final_tre_mm: found.tre_mm,
            final_pe_px_per_view: found.pe_px.clone(),
            final_rotation_error_deg: found.rotation_error_deg,
            final_translation_error_mm: found.translation_error_mm,
        }
    }
}

/// One registration: the found pose, counts, timings, per-level figures and the history.
#[derive(Serialize)]
pub struct RunRecord<'a> {
    optimizer: OptimizerChoice,
    found_params: PoseParams,
    #[serde(skip_serializing_if = "Option::is_none")]
    found_params_user: Option<PoseParams>,
    found_world_from_ct: Matrix4Rows,
    final_cost: f64,
    drr_count: usize,
    cost_evaluations: usize,
    wall_s: f64,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    score: Option<TruthScore>,
    confidence: &'a fluoreg::Confidence,
    search: &'a fluoreg::SearchReport,
    /// The global search's candidates, choice, DRRs and time (a search without a start).
    #[serde(skip_serializing_if = "Option::is_none")]
    global: Option<&'a fluoreg::GlobalReport>,
    levels: &'a [LevelSummary],
    history: &'a [IterationRecord],
}

impl<'a> RunRecord<'a> {
    /// The record of `result`; `user` are the found parameters in the case convention,
    /// `score` the comparison with the truth when one is known.
    pub fn new(
        optimizer: OptimizerChoice,
        result: &'a RegistrationResult,
        user: Option<PoseParams>,
        score: Option<TruthScore>,
    ) -> Self {
        Self {
            optimizer,
            found_params: result.pose.params,
            found_params_user: user,
            found_world_from_ct: matrix4(&result.pose.world_from_ct_matrix()),
            final_cost: result.final_cost,
            drr_count: result.drr_count,
            cost_evaluations: result.cost_evaluations,
            wall_s: result.wall_s,
            score,
            confidence: &result.confidence,
            search: &result.search,
            global: result.global.as_ref(),
            levels: &result.levels,
            history: &result.history,
        }
    }
}

/// A pose as parameters and matrix.
#[derive(Serialize)]
pub struct PoseRecord {
    params: PoseParams,
    world_from_ct: Matrix4Rows,
}

impl PoseRecord {
    /// `params` (in the convention the file states) with the pose's matrix.
    pub fn new(params: PoseParams, pose: &Pose) -> Self {
        Self {
            params,
            world_from_ct: matrix4(&pose.world_from_ct_matrix()),
        }
    }
}

/// A 4x4 matrix as rows.
pub fn matrix4(m: &Matrix4<f64>) -> Matrix4Rows {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// A 3x4 matrix as rows.
pub fn matrix3x4(m: &Matrix3x4<f64>) -> Matrix3x4Rows {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrices_are_row_major() {
        let m = Matrix4::from_fn(|r, c| (r * 10 + c) as f64);
        assert_eq!(matrix4(&m)[1][3], 13.0);
        let p = Matrix3x4::from_fn(|r, c| (r * 10 + c) as f64);
        assert_eq!(matrix3x4(&p)[2][0], 20.0);
    }
}
