//! What a DICOM X-ray's header says about its geometry and its shutters (XA, RF, DX, CR):
//! each attribute found, missing or implausible, and the [`Positioner`] of one frame with the
//! user's values for what the file lacks.
//!
//! Read: DistanceSourceToDetector (0018,1110), DistanceSourceToPatient (0018,1111),
//! EstimatedRadiographicMagnificationFactor (0018,1114), PositionerPrimaryAngle (0018,1510) and
//! PositionerSecondaryAngle (0018,1511) with their per-frame increments (0018,1520/1521) or an
//! enhanced file's per-frame PositionerPositionSequence (0018,9405), ImagerPixelSpacing
//! (0018,1164), PixelSpacing (0028,0030), PatientOrientation (0020,0020), PatientPosition
//! (0018,5100), ViewPosition (0018,5101), the shutters (0018,1600-1620) and the collimator
//! (0018,1700-1720). Where the angles are missing, a radiograph's ViewPosition stands in: PA is
//! 0 / 0, AP 180 / 0, LL +90 / 0, RL -90 / 0 (the detector's side; see `fluoreg::Positioner`).

use std::path::{Path, PathBuf};

use dicom_core::header::HasLength;
use dicom_core::Tag;
use dicom_dictionary_std::tags;
use dicom_object::InMemDicomObject;
use fluoreg::xray_mask::Shutter;
use fluoreg::{PatientOrientation, Positioner};

use crate::dicom::{float_opt, int, open_checked, text};
use crate::IoError;

/// One header value: found (and plausible), missing, or present but implausible (why).
#[derive(Clone, Debug, PartialEq)]
pub enum Found<T> {
    /// Present and plausible.
    Value(T),
    /// Absent or empty.
    Missing,
    /// Present but unusable: what was written and what was expected.
    Implausible(String),
}

impl<T: Clone> Found<T> {
    /// The value, if found.
    pub fn value(&self) -> Option<T> {
        match self {
            Found::Value(v) => Some(v.clone()),
            _ => None,
        }
    }
}

/// The geometry and shutter attributes of one DICOM X-ray file.
#[derive(Clone, Debug, PartialEq)]
pub struct XrayHeader {
    /// The file.
    pub path: PathBuf,
    /// Modality (CR, DX, XA, RF, ...).
    pub modality: String,
    /// Columns, rows, frames.
    pub columns: usize,
    /// Rows.
    pub rows: usize,
    /// NumberOfFrames (1 when absent).
    pub frames: u32,
    /// DistanceSourceToDetector (0018,1110), mm.
    pub source_to_detector_mm: Found<f64>,
    /// DistanceSourceToPatient (0018,1111), mm.
    pub source_to_patient_mm: Found<f64>,
    /// EstimatedRadiographicMagnificationFactor (0018,1114): SID / SOD.
    pub magnification: Found<f64>,
    /// PositionerPrimaryAngle (0018,1510) of each frame, degrees (LAO positive).
    pub primary_deg: Found<Vec<f64>>,
    /// PositionerSecondaryAngle (0018,1511) of each frame, degrees (cranial positive).
    pub secondary_deg: Found<Vec<f64>>,
    /// ImagerPixelSpacing (0018,1164) `[between columns, between rows]`, mm.
    pub imager_pixel_spacing_mm: Found<[f64; 2]>,
    /// PixelSpacing (0028,0030) `[between columns, between rows]`, mm.
    pub pixel_spacing_mm: Found<[f64; 2]>,
    /// PatientOrientation (0020,0020).
    pub patient_orientation: Found<PatientOrientation>,
    /// PatientPosition (0018,5100), e.g. HFS (informative: the angles are patient-based).
    pub patient_position: Option<String>,
    /// ViewPosition (0018,5101), e.g. PA.
    pub view_position: Option<String>,
    /// The display shutters (0018,1600-1620).
    pub shutters: Vec<Shutter>,
    /// The collimator (0018,1700-1720).
    pub collimator: Vec<Shutter>,
    /// Attributes present but unreadable (a shutter without its edges, ...).
    pub problems: Vec<String>,
    /// Whether a Modality LUT Sequence (0028,3000) is present (it is not applied).
    pub modality_lut_sequence: bool,
    /// Whether a VOI LUT Sequence (0028,3010) or a window is present (neither is applied).
    pub voi_lut: bool,
}

