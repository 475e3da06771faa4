//! Case files: a TOML description of one registration problem (volume, views, start pose,
//! method). `examples/case.toml` is the commented reference; unknown keys are errors, paths
//! are relative to the case file's folder.
//!
//! Loading goes in three steps: parse the TOML, check every value that needs no other file
//! (method, HU conversion, poses, view geometry and weights), then read the volume and the
//! images and check what depends on them (sizes, pixel spacing). A bad value names the case
//! file, the table and the field, in the same words as the library's own checks.

use std::path::{Path, PathBuf};

use fluoreg::RegionOfInterest;
use fluoreg::{
    CArm, Camera, HuToMu, Image2, PatientOrientation, Placement, Pose, PoseParams, Positioner,
    RegistrationOptions, View, Volume, VolumeValues,
};
use nalgebra::Matrix3x4;
use serde::Deserialize;

use crate::sequence::ImageSequence;
use crate::IoError;

mod sequence;

use sequence::load_sequences;
pub use sequence::CaseSequence;

/// Where a loaded case starts: the library's type, a pose or a search over a region.
pub use fluoreg::Start;

/// The file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseFile {
    /// The CT.
    pub volume: VolumeSpec,
    /// One or more X-ray views.
    #[serde(rename = "view")]
    pub views: Vec<ViewSpec>,
    /// Where registration starts: a pose, or `search = "global"` and a region.
    #[serde(default)]
    pub start: StartSpec,
    /// The true pose, when known (a phantom, a round trip): TRE and PE are then reported.
    pub truth: Option<PoseSpec>,
    /// The method and its settings: the library's settings, every field optional.
    #[serde(default)]
    pub method: RegistrationOptions,
    /// The sequences' timing and truth (views given as `sequence`).
    pub sequence: Option<SequenceSpec>,
    /// What a radiotherapy couch correction needs (`fluoreg::couch_correction`).
    pub treatment: Option<TreatmentSpec>,
}

/// `[treatment]`: the plan and the room, for the result as an IEC 61217 couch correction
/// (docs/couch-correction.md).
#[derive(Debug, Deserialize, Default, Clone)]
#[serde(deny_unknown_fields)]
pub struct TreatmentSpec {
    /// The planned isocentre in the CT's own frame (LPS, mm, as the CT file places it).
    pub isocentre_in_ct_mm: Option<[f64; 3]>,
    /// How the patient lies: `"HFS"`, `"HFP"`, `"FFS"` or `"FFP"`; default the CT's
    /// PatientPosition (0018,5100) when the CT is a DICOM series.
    pub patient_position: Option<fluoreg::PatientPosition>,
    /// Whether the world frame (the patient's LPS frame at the imaging isocentre,
    /// docs/carm-geometry.md) is the treatment room's at the machine isocentre: the imaging
    /// system calibrated to the treatment isocentre. Default false: no correction.
    #[serde(default)]
    pub world_is_room: bool,
}

/// A case's couch-correction settings, checked: what it has, and why it gets no correction
/// when something is missing.
#[derive(Debug, Clone, PartialEq)]
pub enum Treatment {
    /// Everything a correction needs.
    Ready {
        /// The planned isocentre, CT frame, mm.
        isocentre_in_ct: nalgebra::Point3<f64>,
        /// The patient position.
        position: fluoreg::PatientPosition,
        /// Where the position comes from (the case key or the CT's PatientPosition).
        position_from: String,
    },
    /// No correction, and why (the keys to add).
    Unavailable(String),
}

impl Treatment {
    /// The correction for a found `world_from_ct`, or why there is none.
    pub fn correction(
        &self,
        found: &nalgebra::Isometry3<f64>,
    ) -> Result<fluoreg::CouchCorrection, String> {
        match self {
            Treatment::Ready {
                isocentre_in_ct,
                position,
                ..
            } => Ok(fluoreg::couch_correction(found, isocentre_in_ct, *position)),
            Treatment::Unavailable(why) => Err(why.clone()),
        }
    }
}

