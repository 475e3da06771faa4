//! Case files: a TOML description of one registration problem (volume, views, start pose,
//! method), checked completely before any work starts. `examples/case.toml` is the commented
//! reference; unknown keys are errors, paths are relative to the case file's folder.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use fluoreg::{
    CArm, Camera, HuToMu, Image2, Placement, Pose, PoseParams, RegistrationOptions, View, Volume,
    VolumeValues,
};
use nalgebra::Matrix3x4;
use serde::Deserialize;

/// The file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseFile {
    /// The CT.
    pub volume: VolumeSpec,
    /// One or more X-ray views.
    #[serde(rename = "view")]
    pub views: Vec<ViewSpec>,
    /// Where registration starts.
    #[serde(default)]
    pub start: PoseSpec,
    /// The true pose, when known (a phantom, a round trip): TRE and PE are then reported.
    pub truth: Option<PoseSpec>,
    /// The method and its settings: the library's settings, every field optional.
    #[serde(default)]
    pub method: RegistrationOptions,
}

/// `[volume]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeSpec {
    /// NIfTI, MetaImage, NRRD or a DICOM folder.
    pub path: PathBuf,
    /// DICOM: which series of the folder.
    pub series_uid: Option<String>,
    /// `"hu"` (default): convert with `mu_water` and `min_hu`; `"mu"`: already 1/mm.
    #[serde(default)]
    pub values: VolumeValues,
    /// Attenuation of water, 1/mm (default 0.02).
    #[serde(default = "default_mu_water")]
    pub mu_water: f64,
    /// HU at or below this are air (default: none).
    pub min_hu: Option<f64>,
    /// Put the grid centre on the isocentre at zero translation (default true).
    #[serde(default = "default_true")]
    pub centre_at_isocentre: bool,
}

/// One `[[view]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSpec {
    /// A name for outputs (default `view1`, `view2`, ...).
    pub name: Option<String>,
    /// The X-ray: PNG, TIFF, DICOM or MetaImage.
    pub image: PathBuf,
    /// Frame of a multi-frame DICOM (0-based).
    #[serde(default)]
    pub frame: u32,
    /// Pixels to use: non-zero in this image (same size as `image`).
    pub mask: Option<PathBuf>,
    /// Weight in the multi-view mean (default 1).
    #[serde(default = "default_one")]
    pub weight: f64,
    /// `[between columns, between rows]`, mm; default the image file's, required otherwise.
    pub pixel_spacing_mm: Option<[f64; 2]>,
    /// The detector size the geometry was calibrated for; must equal the image's.
    pub detector_px: Option<[usize; 2]>,
    /// C-arm geometry (or give `projection_matrix`).
    pub carm: Option<CArmSpec>,
    /// 3x4 matrix from world mm to homogeneous pixels `(column, row, 1)`, rows as arrays.
    pub projection_matrix: Option<[[f64; 4]; 3]>,
}

/// `carm = { ... }`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CArmSpec {
    /// Source to isocentre, mm.
    pub sid_mm: f64,
    /// Source to detector, mm.
    pub sdd_mm: f64,
    /// Rotation about the patient's superior axis, degrees (0 = AP, 90 = source at patient left).
    #[serde(default)]
    pub primary_deg: f64,
    /// Rotation toward the head, degrees.
    #[serde(default)]
    pub secondary_deg: f64,
    /// Principal point `[column, row]`, px; default the detector centre.
    pub principal_point_px: Option<[f64; 2]>,
}

/// `[start]` or `[truth]`: `[tx, ty, tz]` mm and `[rx, ry, rz]` degrees (`R = Rx Ry Rz` about
/// the grid centre). With `centre_at_isocentre` the translation is where the grid centre goes,
/// relative to the isocentre; otherwise it is added to the CT file's own coordinates.
#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Translation, mm.
    #[serde(default)]
    pub translation_mm: [f64; 3],
    /// Rotation, degrees.
    #[serde(default)]
    pub rotation_deg: [f64; 3],
}

fn default_mu_water() -> f64 {
    0.02
}
fn default_true() -> bool {
    true
}
fn default_one() -> f64 {
    1.0
}
/// A case, loaded and checked: everything `register` needs.
pub struct Case {
    /// Where the case file is.
    pub path: PathBuf,
    /// The attenuation volume (1/mm), in the CT file's frame.
    pub volume: Volume<f32>,
    /// The views, images loaded.
    pub views: Vec<View>,
    /// The start pose (library parameters, placement included).
    pub start: Pose,
    /// The true pose, if given.
    pub truth: Option<Pose>,
    /// The registration settings.
    pub options: RegistrationOptions,
    /// Where the volume is at the user's zero translation (the isocentre placement unless
    /// `centre_at_isocentre = false`).
    pub placement: Placement,
}

impl Case {
    /// User-frame parameters (placement removed) of a library pose.
    pub fn user_params(&self, pose: &Pose) -> PoseParams {
        self.placement.user_params(pose)
    }
}

/// The HU conversion of a case or a command line, checked before any file is read.
pub fn conversion(mu_water: f64, min_hu: Option<f64>) -> Result<HuToMu, fluoreg::Error> {
    let conversion = HuToMu {
        mu_water: mu_water as f32,
        min_hu: min_hu.map(|v| v as f32),
    };
    conversion.validate()?;
    Ok(conversion)
}

fn finite(name: &str, values: &[f64]) -> Result<()> {
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        bail!("{name}: expected finite numbers, got {v}");
    }
    Ok(())
}

fn load_mask(path: &Path, width: usize, height: usize) -> Result<Image2<bool>> {
    let m = fluoreg_io::read_image(path, 0)?.image;
    if (m.width, m.height) != (width, height) {
        bail!(
            "{}: mask is {} x {} px, its image {width} x {height}",
            path.display(),
            m.width,
            m.height
        );
    }
    Ok(Image2::new(
        width,
        height,
        m.data.iter().map(|&v| v != 0.0).collect(),
    )?)
}