/// A user's values for the geometry, each replacing the file's (or standing in for it).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GeometryOverrides {
    /// DistanceSourceToPatient, mm.
    pub source_to_patient_mm: Option<f64>,
    /// DistanceSourceToDetector, mm.
    pub source_to_detector_mm: Option<f64>,
    /// PositionerPrimaryAngle, degrees (LAO positive).
    pub primary_deg: Option<f64>,
    /// PositionerSecondaryAngle, degrees (cranial positive).
    pub secondary_deg: Option<f64>,
    /// Pixel spacing at the detector `[between columns, between rows]`, mm.
    pub pixel_spacing_mm: Option<[f64; 2]>,
    /// The image's row and column directions.
    pub patient_orientation: Option<PatientOrientation>,
}

/// Numbers of a multi-valued attribute; `Missing` when absent or empty.
fn numbers(obj: &InMemDicomObject, tag: Tag) -> Found<Vec<f64>> {
    let Some(element) = obj.element_opt(tag).ok().flatten() else {
        return Found::Missing;
    };
    if element.is_empty() {
        return Found::Missing;
    }
    match element.to_multi_float64() {
        Ok(v) if v.iter().all(|x| x.is_finite()) && !v.is_empty() => Found::Value(v),
        Ok(v) => Found::Implausible(format!("{v:?}, expected finite numbers")),
        Err(_) => Found::Implausible(format!(
            "{:?}, expected numbers",
            element.to_str().unwrap_or_default()
        )),
    }
}

/// One number within `range`.
fn number_in(
    obj: &InMemDicomObject,
    tag: Tag,
    range: std::ops::RangeInclusive<f64>,
    unit: &str,
) -> Found<f64> {
    match numbers(obj, tag) {
        Found::Value(v) if v.len() == 1 && range.contains(&v[0]) => Found::Value(v[0]),
        Found::Value(v) => Found::Implausible(format!(
            "{}, expected one value in {}..={} {unit}",
            v.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join("\\"),
            range.start(),
            range.end()
        )),
        Found::Missing => Found::Missing,
        Found::Implausible(s) => Found::Implausible(s),
    }
}

/// A row-first spacing pair as `[between columns, between rows]`, each plausible.
fn spacing(obj: &InMemDicomObject, tag: Tag) -> Found<[f64; 2]> {
    match numbers(obj, tag) {
        Found::Value(v)
            if v.len() == 2
                && v.iter()
                    .all(|&x| fluoreg::limits::check_spacing("spacing", x).is_ok()) =>
        {
            Found::Value([v[1], v[0]])
        }
        Found::Value(v) => Found::Implausible(format!(
            "{}, expected two spacings in {}..={} mm",
            v.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join("\\"),
            fluoreg::limits::PLAUSIBLE_SPACING_MM.start(),
            fluoreg::limits::PLAUSIBLE_SPACING_MM.end()
        )),
        Found::Missing => Found::Missing,
        Found::Implausible(s) => Found::Implausible(s),
    }
}

/// An angle of every frame: the first frame's value plus the increments (one value: a constant
/// step per frame; one per frame: offsets from the first, PS3.3 C.8.7.5.1.3), or an enhanced
/// file's per-frame positioner sequence.
fn frame_angles(
    obj: &InMemDicomObject,
    angle: Tag,
    increment: Tag,
    frames: usize,
    range: std::ops::RangeInclusive<f64>,
) -> Found<Vec<f64>> {
    if let Some(per_frame) = per_frame_angles(obj, angle, frames) {
        return per_frame;
    }
    let first = match number_in(obj, angle, range, "degrees") {
        Found::Value(a) => a,
        Found::Missing => return Found::Missing,
        Found::Implausible(s) => return Found::Implausible(s),
    };
    match numbers(obj, increment) {
        Found::Missing => Found::Value(vec![first; frames]),
        Found::Value(inc) if inc.len() == 1 => {
            Found::Value((0..frames).map(|k| first + k as f64 * inc[0]).collect())
        }
        Found::Value(inc) if inc.len() == frames => {
            Found::Value(inc.iter().map(|d| first + d).collect())
        }
        Found::Value(inc) => Found::Implausible(format!(
            "{} increments, expected 1 or one per frame ({frames})",
            inc.len()
        )),
        Found::Implausible(s) => Found::Implausible(format!("its increment: {s}")),
    }
}

