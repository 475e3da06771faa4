//! The result files: typed records of `result.json` (demo and register share the conventions
//! block and the run record; docs/result-json.md documents every field), and the pictures.

use std::path::{Path, PathBuf};

use fluoreg::eval::Score;
use fluoreg::optim::IterationRecord;
use fluoreg::register::LevelSummary;
use fluoreg::viz::edge_overlay;
use fluoreg::{
    render, CArm, Camera, DrrValue, Image2, OptimizerChoice, Pose, PoseParams, RegistrationResult,
    Renderer, View,
};
use fluoreg_io::{DetectorPlacement, IoError};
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
    /// The record of a view, with its C-arm when known.
    pub fn new(view: &View, carm: Option<&CArm>) -> Self {
        Self {
            name: view.name.clone(),
            width_px: view.camera.width(),
            height_px: view.camera.height(),
            pixel_spacing_mm: view.camera.pixel_spacing_mm(),
            projection_matrix: matrix3x4(&view.camera.projection_matrix()),
            weight: view.weight,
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
    confidence: &'a fluoreg::confidence::Confidence,
    search: &'a fluoreg::register::SearchReport,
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

fluoreg::closed_choice! {
    /// How `register` and `demo` write a view's pictures (`--pictures`).
    #[derive(Default)]
    pub enum PictureFormat as "pictures" {
        /// 8-bit windowed PNG (targets, DRRs) and RGB PNG (overlays): for looking at.
        #[default]
        Png = "png",
        /// NRRD placed on the detector in the world frame (float targets and DRRs, RGB
        /// overlays): opens in 3D Slicer beside the CT moved by `result.tfm` (docs/slicer.md).
        Nrrd = "nrrd",
        /// 2D MetaImage with the pixel spacing (float targets and DRRs, RGB overlays).
        Mha = "mha",
    }
}

impl PictureFormat {
    /// Write a grey picture (float values as they are, or windowed for PNG).
    fn write_grey(self, path: &Path, image: &Image2<f32>, camera: &Camera) -> Result<(), IoError> {
        match self {
            Self::Png => fluoreg_io::write_preview_png(path, image),
            Self::Nrrd => {
                fluoreg_io::write_nrrd_detector_image(path, image, &DetectorPlacement::of(camera))
            }
            Self::Mha => fluoreg_io::write_mha_image(path, image, camera.pixel_spacing_mm()),
        }
    }

    /// Write a colour picture.
    fn write_rgb(
        self,
        path: &Path,
        image: &Image2<[u8; 3]>,
        camera: &Camera,
    ) -> Result<(), IoError> {
        match self {
            Self::Png => fluoreg_io::write_png_rgb(path, image),
            Self::Nrrd => {
                fluoreg_io::write_nrrd_detector_rgb(path, image, &DetectorPlacement::of(camera))
            }
            Self::Mha => fluoreg_io::write_mha_rgb(path, image, camera.pixel_spacing_mm()),
        }
    }
}

/// A view's pictures in `out`: `target_NAME`, and for each labelled pose its DRR
/// (`drr_NAME_LABEL`) and an overlay of the DRR's edges in its colour on the target
/// (`overlay_NAME_LABEL`), in `format` (its name is the extension). Returns the files written.
pub fn write_view_pictures(
    out: &Path,
    renderer: &dyn Renderer,
    view: &View,
    poses: &[(&str, Pose, [u8; 3])],
    format: PictureFormat,
) -> Result<Vec<PathBuf>, IoError> {
    let (name, ext, camera) = (&view.name, format.name(), &view.camera);
    let mut written = vec![out.join(format!("target_{name}.{ext}"))];
    format.write_grey(&written[0], &view.image, camera)?;
    for (label, pose, colour) in poses {
        let drr = render(
            renderer,
            camera,
            &pose.world_from_ct(),
            DrrValue::LineIntegral,
        );
        let (drr_path, overlay_path) = (
            out.join(format!("drr_{name}_{label}.{ext}")),
            out.join(format!("overlay_{name}_{label}.{ext}")),
        );
        format.write_grey(&drr_path, &drr, camera)?;
        format.write_rgb(
            &overlay_path,
            &edge_overlay(&view.image, &drr, *colour),
            camera,
        )?;
        written.extend([drr_path, overlay_path]);
    }
    Ok(written)
}

/// Write a registration's pose as an ITK transform file (`ct_from_world`, LPS; see
/// [`fluoreg_io::write_itk_transform`]) and return its path.
pub fn write_transform(path: PathBuf, pose: &Pose) -> Result<PathBuf, IoError> {
    fluoreg_io::write_itk_transform(&path, &pose.world_from_ct())?;
    Ok(path)
}

/// Says which files in `out` look like this command's outputs (`result.json`, `*.tfm`,
/// `phantom.nrrd`, `target_*`, `drr_*`, `overlay_*` pictures) but were not in `written`: they are from an earlier run
/// into the same folder (other views, other optimisers) and do not belong to this result.
pub fn report_stale_outputs(out: &Path, written: &[PathBuf]) {
    let Ok(entries) = std::fs::read_dir(out) else {
        return;
    };
    let written: std::collections::BTreeSet<_> =
        written.iter().filter_map(|p| p.file_name()).collect();
    let mut stale: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name())
        .filter(|n| !written.contains(n.as_os_str()))
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| {
            n == "result.json"
                || n == "phantom.nrrd"
                || n.ends_with(".tfm")
                || ([".png", ".nrrd", ".mha"].iter().any(|e| n.ends_with(e))
                    && ["target_", "drr_", "overlay_"]
                        .iter()
                        .any(|p| n.starts_with(p)))
        })
        .collect();
    stale.sort();
    if !stale.is_empty() {
        tell!(
            "note: {} file(s) in {} are from an earlier run, not this one: {}",
            stale.len(),
            out.display(),
            stale.join(", ")
        );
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

/// The confidence verdict and its reasons, and a warning for each poorly constrained direction,
/// for the terminal (`label` names the run).
pub fn say_confidence(label: &str, c: &fluoreg::confidence::Confidence) {
    let [tx, ty, tz, rx, ry, rz] = c.sd;
    say!(
        "{label}confidence {}: sd {tx:.2}, {ty:.2}, {tz:.2} mm, {rx:.2}, {ry:.2}, {rz:.2} deg; worst \
         {:.2} mm along ({:.2}, {:.2}, {:.2})",
        c.verdict,
        c.worst_sd_mm,
        c.worst_direction[0],
        c.worst_direction[1],
        c.worst_direction[2]
    );
    for r in &c.reasons {
        say!("  {r}");
    }
    if c.worst_sd_mm > 1.0 {
        tell!(
            "warning: {label}the pose is poorly constrained along ({:.2}, {:.2}, {:.2}) (world \
             frame): sd {:.2} mm; another view at an angle to it would fix it",
            c.worst_direction[0],
            c.worst_direction[1],
            c.worst_direction[2],
            c.worst_sd_mm
        );
    }
}

/// A warning when the search guard charged poses (beyond the bound, or showing too little of
/// the CT), for the terminal.
pub fn say_search(label: &str, s: &fluoreg::register::SearchReport) {
    if s.at_bound {
        tell!(
            "warning: {label}the result lies at the search bound (--search-bound): the search              was stopped by the bound, not by the images; check the start and the views"
        );
    }
    if s.poses_outside_bound > 0 || s.drrs_without_ct > 0 {
        say!(
            "{label}search guard: {} pose(s) beyond the search bound and {} DRR(s) showing too              little of the CT were charged the worst cost",
            s.poses_outside_bound,
            s.drrs_without_ct
        );
    }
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
