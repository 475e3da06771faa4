//! Case files: a TOML description of one registration problem (volume, views, start pose,
//! method), checked completely before any work starts. `examples/case.toml` is the commented
//! reference; unknown keys are errors, paths are relative to the case file's folder.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use fluoreg::optim::mrf::{SolverChoice, UpdateRule};
use fluoreg::{
    CArm, Camera, HuToMu, Image2, MetricChoice, OptimizerChoice, Pose, PoseParams,
    RegistrationOptions, View, Volume,
};
use nalgebra::{Matrix3x4, Point3};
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
    /// The method and its settings.
    #[serde(default)]
    pub method: MethodSpec,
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
    #[serde(default = "default_values")]
    pub values: String,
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

/// `[method]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodSpec {
    /// `mrf`, `simplex`, `powell` or `cmaes`.
    #[serde(default = "default_optimizer")]
    pub optimizer: String,
    /// Pyramid levels.
    #[serde(default = "default_levels")]
    pub levels: usize,
    /// Similarity measure, in its text form.
    #[serde(default = "default_metric")]
    pub metric: String,
    /// MRF labels per parameter.
    #[serde(default = "default_labels")]
    pub labels: usize,
    /// MRF shrink factor.
    #[serde(default = "default_alpha")]
    pub alpha: f64,
    /// MRF inference: exact, expansion, trw-s, bp, icm.
    #[serde(default = "default_solver")]
    pub mrf_solver: String,
    /// MRF update rule: paper or verified.
    #[serde(default = "default_rule")]
    pub mrf_rule: String,
    /// Initial search ranges `[tx, ty, tz, rx, ry, rz]`, mm and degrees.
    pub ranges: Option<[f64; 6]>,
    /// Finest-level stop tolerance per parameter, mm and degrees.
    pub tolerance: Option<[f64; 6]>,
    /// Iteration limit per level.
    pub max_iterations_per_level: Option<usize>,
}

impl Default for MethodSpec {
    fn default() -> Self {
        toml::from_str("").expect("every method field has a default")
    }
}

fn default_values() -> String {
    "hu".into()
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
fn default_optimizer() -> String {
    "mrf".into()
}
fn default_levels() -> usize {
    3
}
fn default_metric() -> String {
    "local-ncc:11".into()
}
fn default_labels() -> usize {
    7
}
fn default_alpha() -> f64 {
    0.66
}
fn default_solver() -> String {
    "exact".into()
}
fn default_rule() -> String {
    "paper".into()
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
    /// The translation added to every pose to put the grid centre on the isocentre (zero
    /// without `centre_at_isocentre`).
    pub placement_mm: [f64; 3],
}

impl Case {
    /// User-frame parameters (placement removed) of a library pose.
    pub fn user_params(&self, pose: &Pose) -> PoseParams {
        let mut p = pose.params;
        for (v, placed) in p.iter_mut().zip(self.placement_mm) {
            *v -= placed;
        }
        p
    }
}

/// The placement translation: `-c` so that the grid centre `c` lands on the world origin.
pub fn isocentre_placement(volume: &Volume<f32>, centre_at_isocentre: bool) -> [f64; 3] {
    if centre_at_isocentre {
        let c = volume.grid.centre_in_ct();
        [-c.x, -c.y, -c.z]
    } else {
        [0.0; 3]
    }
}

/// The library pose of user parameters (translation relative to the placement).
pub fn placed_pose(
    translation_mm: [f64; 3],
    rotation_deg: [f64; 3],
    placement_mm: [f64; 3],
    centre: Point3<f64>,
) -> Pose {
    let t = translation_mm;
    let r = rotation_deg;
    Pose::new(
        [
            t[0] + placement_mm[0],
            t[1] + placement_mm[1],
            t[2] + placement_mm[2],
            r[0],
            r[1],
            r[2],
        ],
        centre,
    )
}

/// HU (or mu) volume to mu, as the case says.
pub fn to_mu(
    hu: Volume<f32>,
    values: &str,
    mu_water: f64,
    min_hu: Option<f64>,
) -> Result<Volume<f32>> {
    if !(mu_water.is_finite() && mu_water > 0.0) {
        bail!("mu_water: expected a finite attenuation > 0 (1/mm), got {mu_water}");
    }
    match values {
        "hu" => Ok(HuToMu {
            mu_water: mu_water as f32,
            min_hu: min_hu.map(|v| v as f32),
        }
        .apply(&hu)),
        "mu" => Ok(hu),
        other => bail!("values: expected \"hu\" or \"mu\", got {other:?}"),
    }
}

fn finite(name: &str, values: &[f64]) -> Result<()> {
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        bail!("{name}: expected finite numbers, got {v}");
    }
    Ok(())
}

