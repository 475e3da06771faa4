//! The result files: the pictures, the transform file and the terminal's confidence lines;
//! the typed records of `result.json` live in `fluoreg_io::report` (shared with the Python
//! binding) and are re-exported here.

use std::path::{Path, PathBuf};

use fluoreg::edge_overlay;
use fluoreg::{render, Camera, DrrValue, Image2, Pose, Renderer, View};
pub use fluoreg_io::report::{
    matrix4, Conventions, Matrix4Rows, PoseRecord, RunRecord, TruthScore, ViewRecord, CONVENTIONS,
};
use fluoreg_io::{DetectorPlacement, IoError};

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

/// The confidence verdict and its reasons, and a warning for each poorly constrained direction,
/// for the terminal (`label` names the run).
pub fn say_confidence(label: &str, c: &fluoreg::Confidence) {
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
pub fn say_search(label: &str, s: &fluoreg::SearchReport) {
    if s.at_bound {
        tell!(
            "warning: {label}the result lies at the search bound (--search-bound): the search \
             was stopped by the bound, not by the images; check the start and the views"
        );
    }
    if s.poses_outside_bound > 0 || s.drrs_without_ct > 0 {
        say!(
            "{label}search guard: {} pose(s) beyond the search bound and {} DRR(s) showing too \
             little of the CT were charged the worst cost",
            s.poses_outside_bound,
            s.drrs_without_ct
        );
    }
}