/// Enhanced XA/XRF: the angle in each item of PerFrameFunctionalGroupsSequence >
/// PositionerPositionSequence (or the shared group's); `None` when the file has neither.
fn per_frame_angles(obj: &InMemDicomObject, angle: Tag, frames: usize) -> Option<Found<Vec<f64>>> {
    let in_group = |group: &InMemDicomObject| -> Option<f64> {
        let seq = group
            .element_opt(tags::POSITIONER_POSITION_SEQUENCE)
            .ok()
            .flatten()?;
        let item = seq.items()?.first()?;
        float_opt(item, angle)
    };
    let items = |tag: Tag| -> Option<Vec<InMemDicomObject>> {
        Some(obj.element_opt(tag).ok().flatten()?.items()?.to_vec())
    };
    let per_frame = items(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE);
    let shared = items(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE)
        .and_then(|groups| groups.first().and_then(in_group));
    if let Some(groups) = per_frame {
        let angles: Vec<Option<f64>> = groups.iter().map(in_group).collect();
        if angles.iter().any(Option::is_some) {
            if groups.len() != frames || angles.iter().any(Option::is_none) {
                return Some(Found::Implausible(format!(
                    "per-frame positioner angles for {} of {frames} frames",
                    angles.iter().flatten().count()
                )));
            }
            return Some(Found::Value(angles.into_iter().flatten().collect()));
        }
    }
    shared.map(|a| Found::Value(vec![a; frames]))
}

/// The outlines a shape attribute names, from its edge attributes; problems are reported.
fn outlines(
    obj: &InMemDicomObject,
    shape: Tag,
    edges: [Tag; 4],
    circle: [Tag; 2],
    polygon: Tag,
    what: &str,
    problems: &mut Vec<String>,
) -> Vec<Shutter> {
    let Some(shapes) = text(obj, shape).filter(|s| !s.is_empty()) else {
        return Vec::new();
    };
    let mut found = Vec::new();
    for name in shapes.split('\\').map(str::trim) {
        let numbers_of = |tag: Tag| numbers(obj, tag).value();
        let shutter = match name {
            "RECTANGULAR" => {
                let e: Option<Vec<f64>> = edges
                    .iter()
                    .map(|&t| numbers_of(t).and_then(|v| v.first().copied()))
                    .collect();
                e.map(|e| Shutter::Rectangle {
                    left: e[0],
                    right: e[1],
                    upper: e[2],
                    lower: e[3],
                })
            }
            "CIRCULAR" => match (numbers_of(circle[0]), numbers_of(circle[1])) {
                (Some(c), Some(r)) if c.len() == 2 && r.len() == 1 => Some(Shutter::Circle {
                    row: c[0],
                    column: c[1],
                    radius: r[0],
                }),
                _ => None,
            },
            "POLYGONAL" => numbers_of(polygon)
                .filter(|v| v.len() >= 6 && v.len() % 2 == 0)
                .map(|v| Shutter::Polygon(v.chunks(2).map(|p| [p[0], p[1]]).collect())),
            other => {
                problems.push(format!(
                    "{what} shape {other:?}: not RECTANGULAR, CIRCULAR or POLYGONAL; ignored"
                ));
                continue;
            }
        };
        match shutter.filter(|s| s.validate().is_ok()) {
            Some(s) => found.push(s),
            None => problems.push(format!(
                "{what} shape {name}: its attributes are missing or invalid; ignored"
            )),
        }
    }
    found
}

