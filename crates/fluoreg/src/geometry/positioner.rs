//! C-arm geometry as a DICOM X-ray header states it: the patient-based positioner angles of
//! DICOM PS3.3 C.8.7.5.1.2 (XA Positioner; DX and RF images use the same definition) and the
//! image's PatientOrientation (0020,0020).
//!
//! The world frame is the patient's LPS frame at the time of the X-ray, with the isocentre at
//! the origin (+x the patient's left, +y posterior, +z head). The standard's angles give the
//! position of the **detector** (image intensifier): at 0 / 0 the patient faces it (the
//! detector is anterior, the beam runs posterior to anterior); the primary angle is a longitude
//! in the transaxial plane, +90 at the patient's left (LAO positive); the secondary angle a
//! latitude towards the head (cranial positive). The unit vector from the isocentre to the
//! detector is therefore
//!
//! ```text
//! d(a, b) = (sin a cos b, -cos a cos b, sin b) = Rz(a) Rx(-b) (0, -1, 0)
//! ```
//!
//! with the source at `-SOD d` and the detector centre at `(SID - SOD) d` (SOD =
//! DistanceSourceToPatient, SID = DistanceSourceToDetector). The XA SOP class assumes a
//! patient-oriented ("heads-up") image with the isocentre at the image centre (PS3.17 FFF.2.1):
//! at 0 / 0 the columns run to the patient's left and the rows to the feet (`L\F`), the image
//! seen from the detector looking at the source, and the same axes turn with `Rz(a) Rx(-b)`.
//! A file's PatientOrientation, when present, picks among the 8 axis-aligned orientations of
//! the detector (4 turns, mirrored or not) the one closest to its letters.
//!
//! fluoreg's own [`crate::CArm`] (the `carm` of a case file) keeps its meaning: it places the
//! **source**, at primary 0 anterior, and sees the image from the source. The same source
//! position is `CArm` primary `a + 180`, secondary `-b`; its image is the mirror of the DICOM
//! one. docs/carm-geometry.md shows both with a figure.

use nalgebra::{Point3, Rotation3, Vector3};

use crate::error::{Error, Result};
use crate::geometry::Camera;

/// The image's row and column directions as DICOM's PatientOrientation letters (L, R, A, P,
/// H, F; e.g. `L` and `F` for a PA chest film): `row` is the direction of increasing column
/// index (along a row), `column` that of increasing row index.
#[derive(Clone, Debug, PartialEq)]
pub struct PatientOrientation {
    /// Direction along a row (increasing column), e.g. `"L"`.
    pub row: String,
    /// Direction down a column (increasing row), e.g. `"F"`.
    pub column: String,
}

/// One letter's unit vector in LPS.
fn letter_direction(c: char) -> Option<Vector3<f64>> {
    Some(match c {
        'L' => Vector3::x(),
        'R' => -Vector3::x(),
        'P' => Vector3::y(),
        'A' => -Vector3::y(),
        'H' => Vector3::z(),
        'F' => -Vector3::z(),
        _ => return None,
    })
}

/// The dominant letters of a direction, largest component first (components under 1e-6 of
/// the largest dropped; at most three letters).
fn letters_of(v: &Vector3<f64>) -> String {
    let mut parts: Vec<(f64, char)> = (0..3)
        .map(|axis| {
            let c = v[axis];
            let letter = match (axis, c >= 0.0) {
                (0, true) => 'L',
                (0, false) => 'R',
                (1, true) => 'P',
                (1, false) => 'A',
                (2, true) => 'H',
                _ => 'F',
            };
            (c.abs(), letter)
        })
        .filter(|(m, _)| *m > 1e-6)
        .collect();
    parts.sort_by(|a, b| b.0.total_cmp(&a.0));
    parts.into_iter().map(|(_, l)| l).collect()
}

impl PatientOrientation {
    /// Parse the two values of PatientOrientation; each is one to three of L, R, A, P, H, F.
    pub fn new(row: &str, column: &str) -> Result<Self> {
        let o = Self {
            row: row.trim().to_ascii_uppercase(),
            column: column.trim().to_ascii_uppercase(),
        };
        o.directions()?;
        Ok(o)
    }