/// The case's `[treatment]` checked, with the CT's own PatientPosition (a DICOM series').
fn treatment_of(
    path: &Path,
    spec: Option<&TreatmentSpec>,
    ct_position: Option<&str>,
) -> Result<Treatment, IoError> {
    let Some(spec) = spec else {
        return Ok(Treatment::Unavailable(
            "the case has no [treatment] section (isocentre_in_ct_mm, patient_position, \
             world_is_room = true)"
                .into(),
        ));
    };
    if !spec.world_is_room {
        return Ok(Treatment::Unavailable(
            "[treatment] world_is_room is not true: the world frame is the imaging system's, \
             not known to be the treatment room's"
                .into(),
        ));
    }
    let Some(iso) = spec.isocentre_in_ct_mm else {
        return Ok(Treatment::Unavailable(
            "[treatment] isocentre_in_ct_mm is not given (the planned isocentre, CT mm)".into(),
        ));
    };
    finite("isocentre_in_ct_mm", &iso).map_err(|e| bad(path, "[treatment]", e))?;
    let (position, position_from) = match (spec.patient_position, ct_position) {
        (Some(p), _) => (p, "the case's patient_position".to_string()),
        (None, Some(text)) => match text.parse::<fluoreg::PatientPosition>() {
            Ok(p) => (p, format!("the CT's PatientPosition {text}")),
            Err(_) => {
                return Ok(Treatment::Unavailable(format!(
                    "the CT's PatientPosition is {text:?}, none of HFS, HFP, FFS, FFP (give \
                     [treatment] patient_position)"
                )))
            }
        },
        (None, None) => {
            return Ok(Treatment::Unavailable(
                "[treatment] patient_position is not given and the CT states none".into(),
            ))
        }
    };
    Ok(Treatment::Ready {
        isocentre_in_ct: nalgebra::Point3::from(iso),
        position,
        position_from,
    })
}

/// `[sequence]`: how the views' sequences are timed and, when known, their true poses.
#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct SequenceSpec {
    /// Frames per second (frame `k` taken at `k / fps` seconds).
    pub fps: Option<f64>,
    /// The true pose of every frame: JSON lines `{"frame": k, "time_s": t, "translation_mm":
    /// [...], "rotation_deg": [...]}` (the user's parameters, as `[truth]`), one per frame in
    /// order (more lines than frames are allowed, for a sequence still being acquired).
    pub truth: Option<PathBuf>,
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
    /// A region of interest: only voxels whose centres lie in this box `[[x0, y0, z0], [x1,
    /// y1, z1]]` (the CT file's LPS frame, mm) project (`fluoreg::roi`).
    pub roi_box_mm: Option<[[f64; 3]; 2]>,
    /// A region of interest: a label map (NIfTI, MetaImage, NRRD; any grid in the CT's frame);
    /// only voxels where it is non-zero (or equals `roi_label`) project.
    pub roi_labels: Option<PathBuf>,
    /// The label of `roi_labels` to keep (default: every non-zero one).
    pub roi_label: Option<f64>,
}

/// One `[[view]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSpec {
    /// A name for outputs (default `view1`, `view2`, ...).
    pub name: Option<String>,
    /// The X-ray: PNG, TIFF, DICOM or MetaImage (or give `sequence`).
    pub image: Option<PathBuf>,
    /// A fluoroscopy sequence instead of one image: a folder of frames (natural order of the
    /// names), a multi-frame DICOM or a multi-page TIFF (`fluoreg_io::sequence`). `register`
    /// and `info` use its frame `frame`; `fluoreg track` follows it.
    pub sequence: Option<PathBuf>,
    /// Frame of a multi-frame DICOM or of the sequence (0-based).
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
    /// The geometry in DICOM's terms, as an X-ray header states it (what `fluoreg case new`
    /// writes); see [`PositionerSpec`].
    pub positioner: Option<PositionerSpec>,
    /// What the image's values are: `"line-integral"` (a DRR or a log image), `"raw"`
    /// (detector counts, bone dark: the log is taken) or `"processed"` (a display-ready
    /// radiograph); see `fluoreg::IntensityModel`. Unset: what the image file states
    /// ([`crate::StatedIntensity`]), else what `fluoreg::detect_intensity_model` finds in the
    /// image (docs/intensity.md). This key always wins.
    pub intensity: Option<fluoreg::IntensityModel>,
}