/// Read the geometry and shutter attributes of a DICOM X-ray. Errors only for a file that is
/// not a readable DICOM image; every attribute's absence or implausibility is in the result.
pub fn read_xray_header(path: &Path) -> Result<XrayHeader, IoError> {
    crate::limits::regular_file(path)?;
    let file = open_checked(path)?
        .map_err(|e| IoError::format(path, format!("not a readable DICOM file: {e}")))?;
    let obj: &InMemDicomObject = &file;
    let columns = int(obj, tags::COLUMNS, "Columns", path)?;
    let rows = int(obj, tags::ROWS, "Rows", path)?;
    let frames = obj
        .element_opt(tags::NUMBER_OF_FRAMES)
        .ok()
        .flatten()
        .and_then(|e| e.to_int::<u32>().ok())
        .unwrap_or(1)
        .max(1);
    let distance = |tag| number_in(obj, tag, 10.0..=10_000.0, "mm");
    let mut problems = Vec::new();
    let shutters = outlines(
        obj,
        tags::SHUTTER_SHAPE,
        [
            tags::SHUTTER_LEFT_VERTICAL_EDGE,
            tags::SHUTTER_RIGHT_VERTICAL_EDGE,
            tags::SHUTTER_UPPER_HORIZONTAL_EDGE,
            tags::SHUTTER_LOWER_HORIZONTAL_EDGE,
        ],
        [
            tags::CENTER_OF_CIRCULAR_SHUTTER,
            tags::RADIUS_OF_CIRCULAR_SHUTTER,
        ],
        tags::VERTICES_OF_THE_POLYGONAL_SHUTTER,
        "ShutterShape (0018,1600)",
        &mut problems,
    );
    let collimator = outlines(
        obj,
        tags::COLLIMATOR_SHAPE,
        [
            tags::COLLIMATOR_LEFT_VERTICAL_EDGE,
            tags::COLLIMATOR_RIGHT_VERTICAL_EDGE,
            tags::COLLIMATOR_UPPER_HORIZONTAL_EDGE,
            tags::COLLIMATOR_LOWER_HORIZONTAL_EDGE,
        ],
        [
            tags::CENTER_OF_CIRCULAR_COLLIMATOR,
            tags::RADIUS_OF_CIRCULAR_COLLIMATOR,
        ],
        tags::VERTICES_OF_THE_POLYGONAL_COLLIMATOR,
        "CollimatorShape (0018,1700)",
        &mut problems,
    );
    let orientation = match text(obj, tags::PATIENT_ORIENTATION).filter(|s| !s.is_empty()) {
        None => Found::Missing,
        Some(s) => match s.split_once('\\') {
            Some((r, c)) => PatientOrientation::new(r, c)
                .map(Found::Value)
                .unwrap_or_else(|e| Found::Implausible(format!("{s:?}: {e}"))),
            None => Found::Implausible(format!("{s:?}, expected two values ROW\\COLUMN")),
        },
    };
    let present = |tag| obj.element_opt(tag).ok().flatten().is_some();
    Ok(XrayHeader {
        path: path.to_path_buf(),
        modality: text(obj, tags::MODALITY).unwrap_or_default(),
        columns,
        rows,
        frames,
        source_to_detector_mm: distance(tags::DISTANCE_SOURCE_TO_DETECTOR),
        source_to_patient_mm: distance(tags::DISTANCE_SOURCE_TO_PATIENT),
        magnification: number_in(
            obj,
            tags::ESTIMATED_RADIOGRAPHIC_MAGNIFICATION_FACTOR,
            1.0..=20.0,
            "",
        ),
        primary_deg: frame_angles(
            obj,
            tags::POSITIONER_PRIMARY_ANGLE,
            tags::POSITIONER_PRIMARY_ANGLE_INCREMENT,
            frames as usize,
            -180.0..=180.0,
        ),
        secondary_deg: frame_angles(
            obj,
            tags::POSITIONER_SECONDARY_ANGLE,
            tags::POSITIONER_SECONDARY_ANGLE_INCREMENT,
            frames as usize,
            -90.0..=90.0,
        ),
        imager_pixel_spacing_mm: spacing(obj, tags::IMAGER_PIXEL_SPACING),
        pixel_spacing_mm: spacing(obj, tags::PIXEL_SPACING),
        patient_orientation: orientation,
        patient_position: text(obj, tags::PATIENT_POSITION).filter(|s| !s.is_empty()),
        view_position: text(obj, tags::VIEW_POSITION).filter(|s| !s.is_empty()),
        shutters,
        collimator,
        problems,
        modality_lut_sequence: present(tags::MODALITY_LUT_SEQUENCE),
        voi_lut: present(tags::VOILUT_SEQUENCE) || present(tags::WINDOW_CENTER),
    })
}

/// The angles ViewPosition implies for a radiograph taken without a C-arm (detector side).
fn view_position_angles(view: &str) -> Option<(f64, f64)> {
    match view {
        "PA" => Some((0.0, 0.0)),
        "AP" => Some((180.0, 0.0)),
        "LL" | "LATERAL" => Some((90.0, 0.0)),
        "RL" => Some((-90.0, 0.0)),
        _ => None,
    }
}