    /// The directions the letters name, each normalised (LPS).
    pub fn directions(&self) -> Result<(Vector3<f64>, Vector3<f64>)> {
        let parse = |name: &str, text: &str| -> Result<Vector3<f64>> {
            let bad = || {
                Error::invalid(
                    format!("PatientOrientation {name}"),
                    "1 to 3 of the letters L, R, A, P, H, F naming a direction",
                    text,
                )
            };
            if text.is_empty() || text.len() > 3 {
                return Err(bad());
            }
            let mut v = Vector3::zeros();
            for c in text.chars() {
                v += letter_direction(c).ok_or_else(bad)?;
            }
            if v.norm() < 0.5 {
                return Err(bad());
            }
            Ok(v.normalize())
        };
        let (row, column) = (parse("row", &self.row)?, parse("column", &self.column)?);
        // Rows and columns of an image run across each other: letters naming (nearly) one
        // axis for both, as `L\L` or `L\R`, name no image plane.
        if row.dot(&column).abs() > std::f64::consts::FRAC_1_SQRT_2 + 1e-9 {
            return Err(Error::invalid(
                "PatientOrientation",
                "row and column letters naming directions at least 45 degrees apart",
                format!("{}\\{}", self.row, self.column),
            ));
        }
        Ok((row, column))
    }

    /// The letters of two exact directions (the dominant components, largest first).
    pub fn of_directions(row: &Vector3<f64>, column: &Vector3<f64>) -> Self {
        Self {
            row: letters_of(row),
            column: letters_of(column),
        }
    }
}

/// A C-arm (or radiography) view as a DICOM header describes it; see the module documentation
/// for the frame and the angles. Distances in mm, angles in degrees.
#[derive(Clone, Debug, PartialEq)]
pub struct Positioner {
    /// DistanceSourceToPatient (0018,1111): source to isocentre, mm (SOD).
    pub source_to_isocentre_mm: f64,
    /// DistanceSourceToDetector (0018,1110): source to detector centre, mm (SID).
    pub source_to_detector_mm: f64,
    /// PositionerPrimaryAngle (0018,1510): the detector's longitude, LAO positive, degrees.
    pub primary_deg: f64,
    /// PositionerSecondaryAngle (0018,1511): the detector's latitude, cranial positive, degrees.
    pub secondary_deg: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// At the detector (ImagerPixelSpacing), `[between columns, between rows]`, mm.
    pub pixel_spacing_mm: [f64; 2],
    /// The image's row and column directions; `None` is the heads-up default (`L\F` at 0 / 0,
    /// turned with the C-arm).
    pub orientation: Option<PatientOrientation>,
}

/// The rotation taking the 0 / 0 position to angles `(a, b)`: `Rz(a) Rx(-b)`.
fn arm_rotation(primary_deg: f64, secondary_deg: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), primary_deg.to_radians())
        * Rotation3::from_axis_angle(&Vector3::x_axis(), -secondary_deg.to_radians())
}

/// The 8 axis-aligned detector orientations (column, row directions) of the default axes
/// `(a, b)`: 4 quarter turns, each direct or mirrored.
fn orientations(a: Vector3<f64>, b: Vector3<f64>) -> [(Vector3<f64>, Vector3<f64>); 8] {
    [
        (a, b),
        (-a, b),
        (a, -b),
        (-a, -b),
        (b, a),
        (-b, a),
        (b, -a),
        (-b, -a),
    ]
}

impl Positioner {
    /// The unit vector from the isocentre to the detector centre, LPS.
    pub fn detector_direction(&self) -> Vector3<f64> {
        arm_rotation(self.primary_deg, self.secondary_deg) * Vector3::new(0.0, -1.0, 0.0)
    }

    /// The source, LPS mm.
    pub fn source(&self) -> Point3<f64> {
        Point3::from(-self.detector_direction() * self.source_to_isocentre_mm)
    }

    /// The detector centre, LPS mm.
    pub fn detector_centre(&self) -> Point3<f64> {
        Point3::from(
            self.detector_direction() * (self.source_to_detector_mm - self.source_to_isocentre_mm),
        )
    }

    /// The heads-up directions of increasing column and row at these angles.
    pub fn default_axes(&self) -> (Vector3<f64>, Vector3<f64>) {
        let r = arm_rotation(self.primary_deg, self.secondary_deg);
        (r * Vector3::x(), r * -Vector3::z())
    }