/// How a view's intensity model was chosen, in words (what `info` and `register` print and
/// result.json records).
#[derive(Clone, Debug, PartialEq)]
pub struct IntensityChoice {
    /// The model the view uses.
    pub model: fluoreg::IntensityModel,
    /// Why: the case key, the file's statement, or the detection and its cues.
    pub reason: String,
    /// The detection's cues, when the model was detected.
    pub cues: Option<fluoreg::IntensityCues>,
}

/// `positioner = { ... }`: DICOM's patient-based C-arm geometry (PS3.3 C.8.7.5.1.2; see
/// `fluoreg::Positioner`): the angles place the **detector**, LAO and cranial positive, 0 / 0
/// with the patient facing the detector; the image is heads-up unless `patient_orientation`
/// says otherwise.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionerSpec {
    /// DistanceSourceToPatient (0018,1111): source to isocentre, mm.
    pub source_to_patient_mm: f64,
    /// DistanceSourceToDetector (0018,1110): source to detector centre, mm.
    pub source_to_detector_mm: f64,
    /// PositionerPrimaryAngle (0018,1510), degrees, LAO positive.
    #[serde(default)]
    pub primary_deg: f64,
    /// PositionerSecondaryAngle (0018,1511), degrees, cranial positive.
    #[serde(default)]
    pub secondary_deg: f64,
    /// PatientOrientation (0020,0020): `[row direction, column direction]`, e.g. `["L", "F"]`.
    pub patient_orientation: Option<[String; 2]>,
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

/// `[start]`: a pose (the [`PoseSpec`] keys, the default), or `search = "global"` (or
/// `"multistart"`, the baseline) with an optional `[start.region]` ([`fluoreg::SearchRegion`]:
/// `orientation`, `tilt_deg`, `roll_deg`, `translation_mm`) and no pose.
#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// Translation, mm (a pose start only).
    pub translation_mm: Option<[f64; 3]>,
    /// Rotation, degrees (a pose start only).
    pub rotation_deg: Option<[f64; 3]>,
    /// `"local"` (from the pose; the default), `"global"` or `"multistart"` (no pose).
    #[serde(default)]
    pub search: fluoreg::StartSearch,
    /// The poses a global search explores (default: [`fluoreg::SearchRegion::default`]).
    pub region: Option<fluoreg::SearchRegion>,
}

/// What `[start]` says before the volume is read.
enum CheckedStart {
    Pose(PoseParams),
    Search(Start),
}

/// The checks of `[start]`: a finite pose, or a search with a valid region and no pose.
fn check_start(spec: &StartSpec) -> Result<CheckedStart, String> {
    if spec.search == fluoreg::StartSearch::Local {
        if spec.region.is_some() {
            return Err(
                "region: a search region needs search = \"global\" (or \"multistart\"); a pose start searches about the pose".into(),
            );
        }
        let pose = PoseSpec {
            translation_mm: spec.translation_mm.unwrap_or_default(),
            rotation_deg: spec.rotation_deg.unwrap_or_default(),
        };
        return user_pose(&pose).map(CheckedStart::Pose);
    }
    if spec.translation_mm.is_some() || spec.rotation_deg.is_some() {
        return Err(format!(
            "search = \"{}\" takes no pose: remove translation_mm and rotation_deg (the region, [start.region], says where to search)",
            spec.search
        ));
    }
    let region = spec.region.clone().unwrap_or_default();
    region.validate().map_err(|e| e.to_string())?;
    Ok(CheckedStart::Search(
        Start::search_over(spec.search, region).expect("not local"),
    ))
}

/// `[truth]` (and a pose `[start]`): `[tx, ty, tz]` mm and `[rx, ry, rz]` degrees (`R = Rx Ry Rz` about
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
    /// Where registration starts: a pose (library parameters, placement included) or a
    /// search over a region.
    pub start: Start,
    /// The true pose, if given.
    pub truth: Option<Pose>,
    /// The registration settings.
    pub options: RegistrationOptions,
    /// Where the volume is at the user's zero translation (the isocentre placement unless
    /// `centre_at_isocentre = false`).
    pub placement: Placement,
    /// What the file says in an old way that is still read: a deprecated `[method]` key.
    pub warnings: Vec<String>,
    /// The views' sequences, when the views are given as `sequence`.
    pub sequence: Option<CaseSequence>,
    /// Per view, how its intensity model was chosen.
    pub intensity: Vec<IntensityChoice>,
    /// The couch correction's settings, or why the case gets none.
    pub treatment: Treatment,
}