/// A header value as a report shows it.
pub trait Shown {
    /// The value in words: numbers as written (`1996`), lists with `\\` as DICOM writes them.
    fn shown(&self) -> String;
}

impl Shown for f64 {
    fn shown(&self) -> String {
        format!("{self}")
    }
}

impl Shown for Vec<f64> {
    fn shown(&self) -> String {
        match self.split_first() {
            Some((first, rest)) if rest.iter().all(|v| v == first) => format!("{first}"),
            _ => format!("{self:?} (per frame)"),
        }
    }
}

impl Shown for [f64; 2] {
    fn shown(&self) -> String {
        format!("{} \\ {} (columns, rows)", self[0], self[1])
    }
}

impl Shown for PatientOrientation {
    fn shown(&self) -> String {
        format!("{}\\{}", self.row, self.column)
    }
}

/// How one header value reads in a report: the value, "missing", or why it is implausible.
pub fn describe<T: Shown>(found: &Found<T>) -> String {
    match found {
        Found::Value(v) => v.shown(),
        Found::Missing => "missing".to_string(),
        Found::Implausible(why) => format!("implausible: {why}"),
    }
}

impl XrayHeader {
    /// The positioner of frame `frame` (0-based), each value the override's, else the file's,
    /// else derived (SOD = SID / magnification; angles from ViewPosition; the detector spacing
    /// from PixelSpacing times the magnification, or PixelSpacing alone). The notes say what was
    /// derived or assumed. Every value that cannot be had is named in one error, with the
    /// override that supplies it.
    pub fn positioner(
        &self,
        frame: u32,
        overrides: &GeometryOverrides,
    ) -> Result<(Positioner, Vec<String>), IoError> {
        if frame >= self.frames {
            return Err(IoError::format(
                &self.path,
                format!(
                    "frame {frame}: the file has {} frame(s) (0-based)",
                    self.frames
                ),
            ));
        }
        let mut notes = Vec::new();
        let mut missing = Vec::new();
        let mut need = |what: &str, override_name: &str, found: String| {
            missing.push(format!("{what}: {found} (supply {override_name})"));
        };
        let sid = overrides
            .source_to_detector_mm
            .or(self.source_to_detector_mm.value());
        if sid.is_none() {
            need(
                "DistanceSourceToDetector (0018,1110)",
                "source_to_detector_mm",
                describe(&self.source_to_detector_mm),
            );
        }
        let magnification = self.magnification.value();
        let sod = overrides
            .source_to_patient_mm
            .or(self.source_to_patient_mm.value())
            .or_else(|| {
                let sod = sid? / magnification?;
                notes.push(format!(
                    "DistanceSourceToPatient from DistanceSourceToDetector / \
                     EstimatedRadiographicMagnificationFactor: {sod:.1} mm"
                ));
                Some(sod)
            });
        if sod.is_none() {
            need(
                "DistanceSourceToPatient (0018,1111)",
                "source_to_patient_mm",
                describe(&self.source_to_patient_mm),
            );
        }
        let (primary, secondary) = self.angles(frame as usize, overrides, &mut notes, &mut need);
        let spacing = self.detector_spacing(overrides, &mut notes, &mut need);
        if !missing.is_empty() {
            return Err(IoError::format(
                &self.path,
                format!("the geometry is incomplete: {}", missing.join("; ")),
            ));
        }
        let orientation = overrides
            .patient_orientation
            .clone()
            .or(self.patient_orientation.value());
        if orientation.is_none() {
            notes.push(format!(
                "PatientOrientation (0020,0020) {}: the image is taken as heads-up \
                 (L\\F at 0 / 0, turned with the C-arm)",
                describe(&self.patient_orientation)
            ));
        }
        let positioner = Positioner {
            source_to_isocentre_mm: sod.expect("checked"),
            source_to_detector_mm: sid.expect("checked"),
            primary_deg: primary.expect("checked"),
            secondary_deg: secondary.expect("checked"),
            width: self.columns,
            height: self.rows,
            pixel_spacing_mm: spacing.expect("checked"),
            orientation,
        };
        positioner
            .camera()
            .map_err(|e| IoError::format(&self.path, format!("geometry: {e}")))?;
        Ok((positioner, notes))
    }