    /// The directions of increasing column and row: the heads-up default, or the orientation
    /// of the 8 axis-aligned ones that best matches PatientOrientation's letters (an
    /// orientation whose letters lie along the beam is refused: it names no image direction).
    pub fn axes(&self) -> Result<(Vector3<f64>, Vector3<f64>)> {
        let (a, b) = self.default_axes();
        let Some(o) = &self.orientation else {
            return Ok((a, b));
        };
        let (row, column) = o.directions()?;
        let score = |(u, v): &(Vector3<f64>, Vector3<f64>)| u.dot(&row) + v.dot(&column);
        let best = orientations(a, b)
            .into_iter()
            .max_by(|x, y| score(x).total_cmp(&score(y)))
            .expect("eight candidates");
        if score(&best) < 0.5 {
            return Err(Error::invalid(
                "PatientOrientation",
                format!(
                    "row and column directions across the beam (the detector faces {})",
                    letters_of(&self.detector_direction())
                ),
                format!("{}\\{}", o.row, o.column),
            ));
        }
        Ok(best)
    }

    /// The range of PositionerPrimaryAngle (0018,1510), degrees (DICOM PS3.3 C.8.7.5.1.2).
    pub const PRIMARY_RANGE_DEG: std::ops::RangeInclusive<f64> = -180.0..=180.0;
    /// The range of PositionerSecondaryAngle (0018,1511), degrees (DICOM PS3.3 C.8.7.5.1.2).
    pub const SECONDARY_RANGE_DEG: std::ops::RangeInclusive<f64> = -90.0..=90.0;

    /// Check the values: distances finite with 0 < SOD < SID, angles finite with the primary in
    /// [`Self::PRIMARY_RANGE_DEG`] and the secondary in [`Self::SECONDARY_RANGE_DEG`] (the
    /// standard's ranges).
    pub fn validate(&self) -> Result<()> {
        let sod = self.source_to_isocentre_mm;
        let sid = self.source_to_detector_mm;
        if !(sod.is_finite() && sod > 0.0) {
            return Err(Error::invalid(
                "DistanceSourceToPatient",
                "a finite distance > 0 mm",
                sod,
            ));
        }
        if !(sid.is_finite() && sid > sod) {
            return Err(Error::invalid(
                "DistanceSourceToDetector",
                format!("a finite distance > DistanceSourceToPatient ({sod} mm)"),
                sid,
            ));
        }
        if !(self.primary_deg.is_finite() && Self::PRIMARY_RANGE_DEG.contains(&self.primary_deg)) {
            return Err(Error::invalid(
                "PositionerPrimaryAngle",
                "a finite angle in -180..=180 degrees",
                self.primary_deg,
            ));
        }
        if !(self.secondary_deg.is_finite()
            && Self::SECONDARY_RANGE_DEG.contains(&self.secondary_deg))
        {
            return Err(Error::invalid(
                "PositionerSecondaryAngle",
                "a finite angle in -90..=90 degrees",
                self.secondary_deg,
            ));
        }
        Ok(())
    }

    /// The camera of this view: source, detector centre on the image centre, the axes above.
    pub fn camera(&self) -> Result<Camera> {
        self.validate()?;
        let (u, v) = self.axes()?;
        let [su, sv] = self.pixel_spacing_mm;
        let first = self.detector_centre()
            - u * su * (self.width as f64 - 1.0) * 0.5
            - v * sv * (self.height as f64 - 1.0) * 0.5;
        Camera::from_detector(
            self.source(),
            first,
            u,
            v,
            self.width,
            self.height,
            self.pixel_spacing_mm,
        )
    }