fn camera_of(spec: &ViewSpec, width: usize, height: usize, spacing: [f64; 2]) -> Result<Camera> {
    match (&spec.carm, &spec.projection_matrix) {
        (Some(c), None) => {
            finite(
                "carm",
                &[c.sid_mm, c.sdd_mm, c.primary_deg, c.secondary_deg],
            )?;
            let mut carm = CArm::new(c.sid_mm, c.sdd_mm, width, height, spacing[0])
                .with_angles(c.primary_deg, c.secondary_deg);
            carm.pixel_spacing_mm = spacing;
            carm.principal_point_px = c.principal_point_px;
            Ok(carm.camera()?)
        }
        (None, Some(rows)) => {
            let p = Matrix3x4::from_fn(|r, c| rows[r][c]);
            Ok(Camera::from_projection_matrix(&p, width, height, spacing)?)
        }
        _ => bail!("expected exactly one of `carm` and `projection_matrix`"),
    }
}

/// Read and check a case file and everything it names.
pub fn load_case(path: &Path) -> Result<Case> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let file: CaseFile = toml::from_str(&text)
        .map_err(|e| anyhow!("{}: {}", path.display(), e.to_string().trim_end()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let resolve = |p: &Path| -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    if file.views.is_empty() {
        bail!("{}: [[view]]: expected at least one view", path.display());
    }
    let in_case = |what: String| format!("{} {what}", path.display());
    // Everything that needs no file is checked before any file is read.
    let options = file.method;
    options
        .validate()
        .with_context(|| in_case("[method]".into()))?;
    let hu_to_mu = conversion(file.volume.mu_water, file.volume.min_hu)
        .with_context(|| in_case("[volume]".into()))?;
    let start_user = user_pose(&file.start).with_context(|| in_case("[start]".into()))?;
    let truth_user = match &file.truth {
        Some(t) => Some(user_pose(t).with_context(|| in_case("[truth]".into()))?),
        None => None,
    };

    let volume_path = resolve(&file.volume.path);
    let raw = fluoreg_io::read_volume(&volume_path, file.volume.series_uid.as_deref())
        .with_context(|| in_case("[volume] path".into()))?;
    let volume = file.volume.values.to_mu(raw, &hu_to_mu);
    let placement = Placement::new(&volume.grid, file.volume.centre_at_isocentre);

    let mut views = Vec::new();
    for (k, spec) in file.views.iter().enumerate() {
        let label = format!("[[view]] {}", k + 1);
        let image_path = resolve(&spec.image);
        let xray = fluoreg_io::read_image(&image_path, spec.frame)
            .with_context(|| in_case(format!("{label} image")))?;
        let (w, h) = (xray.image.width, xray.image.height);
        if let Some([dw, dh]) = spec.detector_px {
            if (dw, dh) != (w, h) {
                bail!(
                    "{}: {label} detector_px: the geometry is for {dw} x {dh} px, the image {} is {w} x {h}",
                    path.display(),
                    image_path.display()
                );
            }
        }
        let spacing = spec
            .pixel_spacing_mm
            .or(xray.pixel_spacing_mm)
            .ok_or_else(|| {
                anyhow!(
                    "{}: {label} pixel_spacing_mm: missing, and {} does not record it",
                    path.display(),
                    image_path.display()
                )
            })?;
        let camera =
            camera_of(spec, w, h, spacing).with_context(|| in_case(format!("{label} geometry")))?;
        if !(spec.weight.is_finite() && spec.weight > 0.0) {
            bail!(
                "{}: {label} weight: expected a finite weight > 0, got {}",
                path.display(),
                spec.weight
            );
        }
        let name = spec
            .name
            .clone()
            .unwrap_or_else(|| format!("view{}", k + 1));
        let mut view = View::new(name, camera, xray.image).with_weight(spec.weight);
        if let Some(mask) = &spec.mask {
            let mask = load_mask(&resolve(mask), w, h)
                .with_context(|| in_case(format!("{label} mask")))?;
            view = view.with_mask(mask);
        }
        views.push(view);
    }

    Ok(Case {
        path: path.to_path_buf(),
        volume,
        views,
        start: placement.pose(start_user),
        truth: truth_user.map(|t| placement.pose(t)),
        options,
        placement,
    })
}

/// The user parameters of a `[start]` or `[truth]` table, checked finite.
fn user_pose(spec: &PoseSpec) -> Result<PoseParams> {
    finite("translation_mm", &spec.translation_mm)?;
    finite("rotation_deg", &spec.rotation_deg)?;
    let (t, r) = (spec.translation_mm, spec.rotation_deg);
    Ok([t[0], t[1], t[2], r[0], r[1], r[2]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_case_parses_and_a_typo_is_named() {
        let text = include_str!("../../../examples/case.toml");
        let file: CaseFile = toml::from_str(text).unwrap();
        assert_eq!(file.views.len(), 2);
        // The example shows every method default.
        assert_eq!(file.method, RegistrationOptions::default());
        let typo = text.replace("sid_mm", "sid_nm");
        let e = toml::from_str::<CaseFile>(&typo).unwrap_err().to_string();
        assert!(e.contains("sid_nm"), "{e}");
        let bad = text.replace("optimizer = \"mrf\"", "optimizer = \"lbfgs\"");
        assert_ne!(bad, text, "the example names its optimiser");
        let e = toml::from_str::<CaseFile>(&bad).unwrap_err().to_string();
        assert!(
            e.contains("invalid optimizer") && e.contains("simplex"),
            "{e}"
        );
    }
}