    /// Frame `k`'s angles: the overrides, the file's, or ViewPosition's.
    fn angles(
        &self,
        k: usize,
        overrides: &GeometryOverrides,
        notes: &mut Vec<String>,
        need: &mut dyn FnMut(&str, &str, String),
    ) -> (Option<f64>, Option<f64>) {
        let from_view = match (&self.primary_deg, &self.secondary_deg) {
            (Found::Missing, Found::Missing) => {
                self.view_position.as_deref().and_then(view_position_angles)
            }
            _ => None,
        };
        if let (Some((a, b)), None, None) =
            (from_view, overrides.primary_deg, overrides.secondary_deg)
        {
            notes.push(format!(
                "positioner angles from ViewPosition {}: primary {a}, secondary {b} degrees",
                self.view_position.as_deref().unwrap_or_default()
            ));
        }
        let primary = overrides
            .primary_deg
            .or(self.primary_deg.value().map(|v| v[k]))
            .or(from_view.map(|v| v.0));
        let secondary = overrides
            .secondary_deg
            .or(self.secondary_deg.value().map(|v| v[k]))
            .or(from_view.map(|v| v.1));
        if primary.is_none() {
            need(
                "PositionerPrimaryAngle (0018,1510)",
                "primary_deg",
                describe(&self.primary_deg),
            );
        }
        if secondary.is_none() {
            need(
                "PositionerSecondaryAngle (0018,1511)",
                "secondary_deg",
                describe(&self.secondary_deg),
            );
        }
        (primary, secondary)
    }

    /// The pixel spacing at the detector.
    fn detector_spacing(
        &self,
        overrides: &GeometryOverrides,
        notes: &mut Vec<String>,
        need: &mut dyn FnMut(&str, &str, String),
    ) -> Option<[f64; 2]> {
        if let Some(s) = overrides.pixel_spacing_mm {
            return Some(s);
        }
        if let Some(s) = self.imager_pixel_spacing_mm.value() {
            return Some(s);
        }
        if let Some([a, b]) = self.pixel_spacing_mm.value() {
            return Some(match self.magnification.value() {
                Some(m) => {
                    notes.push(format!(
                        "detector pixel spacing from PixelSpacing x \
                         EstimatedRadiographicMagnificationFactor {m}"
                    ));
                    [a * m, b * m]
                }
                None => {
                    notes.push(
                        "ImagerPixelSpacing missing: PixelSpacing taken as the detector's"
                            .to_string(),
                    );
                    [a, b]
                }
            });
        }
        need(
            "ImagerPixelSpacing (0018,1164)",
            "pixel_spacing_mm",
            format!(
                "{}, PixelSpacing (0028,0030) {}",
                describe(&self.imager_pixel_spacing_mm),
                describe(&self.pixel_spacing_mm)
            ),
        );
        None
    }

    /// The shutters and the collimator together (a pixel is visible inside all of them).
    pub fn outlines(&self) -> Vec<Shutter> {
        self.shutters
            .iter()
            .chain(&self.collimator)
            .cloned()
            .collect()
    }

    /// The pixels of `image` (this file's) to register: inside every shutter and collimator
    /// outline (an outline past the image is clipped, with a warning), and, with `find`,
    /// without the collimated borders and burned-in markers found in the pixels
    /// ([`fluoreg::xray_mask::find_exclusions`]). An outline that leaves nothing is an error.
    pub fn mask(&self, image: &fluoreg::Image2<f32>, find: bool) -> Result<HeaderMask, IoError> {
        let (w, h) = (image.width, image.height);
        let outlines = self.outlines();
        let warnings = outlines
            .iter()
            .filter(|o| o.exceeds(w, h))
            .map(|o| format!("{o:?} reaches outside the {w} x {h} image: clipped to it"))
            .collect();
        let mut mask = fluoreg::xray_mask::shutter_mask(&outlines, w, h)
            .map_err(|e| IoError::format(&self.path, e.to_string()))?;
        let outside_shutters = mask.data.iter().filter(|v| !**v).count();
        let mut warnings: Vec<String> = warnings;
        let visible = 1.0 - outside_shutters as f64 / (w * h) as f64;
        if visible < 0.25 {
            warnings.push(format!(
                "the shutters and the collimator leave only {:.1} % of the image visible \
                 (check them; a mask of your own overrides them)",
                100.0 * visible
            ));
        }
        let exclusions = find.then(|| fluoreg::xray_mask::find_exclusions(image));
        if let Some(e) = &exclusions {
            for (m, keep) in mask.data.iter_mut().zip(&e.mask.data) {
                *m &= *keep;
            }
        }
        if !mask.data.iter().any(|v| *v) {
            return Err(IoError::format(
                &self.path,
                "mask: the shutters, borders and markers leave no pixel to register",
            ));
        }
        Ok(HeaderMask {
            mask,
            outside_shutters,
            exclusions,
            warnings,
        })
    }
}