/// The library's deprecation warning for each old `[method]` key of the case file `text`
/// (already parsed once, so a table that does not parse here has nothing to warn of). It
/// parses the small text a second time as a plain table, since serde's aliases do not say
/// which name was used, and parsing the case from the text (not from a table) is what keeps
/// line and column in its errors.
pub fn method_key_warnings(text: &str) -> Vec<String> {
    let Ok(table) = text.parse::<toml::Table>() else {
        return Vec::new();
    };
    let Some(toml::Value::Table(method)) = table.get("method") else {
        return Vec::new();
    };
    fluoreg::deprecated_method_keys(method.keys().map(String::as_str))
}

impl Case {
    /// User-frame parameters (placement removed) of a library pose.
    pub fn user_params(&self, pose: &Pose) -> PoseParams {
        self.placement.user_params(pose)
    }
}

/// What the case file's values give before any other file is read.
struct Checked {
    options: RegistrationOptions,
    conversion: HuToMu,
    start: CheckedStart,
    truth: Option<PoseParams>,
}

/// An error in the case file itself, at `section`.
fn bad(path: &Path, section: &str, message: impl std::fmt::Display) -> IoError {
    IoError::format(path, format!("{section}: {message}"))
}

/// An error in a file the case names, at `section`.
fn named(path: &Path, section: &str, source: IoError) -> IoError {
    IoError::Named {
        path: path.to_path_buf(),
        context: section.to_string(),
        error: Box::new(source),
    }
}

fn finite(name: &str, values: &[f64]) -> Result<(), String> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(format!("{name}: expected finite numbers, got {v}")),
        None => Ok(()),
    }
}

/// The user parameters of a `[start]` or `[truth]` table, checked finite, the rotations within
/// one turn.
fn user_pose(spec: &PoseSpec) -> Result<PoseParams, String> {
    finite("translation_mm", &spec.translation_mm)?;
    finite("rotation_deg", &spec.rotation_deg)?;
    let (t, r) = (spec.translation_mm, spec.rotation_deg);
    let params = [t[0], t[1], t[2], r[0], r[1], r[2]];
    fluoreg::check_pose_params(&params).map_err(|e| format!("rotation_deg: {e}"))?;
    Ok(params)
}

/// The checks of one view that need no file: one geometry, finite numbers, a weight > 0.
fn check_view_spec(spec: &ViewSpec) -> Result<(), String> {
    if spec.image.is_some() == spec.sequence.is_some() {
        return Err("expected exactly one of `image` and `sequence`".into());
    }
    match (&spec.carm, &spec.projection_matrix, &spec.positioner) {
        (Some(c), None, None) => finite(
            "carm",
            &[c.sid_mm, c.sdd_mm, c.primary_deg, c.secondary_deg],
        )?,
        (None, Some(rows), None) => finite("projection_matrix", &rows.concat())?,
        (None, None, Some(p)) => {
            finite(
                "positioner",
                &[
                    p.source_to_patient_mm,
                    p.source_to_detector_mm,
                    p.primary_deg,
                    p.secondary_deg,
                ],
            )?;
            positioner_of(p, 1, 1, [1.0, 1.0])
                .validate()
                .map_err(|e| format!("positioner: {e}"))?;
        }
        _ => {
            return Err(
                "expected exactly one of `carm`, `projection_matrix` and `positioner`".into(),
            )
        }
    }
    if !(spec.weight.is_finite() && spec.weight > 0.0) {
        return Err(format!(
            "weight: expected a finite weight > 0, got {}",
            spec.weight
        ));
    }
    Ok(())
}

