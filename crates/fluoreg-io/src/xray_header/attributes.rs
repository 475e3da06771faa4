//! Reading one attribute: numbers found, missing or implausible; spacings; the angles of
//! every frame; shutter and collimator outlines.

use dicom_core::header::HasLength;
use dicom_core::Tag;
use dicom_dictionary_std::tags;
use dicom_object::InMemDicomObject;
use fluoreg::Shutter;

use super::Found;
use crate::dicom::{float_opt, text};

/// Numbers of a multi-valued attribute; `Missing` when absent or empty.
pub(super) fn numbers(obj: &InMemDicomObject, tag: Tag) -> Found<Vec<f64>> {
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
pub(super) fn number_in(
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
pub(super) fn spacing(obj: &InMemDicomObject, tag: Tag) -> Found<[f64; 2]> {
    match numbers(obj, tag) {
        Found::Value(v)
            if v.len() == 2
                && v.iter()
                    .all(|&x| fluoreg::check_spacing("spacing", x).is_ok()) =>
        {
            Found::Value([v[1], v[0]])
        }
        Found::Value(v) => Found::Implausible(format!(
            "{}, expected two spacings in {}..={} mm",
            v.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join("\\"),
            fluoreg::PLAUSIBLE_SPACING_MM.start(),
            fluoreg::PLAUSIBLE_SPACING_MM.end()
        )),
        Found::Missing => Found::Missing,
        Found::Implausible(s) => Found::Implausible(s),
    }
}

/// An angle of every frame: the first frame's value plus the increments (one value: a constant
/// step per frame; one per frame: offsets from the first, PS3.3 C.8.7.5.1.3), or an enhanced
/// file's per-frame positioner sequence.
pub(super) fn frame_angles(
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
    let items =
        |tag: Tag| -> Option<&[InMemDicomObject]> { obj.element_opt(tag).ok().flatten()?.items() };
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
pub(super) fn outlines(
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