/// What [`XrayHeader::mask`] masks, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct HeaderMask {
    /// `true` where a pixel is used.
    pub mask: fluoreg::Image2<bool>,
    /// Pixels outside the shutters and the collimator.
    pub outside_shutters: usize,
    /// The borders and markers found in the pixels, when looked for.
    pub exclusions: Option<fluoreg::xray_mask::Exclusions>,
    /// Outlines clipped to the image.
    pub warnings: Vec<String>,
}

impl HeaderMask {
    /// Pixels masked in all.
    pub fn masked(&self) -> usize {
        self.mask.data.iter().filter(|v| !**v).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{read_dicom_image, write_xray_dicom, XrayModality};
    use fluoreg::Image2;

    fn positioner(a: f64, b: f64, orientation: Option<(&str, &str)>) -> Positioner {
        Positioner {
            source_to_isocentre_mm: 785.5,
            source_to_detector_mm: 1195.25,
            primary_deg: a,
            secondary_deg: b,
            width: 40,
            height: 30,
            pixel_spacing_mm: [0.6, 0.75],
            orientation: orientation.map(|(r, c)| PatientOrientation::new(r, c).unwrap()),
        }
    }

    fn image() -> Image2<f32> {
        Image2::new(
            40,
            30,
            (0..1200)
                .map(|i| (i as f32 * 0.013).sin() * 3.0 + 4.0)
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn written_geometry_reads_back_as_the_same_camera() {
        let dir = tempfile::tempdir().unwrap();
        for (k, (a, b, o)) in [
            (30.0, 20.0, None),
            (-60.0, 0.0, Some(("F", "R"))),
            (0.0, 0.0, Some(("R", "F"))),
        ]
        .into_iter()
        .enumerate()
        {
            let p = positioner(a, b, o);
            let path = dir.path().join(format!("v{k}.dcm"));
            let shutter = Shutter::Rectangle {
                left: 3.0,
                right: 38.0,
                upper: 2.0,
                lower: 29.0,
            };
            let modality = [XrayModality::Xa, XrayModality::Dx][k % 2];
            write_xray_dicom(&path, &image(), &p, modality, Some(&shutter)).unwrap();
            let header = read_xray_header(&path).unwrap();
            assert_eq!(header.shutters, vec![shutter]);
            assert!(header.problems.is_empty(), "{:?}", header.problems);
            let (back, _) = header.positioner(0, &GeometryOverrides::default()).unwrap();
            let (c1, c2) = (p.camera().unwrap(), back.camera().unwrap());
            let x = nalgebra::Point3::new(20.0, -35.0, 12.0);
            let (p1, p2) = (c1.project(&x).unwrap(), c2.project(&x).unwrap());
            assert!((p1 - p2).norm() < 1e-6, "{k}: {p1} vs {p2}");
            let read = read_dicom_image(&path, 0).unwrap();
            let worst = read
                .image
                .data
                .iter()
                .zip(&image().data)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst <= 6.0 / 65535.0, "{worst}");
            assert_eq!(read.modality, ["XA", "DX"][k % 2]);
        }
    }

    #[test]
    fn frame_angles_follow_the_increments_and_the_per_frame_groups() {
        use dicom_core::{DataElement, PrimitiveValue, VR};
        // Values split as a file's parser splits them.
        let element = |tag, v: &str| {
            let values: Vec<String> = v.split('\\').map(String::from).collect();
            DataElement::new(tag, VR::DS, PrimitiveValue::Strs(values.into()))
        };
        let angle = tags::POSITIONER_PRIMARY_ANGLE;
        let inc = tags::POSITIONER_PRIMARY_ANGLE_INCREMENT;
        let r = -180.0..=180.0;
        let obj = |elements: Vec<DataElement<InMemDicomObject>>| {
            InMemDicomObject::from_element_iter(elements)
        };
        // One increment: a constant step per frame.
        let o = obj(vec![element(angle, "10"), element(inc, "2.5")]);
        assert_eq!(
            frame_angles(&o, angle, inc, 3, r.clone()),
            Found::Value(vec![10.0, 12.5, 15.0])
        );
        // One per frame: offsets from the first frame's angle (PS3.3 C.8.7.5.1.3).
        let o = obj(vec![element(angle, "10"), element(inc, "0\\-1\\4")]);
        assert_eq!(
            frame_angles(&o, angle, inc, 3, r.clone()),
            Found::Value(vec![10.0, 9.0, 14.0])
        );
        let o = obj(vec![element(angle, "10"), element(inc, "0\\-1")]);
        assert!(matches!(
            frame_angles(&o, angle, inc, 3, r.clone()),
            Found::Implausible(_)
        ));
        let o = obj(vec![element(angle, "200")]);
        assert!(matches!(
            frame_angles(&o, angle, inc, 1, r.clone()),
            Found::Implausible(_)
        ));
        // Enhanced: one PositionerPositionSequence per frame.
        let group = |a: &str| {
            let position = obj(vec![element(angle, a)]);
            obj(vec![DataElement::new(
                tags::POSITIONER_POSITION_SEQUENCE,
                VR::SQ,
                dicom_core::value::DataSetSequence::from(vec![position]),
            )])
        };
        let o = obj(vec![DataElement::new(
            tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE,
            VR::SQ,
            dicom_core::value::DataSetSequence::from(vec![group("-30"), group("-29.5")]),
        )]);
        assert_eq!(
            frame_angles(&o, angle, inc, 2, r.clone()),
            Found::Value(vec![-30.0, -29.5])
        );
        assert!(matches!(
            frame_angles(&o, angle, inc, 3, r),
            Found::Implausible(_)
        ));
    }

    #[test]
    fn missing_geometry_is_named_tag_by_tag_and_overrides_fill_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.dcm");
        write_xray_dicom(
            &path,
            &image(),
            &positioner(0.0, 0.0, None),
            XrayModality::Dx,
            None,
        )
        .unwrap();
        let mut header = read_xray_header(&path).unwrap();
        header.source_to_patient_mm = Found::Missing;
        header.magnification = Found::Missing;
        header.primary_deg = Found::Implausible("NaN".into());
        header.imager_pixel_spacing_mm = Found::Missing;
        header.pixel_spacing_mm = Found::Implausible("0\\0".into());
        let e = header
            .positioner(0, &GeometryOverrides::default())
            .unwrap_err()
            .to_string();
        for needle in [
            "DistanceSourceToPatient (0018,1111): missing (supply source_to_patient_mm)",
            "PositionerPrimaryAngle (0018,1510): implausible: NaN (supply primary_deg)",
            "ImagerPixelSpacing (0018,1164): missing, PixelSpacing (0028,0030) implausible",
        ] {
            assert!(e.contains(needle), "{needle} not in {e}");
        }
        assert!(!e.contains("Secondary"), "{e}");
        let overrides = GeometryOverrides {
            source_to_patient_mm: Some(700.0),
            primary_deg: Some(10.0),
            pixel_spacing_mm: Some([0.5, 0.5]),
            ..Default::default()
        };
        let (p, _) = header.positioner(0, &overrides).unwrap();
        assert_eq!(
            (p.source_to_isocentre_mm, p.primary_deg, p.pixel_spacing_mm),
            (700.0, 10.0, [0.5, 0.5])
        );
        assert!(header
            .positioner(1, &overrides)
            .unwrap_err()
            .to_string()
            .contains("frame 1"));
        // ViewPosition stands in for missing angles; SOD from the magnification.
        header.primary_deg = Found::Missing;
        header.secondary_deg = Found::Missing;
        header.view_position = Some("AP".into());
        header.magnification = Found::Value(1.5);
        let (p, notes) = header
            .positioner(
                0,
                &GeometryOverrides {
                    pixel_spacing_mm: Some([0.5, 0.5]),
                    ..Default::default()
                },
            )
            .unwrap();
        assert_eq!((p.primary_deg, p.secondary_deg), (180.0, 0.0));
        assert!((p.source_to_isocentre_mm - 1195.25 / 1.5).abs() < 1e-9);
        assert!(
            notes.iter().any(|n| n.contains("ViewPosition AP")),
            "{notes:?}"
        );
    }
}