/// Every check of the case file that needs no other file.
fn check_values(path: &Path, file: &CaseFile) -> Result<Checked, IoError> {
    file.method
        .validate()
        .map_err(|e| bad(path, "[method]", e))?;
    let conversion = HuToMu::new(file.volume.mu_water, file.volume.min_hu)
        .map_err(|e| bad(path, "[volume]", e))?;
    if file.views.is_empty() {
        return Err(bad(path, "[[view]]", "expected at least one view"));
    }
    for (k, spec) in file.views.iter().enumerate() {
        check_view_spec(spec).map_err(|e| bad(path, &format!("[[view]] {}", k + 1), e))?;
    }
    let names: Vec<String> = (0..file.views.len()).map(|k| view_name(file, k)).collect();
    fluoreg::check_view_names(names.iter().map(String::as_str))
        .map_err(|e| bad(path, "[[view]] name", e))?;
    let start = check_start(&file.start).map_err(|e| bad(path, "[start]", e))?;
    let truth = match &file.truth {
        Some(t) => Some(user_pose(t).map_err(|e| bad(path, "[truth]", e))?),
        None => None,
    };
    Ok(Checked {
        options: file.method.clone(),
        conversion,
        start,
        truth,
    })
}

/// The library's positioner of a `positioner = {...}` (orientation letters checked by
/// [`Positioner::camera`]).
fn positioner_of(
    spec: &PositionerSpec,
    width: usize,
    height: usize,
    spacing: [f64; 2],
) -> Positioner {
    Positioner {
        source_to_isocentre_mm: spec.source_to_patient_mm,
        source_to_detector_mm: spec.source_to_detector_mm,
        primary_deg: spec.primary_deg,
        secondary_deg: spec.secondary_deg,
        width,
        height,
        pixel_spacing_mm: spacing,
        orientation: spec
            .patient_orientation
            .as_ref()
            .map(|[r, c]| PatientOrientation {
                row: r.clone(),
                column: c.clone(),
            }),
    }
}

fn camera_of(
    spec: &ViewSpec,
    width: usize,
    height: usize,
    spacing: [f64; 2],
) -> Result<Camera, fluoreg::Error> {
    if let Some(p) = &spec.positioner {
        return positioner_of(p, width, height, spacing).camera();
    }
    match (&spec.carm, &spec.projection_matrix) {
        (Some(c), _) => {
            let mut carm = CArm::new(c.sid_mm, c.sdd_mm, width, height, spacing[0])
                .with_angles(c.primary_deg, c.secondary_deg);
            carm.pixel_spacing_mm = spacing;
            carm.principal_point_px = c.principal_point_px;
            carm.camera()
        }
        (None, Some(rows)) => {
            let p = Matrix3x4::from_fn(|r, c| rows[r][c]);
            Camera::from_projection_matrix(&p, width, height, spacing)
        }
        (None, None) => Err(fluoreg::Error::invalid(
            "geometry",
            "one of `carm`, `projection_matrix` and `positioner`",
            "neither",
        )),
    }
}

fn load_mask(path: &Path, width: usize, height: usize) -> Result<Image2<bool>, IoError> {
    let m = crate::read_image(path, 0)?.image;
    if (m.width, m.height) != (width, height) {
        return Err(IoError::format(
            path,
            format!(
                "mask size: expected its image's {width} x {height} px, got {} x {}",
                m.width, m.height
            ),
        ));
    }
    let mask = m.data.iter().map(|&v| v != 0.0).collect();
    Image2::new(width, height, mask).map_err(|e| IoError::format(path, e.to_string()))
}