    /// The positioner of a camera, where one exists: the principal ray through the isocentre
    /// (the world origin) and the image centre, and detector axes axis-aligned with the
    /// heads-up ones (PatientOrientation then says which of the 8). Angles are folded into
    /// the standard's ranges. Errors say what does not fit.
    pub fn from_camera(camera: &Camera) -> Result<Self> {
        let source = camera.source_in_world();
        let sod = source.coords.norm();
        if sod < 1e-6 {
            return Err(Error::invalid(
                "camera",
                "a source away from the isocentre",
                source,
            ));
        }
        let d = -source.coords / sod;
        let (w, h) = (camera.width(), camera.height());
        let centre = camera.pixel_in_world((w as f64 - 1.0) * 0.5, (h as f64 - 1.0) * 0.5);
        let along = (centre - source).normalize();
        if (along - d).norm() > 1e-6 {
            return Err(Error::invalid(
                "camera",
                "a principal ray through the isocentre and the image centre (a DICOM XA/DX \
                 positioner cannot state another)",
                (source, centre),
            ));
        }
        // Rounded to 1e-9 degrees: a header shows 30, not 29.999999999999996.
        let round = |a: f64| (a * 1e9).round() / 1e9;
        let secondary_deg = round(d.z.clamp(-1.0, 1.0).asin().to_degrees());
        let primary_deg = round(d.x.atan2(-d.y).to_degrees());
        let (u, v) = camera.detector_directions();
        let mut positioner = Self {
            source_to_isocentre_mm: (sod * 1e6).round() / 1e6,
            source_to_detector_mm: ((centre - source).norm() * 1e6).round() / 1e6,
            primary_deg,
            secondary_deg,
            width: w,
            height: h,
            pixel_spacing_mm: camera.pixel_spacing_mm(),
            orientation: None,
        };
        let (a, b) = positioner.default_axes();
        if !orientations(a, b)
            .iter()
            .any(|(x, y)| (x - u).norm() < 1e-6 && (y - v).norm() < 1e-6)
        {
            return Err(Error::invalid(
                "camera",
                "detector axes turned by a multiple of 90 degrees from the heads-up ones (a \
                 DICOM XA/DX positioner cannot state another rotation)",
                (u, v),
            ));
        }
        positioner.orientation = Some(PatientOrientation::of_directions(&u, &v));
        Ok(positioner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn positioner(primary: f64, secondary: f64) -> Positioner {
        Positioner {
            source_to_isocentre_mm: 750.0,
            source_to_detector_mm: 1200.0,
            primary_deg: primary,
            secondary_deg: secondary,
            width: 200,
            height: 160,
            pixel_spacing_mm: [0.8, 0.8],
            orientation: None,
        }
    }

    /// Built by hand from the standard's words, not from the module's formula: LAO 30 puts
    /// the detector 30 degrees from anterior towards the patient's left in the transaxial
    /// plane; CRA 20 lifts it 20 degrees towards the head.
    #[test]
    fn lao30_cra20_matches_the_standard_built_by_hand() {
        let p = positioner(30.0, 20.0);
        let (a, b) = (30f64.to_radians(), 20f64.to_radians());
        // Anterior is -y, the patient's left +x, the head +z (LPS).
        let anterior = Vector3::new(0.0, -1.0, 0.0);
        let left = Vector3::new(1.0, 0.0, 0.0);
        let head = Vector3::new(0.0, 0.0, 1.0);
        let in_transaxial_plane = anterior * a.cos() + left * a.sin();
        let detector_dir = in_transaxial_plane * b.cos() + head * b.sin();
        let source = Point3::from(-detector_dir * 750.0);
        let detector = Point3::from(detector_dir * 450.0);
        let cam = p.camera().unwrap();
        assert!((cam.source_in_world() - source).norm() < 1e-9);
        // The detector centre is the image centre and the principal point.
        let c = cam.pixel_in_world(99.5, 79.5);
        assert!((c - detector).norm() < 1e-9, "{c} vs {detector}");
        assert!((cam.sdd_mm() - 1200.0).abs() < 1e-9);
        // The detector is at the patient's left, anterior and cranial; the source opposite.
        assert!(detector.x > 0.0 && detector.y < 0.0 && detector.z > 0.0);
        // The isocentre projects onto the image centre.
        let iso = cam.project(&Point3::origin()).unwrap();
        assert!((iso.x - 99.5).abs() < 1e-9 && (iso.y - 79.5).abs() < 1e-9);
    }

    #[test]
    fn pa_film_is_seen_from_the_detector_with_the_patients_left_on_the_right() {
        // 0 / 0: the patient faces the detector; L\F heads-up.
        let p = positioner(0.0, 0.0);
        let cam = p.camera().unwrap();
        assert!(cam.is_mirrored());
        assert!((cam.source_in_world() - Point3::new(0.0, 750.0, 0.0)).norm() < 1e-9);
        let left = cam.project(&Point3::new(30.0, 0.0, 0.0)).unwrap();
        let head = cam.project(&Point3::new(0.0, 0.0, 30.0)).unwrap();
        assert!(left.x > 99.5 + 1.0 && (left.y - 79.5).abs() < 1e-9);
        assert!(head.y < 79.5 - 1.0 && (head.x - 99.5).abs() < 1e-9);
        // The same view given as letters, and its mirror.
        let lf = Positioner {
            orientation: Some(PatientOrientation::new("L", "F").unwrap()),
            ..p.clone()
        };
        assert_eq!(lf.camera().unwrap(), cam);
        let rf = Positioner {
            orientation: Some(PatientOrientation::new("R", "F").unwrap()),
            ..p
        };
        let cam = rf.camera().unwrap();
        assert!(!cam.is_mirrored());
        assert!(cam.project(&Point3::new(30.0, 0.0, 0.0)).unwrap().x < 99.5 - 1.0);
    }

    #[test]
    fn letters_pick_the_detector_turn_at_oblique_angles() {
        let p = Positioner {
            orientation: Some(PatientOrientation::new("F", "R").unwrap()),
            ..positioner(-60.0, 10.0)
        };
        let (u, v) = p.axes().unwrap();
        let (a, b) = p.default_axes();
        assert!((u - b).norm() < 1e-12 && (v + a).norm() < 1e-12);
        // Letters along the beam name no image direction (both along it: one axis for rows
        // and columns, refused as the letters are read, and by the camera too).
        assert!(PatientOrientation::new("A", "P").is_err());
        let along = Positioner {
            orientation: Some(PatientOrientation {
                row: "A".into(),
                column: "P".into(),
            }),
            ..positioner(0.0, 0.0)
        };
        assert!(along.camera().is_err());
        assert!(PatientOrientation::new("LX", "F").is_err());
        assert!(PatientOrientation::new("LR", "F").is_err());
        // Rows and columns along one axis name no image plane; 45 degrees apart still do.
        for (r, c) in [("L", "L"), ("L", "R"), ("FFL", "F")] {
            let e = PatientOrientation::new(r, c).unwrap_err().to_string();
            assert!(e.contains("45 degrees"), "{r}\\{c}: {e}");
        }
        assert!(PatientOrientation::new("LA", "L").is_ok());
        assert!(PatientOrientation::new("FL", "F").is_ok());
    }

    #[test]
    fn cameras_round_trip_through_the_positioner() {
        for (a, b) in [
            (0.0, 0.0),
            (30.0, 20.0),
            (-60.0, 0.0),
            (90.0, -25.0),
            (180.0, 5.0),
        ] {
            for o in [None, Some(("R", "H")), Some(("F", "L"))] {
                let p = Positioner {
                    orientation: o.map(|(r, c)| PatientOrientation::new(r, c).unwrap()),
                    ..positioner(a, b)
                };
                let Ok(cam) = p.camera() else {
                    continue;
                };
                let back = Positioner::from_camera(&cam).unwrap();
                assert!((back.primary_deg - a).abs() < 1e-9 || (a == 180.0));
                assert!((back.secondary_deg - b).abs() < 1e-9);
                let again = back.camera().unwrap();
                let x = Point3::new(12.0, -30.0, 44.0);
                let (p1, p2) = (cam.project(&x).unwrap(), again.project(&x).unwrap());
                assert!((p1 - p2).norm() < 1e-6, "{a} {b} {o:?}: {p1} vs {p2}");
            }
        }
    }

    #[test]
    fn bad_values_are_named() {
        let mut p = positioner(0.0, 0.0);
        p.source_to_isocentre_mm = 0.0;
        assert!(p
            .camera()
            .unwrap_err()
            .to_string()
            .contains("DistanceSourceToPatient"));
        let mut p = positioner(f64::NAN, 0.0);
        assert!(p
            .camera()
            .unwrap_err()
            .to_string()
            .contains("PositionerPrimaryAngle"));
        p = positioner(0.0, 95.0);
        assert!(p
            .camera()
            .unwrap_err()
            .to_string()
            .contains("PositionerSecondaryAngle"));
        p = positioner(0.0, 0.0);
        p.source_to_detector_mm = 700.0;
        assert!(p
            .camera()
            .unwrap_err()
            .to_string()
            .contains("DistanceSourceToDetector"));
    }
}