/// The optimiser from its name and the MRF settings.
pub fn optimizer_from(method: &MethodSpec) -> Result<OptimizerChoice> {
    let solver = match method.mrf_solver.as_str() {
        "exact" => SolverChoice::Exact,
        "expansion" => SolverChoice::Expansion,
        "trw-s" => SolverChoice::TrwS,
        "bp" => SolverChoice::Bp,
        "icm" => SolverChoice::Icm,
        other => {
            bail!("method.mrf_solver: expected exact, expansion, trw-s, bp or icm, got {other:?}")
        }
    };
    let rule = match method.mrf_rule.as_str() {
        "paper" => UpdateRule::Paper,
        "verified" => UpdateRule::Verified,
        other => bail!("method.mrf_rule: expected paper or verified, got {other:?}"),
    };
    Ok(match method.optimizer.as_str() {
        "mrf" => OptimizerChoice::Mrf {
            labels: method.labels,
            alpha: method.alpha,
            solver,
            rule,
        },
        "simplex" => OptimizerChoice::NelderMead,
        "powell" => OptimizerChoice::Powell,
        "cmaes" => OptimizerChoice::cmaes(),
        other => bail!("method.optimizer: expected mrf, simplex, powell or cmaes, got {other:?}"),
    })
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

    let volume_path = resolve(&file.volume.path);
    let raw = fluoreg_io::read_volume(&volume_path, file.volume.series_uid.as_deref())
        .with_context(|| in_case("[volume] path".into()))?;
    let volume = to_mu(
        raw,
        &file.volume.values,
        file.volume.mu_water,
        file.volume.min_hu,
    )
    .with_context(|| in_case("[volume]".into()))?;
    let placement_mm = isocentre_placement(&volume, file.volume.centre_at_isocentre);
    let centre = volume.grid.centre_in_ct();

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

    let pose = |spec: &PoseSpec, name: &str| -> Result<Pose> {
        finite(name, &spec.translation_mm)?;
        finite(name, &spec.rotation_deg)?;
        Ok(placed_pose(
            spec.translation_mm,
            spec.rotation_deg,
            placement_mm,
            centre,
        ))
    };
    let start = pose(&file.start, "[start]").with_context(|| in_case(String::new()))?;
    let truth = match &file.truth {
        Some(t) => Some(pose(t, "[truth]").with_context(|| in_case(String::new()))?),
        None => None,
    };

    let m = &file.method;
    let metric: MetricChoice = m
        .metric
        .parse()
        .map_err(|e| anyhow!("{}: method.metric: {e}", path.display()))?;
    let mut options = RegistrationOptions::default()
        .with_levels(m.levels)
        .with_metric(metric)
        .with_optimizer(optimizer_from(m).with_context(|| in_case(String::new()))?);
    if let Some(r) = m.ranges {
        options.ranges = r;
    }
    if let Some(t) = m.tolerance {
        options.tolerance = t;
    }
    options.max_iterations_per_level = m.max_iterations_per_level;
    options
        .validate()
        .with_context(|| in_case("[method]".into()))?;
    Ok(Case {
        path: path.to_path_buf(),
        volume,
        views,
        start,
        truth,
        options,
        placement_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_case_parses_and_a_typo_is_named() {
        let text = include_str!("../../../examples/case.toml");
        let file: CaseFile = toml::from_str(text).unwrap();
        assert_eq!(file.views.len(), 2);
        assert_eq!(file.method.optimizer, "mrf");
        let typo = text.replace("sid_mm", "sid_nm");
        let e = toml::from_str::<CaseFile>(&typo).unwrap_err().to_string();
        assert!(e.contains("sid_nm"), "{e}");
        assert_eq!(MethodSpec::default().levels, 3);
        assert!(optimizer_from(&MethodSpec {
            optimizer: "lbfgs".into(),
            ..MethodSpec::default()
        })
        .unwrap_err()
        .to_string()
        .contains("method.optimizer"));
    }
}