/// Read view `k` (0-based) and check what depends on its image.
fn load_view(
    case: &Path,
    k: usize,
    spec: &ViewSpec,
) -> Result<(View, Option<ImageSequence>, Option<IntensityChoice>), IoError> {
    let section = format!("[[view]] {}", k + 1);
    let resolve = |p: &Path| resolve(case, p);
    let (xray, image_path, sequence) = match (&spec.image, &spec.sequence) {
        (Some(image), _) => {
            let path = resolve(image);
            let xray = crate::read_image(&path, spec.frame)
                .map_err(|e| named(case, &format!("{section} image"), e))?;
            (xray, path, None)
        }
        (None, Some(sequence)) => {
            let context = format!("{section} sequence");
            let seq =
                ImageSequence::open(&resolve(sequence)).map_err(|e| named(case, &context, e))?;
            let xray = seq
                .frame(spec.frame as usize)
                .map_err(|e| named(case, &context, e))?;
            let path = seq.frame_path(spec.frame as usize);
            (xray, path, Some(seq))
        }
        (None, None) => unreachable!("checked: an image or a sequence"),
    };
    let (w, h) = (xray.image.width, xray.image.height);
    if let Some([dw, dh]) = spec.detector_px {
        if (dw, dh) != (w, h) {
            let message = format!(
                "detector_px: the geometry is for {dw} x {dh} px, the image {} is {w} x {h}",
                image_path.display()
            );
            return Err(bad(case, &section, message));
        }
    }
    let spacing = spec
        .pixel_spacing_mm
        .or(xray.pixel_spacing_mm)
        .ok_or_else(|| {
            let message = format!(
                "pixel_spacing_mm: missing, and {} does not record it",
                image_path.display()
            );
            bad(case, &section, message)
        })?;
    for (axis, &mm) in spacing.iter().enumerate() {
        fluoreg::check_spacing(&format!("pixel_spacing_mm[{axis}]"), mm)
            .map_err(|e| bad(case, &section, e))?;
    }
    let camera =
        camera_of(spec, w, h, spacing).map_err(|e| bad(case, &format!("{section} geometry"), e))?;
    let name = spec
        .name
        .clone()
        .unwrap_or_else(|| format!("view{}", k + 1));
    // The case key wins, then the file's statement; neither: detected once the start is known.
    let chosen = match (spec.intensity, xray.stated_intensity) {
        (Some(model), _) => Some(IntensityChoice {
            model,
            reason: format!("the case file says so (intensity = \"{model}\")"),
            cues: None,
        }),
        (None, Some(stated)) => Some(IntensityChoice {
            model: stated.model,
            reason: stated.statement,
            cues: None,
        }),
        (None, None) => None,
    };
    let mut view = View::new(name, camera, xray.image).with_weight(spec.weight);
    if let Some(c) = &chosen {
        view = view.with_intensity(c.model);
    }
    if let Some(mask) = &spec.mask {
        let mask = load_mask(&resolve(mask), w, h)
            .map_err(|e| named(case, &format!("{section} mask"), e))?;
        view = view.with_mask(mask);
    }
    Ok((view, sequence, chosen))
}

/// The intensity model of every view whose case key and file say nothing, detected against a
/// DRR at the start pose (for a search: the CT centred at the isocentre, unrotated).
fn detect_intensities(
    path: &Path,
    volume: &Volume<f32>,
    views: &mut [View],
    chosen: Vec<Option<IntensityChoice>>,
    reference: &Pose,
) -> Result<Vec<IntensityChoice>, IoError> {
    let world_from_ct = reference.world_from_ct();
    views
        .iter_mut()
        .zip(chosen)
        .enumerate()
        .map(|(k, (view, chosen))| match chosen {
            Some(c) => Ok(c),
            None => {
                let found = fluoreg::detect_intensity_model(volume, view, &world_from_ct)
                    .map_err(|e| bad(path, &format!("[[view]] {} intensity", k + 1), e))?;
                view.intensity = found.model;
                let mut reason = format!(
                    "no intensity key and the file states none; {}",
                    found.reason
                );
                // Detected counts keep their zero-count collimation and burned-in marks,
                // which the log makes the brightest pixels: excluded as `processed` excludes
                // them (a stated `raw` view is left as its case gives it).
                if found.model == fluoreg::IntensityModel::Raw {
                    let found = fluoreg::find_exclusions(&view.image);
                    let excluded = found.mask.data.iter().filter(|&&keep| !keep).count();
                    if excluded > 0 {
                        view.mask = Some(match view.mask.take() {
                            Some(m) => m.zip_map(&found.mask, |a, b| a && b),
                            None => found.mask,
                        });
                        reason.push_str(&format!(
                            "; the {excluded} pixels of its collimated borders and marks excluded"
                        ));
                    }
                }
                Ok(IntensityChoice {
                    model: view.intensity,
                    reason,
                    cues: Some(found.cues),
                })
            }
        })
        .collect()
}

