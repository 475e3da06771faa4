//! The positioner of one frame: the overrides, the file's values, or what can be derived.

use fluoreg::{PatientOrientation, Positioner};

use super::{describe, Found, GeometryOverrides, XrayHeader};
use crate::IoError;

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
        let orientation = self.orientation(overrides, &mut notes, &mut need);
        if !missing.is_empty() {
            return Err(IoError::format(
                &self.path,
                format!("the geometry is incomplete: {}", missing.join("; ")),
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

    /// The patient orientation: the override's, else the file's. A missing one is taken as
    /// heads-up (noted); one the file states but that names no image plane (rows and columns
    /// along one axis) is not guessed at.
    fn orientation(
        &self,
        overrides: &GeometryOverrides,
        notes: &mut Vec<String>,
        need: &mut dyn FnMut(&str, &str, String),
    ) -> Option<PatientOrientation> {
        if let Some(o) = &overrides.patient_orientation {
            return Some(o.clone());
        }
        match &self.patient_orientation {
            Found::Implausible(_) => {
                need(
                    "PatientOrientation (0020,0020)",
                    "patient_orientation",
                    describe(&self.patient_orientation),
                );
                None
            }
            found => {
                let value = found.value();
                if value.is_none() {
                    notes.push(format!(
                        "PatientOrientation (0020,0020) {}: the image is taken as heads-up \
                         (L\\F at 0 / 0, turned with the C-arm)",
                        describe(found)
                    ));
                }
                value
            }
        }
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
}