/// The `[volume]`'s region of interest, its label map read (at most one of the box and the
/// label map).
fn region_of_interest(case: &Path, spec: &VolumeSpec) -> Result<Option<RegionOfInterest>, IoError> {
    match (&spec.roi_box_mm, &spec.roi_labels) {
        (Some(_), Some(_)) => Err(bad(
            case,
            "[volume]",
            "roi_box_mm and roi_labels: expected at most one region of interest",
        )),
        (Some([min_mm, max_mm]), None) => {
            let roi = RegionOfInterest::Box {
                min_mm: *min_mm,
                max_mm: *max_mm,
            };
            roi.validate()
                .map_err(|e| bad(case, "[volume] roi_box_mm", e))?;
            Ok(Some(roi))
        }
        (None, Some(labels)) => {
            let map = crate::read_volume(&resolve(case, labels), None)
                .map_err(|e| named(case, "[volume] roi_labels", e))?;
            Ok(Some(RegionOfInterest::Labels {
                map,
                label: spec.roi_label.map(|l| l as f32),
            }))
        }
        (None, None) if spec.roi_label.is_some() => Err(bad(
            case,
            "[volume] roi_label",
            "a label of roi_labels, which is missing",
        )),
        (None, None) => Ok(None),
    }
}

/// The name of view `k` (0-based): its `name`, or `view<k+1>`.
fn view_name(file: &CaseFile, k: usize) -> String {
    file.views[k]
        .name
        .clone()
        .unwrap_or_else(|| format!("view{}", k + 1))
}

/// A path of the case file, relative to its folder unless absolute.
fn resolve(case: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        case.parent().unwrap_or(Path::new(".")).join(p)
    }
}

/// Parse a case file's text (no other file is read).
pub fn parse_case(path: &Path, text: &str) -> Result<CaseFile, IoError> {
    toml::from_str(text).map_err(|e| IoError::format(path, e.to_string().trim_end()))
}

/// Read and check a case file and everything it names.
pub fn load_case(path: &Path) -> Result<Case, IoError> {
    let text = crate::limits::read_text(path)?;
    let file = parse_case(path, &text)?;
    let checked = check_values(path, &file)?;
    let volume_path = resolve(path, &file.volume.path);
    let (raw, ct_position) =
        crate::read_volume_and_position(&volume_path, file.volume.series_uid.as_deref())
            .map_err(|e| named(path, "[volume] path", e))?;
    let treatment = treatment_of(path, file.treatment.as_ref(), ct_position.as_deref())?;
    let volume = file.volume.values.to_mu(raw, &checked.conversion);
    let placement = Placement::new(&volume.grid, file.volume.centre_at_isocentre);
    let volume = match region_of_interest(path, &file.volume)? {
        Some(roi) => roi
            .apply(&volume)
            .map_err(|e| bad(path, "[volume] roi", e))?,
        None => volume,
    };
    let views = file
        .views
        .iter()
        .enumerate()
        .map(|(k, spec)| load_view(path, k, spec))
        .collect::<Result<Vec<_>, _>>()?;
    let mut views_only = Vec::with_capacity(views.len());
    let mut sequences = Vec::with_capacity(views.len());
    let mut chosen = Vec::with_capacity(views.len());
    for (view, sequence, choice) in views {
        views_only.push(view);
        sequences.push(sequence);
        chosen.push(choice);
    }
    let mut views = views_only;
    let sequence = load_sequences(path, &file, sequences, &placement)?;
    // What `register` would refuse is refused here, so that `info` says so too.
    let start = match checked.start {
        CheckedStart::Pose(params) => {
            let start = placement.pose(params);
            fluoreg::check_inputs(&volume, &views, &start, &checked.options)
                .map_err(|e| bad(path, "case", e))?;
            Start::Pose(start)
        }
        CheckedStart::Search(start) => {
            let region = start.region().expect("a search");
            fluoreg::check_global_inputs(&volume, &views, region, &checked.options)
                .map_err(|e| bad(path, "case", e))?;
            start
        }
    };
    let reference = match &start {
        Start::Pose(p) => *p,
        _ => placement.pose([0.0; 6]),
    };
    let intensity = detect_intensities(path, &volume, &mut views, chosen, &reference)?;
    Ok(Case {
        path: path.to_path_buf(),
        volume,
        views,
        start,
        truth: checked.truth.map(|t| placement.pose(t)),
        options: checked.options,
        placement,
        warnings: method_key_warnings(&text),
        sequence,
        intensity,
        treatment,
    })
}

#[cfg(test)]
mod tests;
