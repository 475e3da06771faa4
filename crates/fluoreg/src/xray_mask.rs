//! Which pixels of an X-ray image show the patient: shutters and collimators as a DICOM
//! header states them ([`Shutter`]), and collimated borders and burned-in markers found in
//! the pixels ([`find_exclusions`]). Masks are `Image2<bool>`, `true` where a pixel is used.

use crate::error::{Error, Result};
use crate::volume::Image2;

/// A shutter or collimator outline in DICOM's pixel numbering: **1-based** rows and columns,
/// the first pixel `(1, 1)` (PS3.3 C.7.6.11 Display Shutter and the DX Collimator attributes: edges
/// "with respect to pixels in the image given as row / column"). Inside is what the shutter
/// leaves visible.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Shutter {
    /// Visible columns `left..=right` and rows `upper..=lower` (ShutterLeftVerticalEdge
    /// (0018,1602) ... ShutterLowerHorizontalEdge (0018,1608); the collimator's (0018,1702) ...
    /// (0018,1708)).
    Rectangle {
        /// Leftmost visible column.
        left: f64,
        /// Rightmost visible column.
        right: f64,
        /// Topmost visible row.
        upper: f64,
        /// Lowest visible row.
        lower: f64,
    },
    /// Visible within `radius` pixels of `(row, column)` (CenterOfCircularShutter (0018,1610),
    /// RadiusOfCircularShutter (0018,1612); the collimator's (0018,1710), (0018,1712)).
    Circle {
        /// Centre row.
        row: f64,
        /// Centre column.
        column: f64,
        /// Radius, pixels.
        radius: f64,
    },
    /// Visible inside the polygon of `(row, column)` vertices (VerticesOfThePolygonalShutter
    /// (0018,1620); the collimator's (0018,1720)); even-odd rule on pixel centres.
    Polygon(Vec<[f64; 2]>),
}

/// The most vertices a polygonal shutter may have.
pub const MAX_POLYGON_VERTICES: usize = 1000;

impl Shutter {
    /// Check the outline: finite numbers, `left <= right`, `upper <= lower`, a radius > 0, a
    /// polygon of at least 3 vertices.
    pub fn validate(&self) -> Result<()> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match self {
            Shutter::Rectangle {
                left,
                right,
                upper,
                lower,
            } => {
                if !finite(&[*left, *right, *upper, *lower]) || left > right || upper > lower {
                    return Err(Error::invalid(
                        "rectangular shutter",
                        "finite edges with left <= right and upper <= lower",
                        (left, right, upper, lower),
                    ));
                }
            }
            Shutter::Circle {
                row,
                column,
                radius,
            } => {
                if !finite(&[*row, *column, *radius]) || *radius <= 0.0 {
                    return Err(Error::invalid(
                        "circular shutter",
                        "a finite centre and a radius > 0 px",
                        (row, column, radius),
                    ));
                }
            }
            Shutter::Polygon(v) => {
                // Each pixel is tested against every edge: the count is bounded.
                if v.len() < 3 || v.len() > MAX_POLYGON_VERTICES || !v.iter().all(|p| finite(p)) {
                    return Err(Error::invalid(
                        "polygonal shutter",
                        "3 to 1000 finite (row, column) vertices",
                        v.len(),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Whether the 0-based pixel `(column u, row v)` is visible.
    pub fn contains(&self, u: usize, v: usize) -> bool {
        let (c, r) = (u as f64 + 1.0, v as f64 + 1.0);
        match self {
            Shutter::Rectangle {
                left,
                right,
                upper,
                lower,
            } => (*left..=*right).contains(&c) && (*upper..=*lower).contains(&r),
            Shutter::Circle {
                row,
                column,
                radius,
            } => (r - row).powi(2) + (c - column).powi(2) <= radius * radius,
            Shutter::Polygon(vertices) => {
                let mut inside = false;
                let n = vertices.len();
                for i in 0..n {
                    let [r1, c1] = vertices[i];
                    let [r2, c2] = vertices[(i + 1) % n];
                    if (r1 > r) != (r2 > r) && c < c1 + (r - r1) * (c2 - c1) / (r2 - r1) {
                        inside = !inside;
                    }
                }
                inside
            }
        }
    }

    /// Whether the outline reaches outside a `width x height` image (it is then clipped).
    pub fn exceeds(&self, width: usize, height: usize) -> bool {
        let (w, h) = (width as f64, height as f64);
        match self {
            Shutter::Rectangle {
                left,
                right,
                upper,
                lower,
            } => *left < 1.0 || *right > w || *upper < 1.0 || *lower > h,
            Shutter::Circle {
                row,
                column,
                radius,
            } => {
                column - radius < 1.0
                    || column + radius > w
                    || row - radius < 1.0
                    || row + radius > h
            }
            Shutter::Polygon(v) => v
                .iter()
                .any(|&[r, c]| !(1.0..=w).contains(&c) || !(1.0..=h).contains(&r)),
        }
    }
}

/// The pixels every shutter leaves visible (their intersection; all pixels with none), or an
/// error when they leave none.
pub fn shutter_mask(shutters: &[Shutter], width: usize, height: usize) -> Result<Image2<bool>> {
    for s in shutters {
        s.validate()?;
    }
    let data: Vec<bool> = (0..width * height)
        .map(|i| shutters.iter().all(|s| s.contains(i % width, i / width)))
        .collect();
    if !data.iter().any(|&v| v) {
        return Err(Error::invalid(
            "shutters",
            "an outline that leaves some of the image visible",
            format!("{shutters:?} on {width} x {height} px"),
        ));
    }
    Image2::new(width, height, data)
}

/// What [`find_exclusions`] found.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Exclusions {
    /// `true` where a pixel is used.
    pub mask: Image2<bool>,
    /// Collimated (constant or saturated) lines at each border: top, bottom, left, right.
    pub border_lines: [usize; 4],
    /// Small saturated regions (burned-in markers and text), masked with a 2-pixel margin.
    pub markers: usize,
    /// Pixels those regions cover, before the margin.
    pub marker_pixels: usize,
}

/// The fraction of a border line that must be constant or saturated to count as collimated.
const BORDER_LINE_FRACTION: f64 = 0.95;
/// At most this fraction of the image's height (width) is taken as a top or bottom (left or
/// right) border.
const MAX_BORDER_FRACTION: f64 = 0.4;
/// A found collimated border is widened by this fraction of the side (at least 2 pixels).
const BORDER_MARGIN_FRACTION: f64 = 0.015;
/// A saturated region of at most this fraction of the image is a marker.
const MAX_MARKER_FRACTION: f64 = 0.02;
/// A level counts as saturated when at least this many pixels share it (a rendered image's
/// single brightest pixel is no saturation).
const MIN_SATURATED_PIXELS: usize = 9;

/// Find what in an image carries no projection of the patient, from the pixels alone:
///
/// - **collimated borders**: from each edge inwards, lines (rows or columns) of which at least
///   95 % is one constant value (within 1e-3 of the image's range) or saturated, stopping at
///   the first other line and at 40 % of the image; the mask leaves out a margin of 1.5 % of
///   the side (at least 2 pixels) more (penumbra, edge-enhancement halos);
/// - **burned-in markers and text**: 4-connected regions of saturated pixels (the image's
///   maximum or minimum, where at least 9 pixels share it) covering at most 2 % of the image,
///   masked with a 2-pixel margin.
///
/// An image with no saturated level and no constant border (a DRR) keeps every pixel.
pub fn find_exclusions(image: &Image2<f32>) -> Exclusions {
    let (w, h) = (image.width, image.height);
    let (lo, hi) = image
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let range = (hi - lo).max(f32::MIN_POSITIVE);
    let tol = 1e-6 * range;
    let count = |level: f32| {
        image
            .data
            .iter()
            .filter(|v| (**v - level).abs() <= tol)
            .count()
    };
    let sat_hi = count(hi) >= MIN_SATURATED_PIXELS;
    let sat_lo = count(lo) >= MIN_SATURATED_PIXELS;
    let saturated = |v: f32| (sat_hi && (v - hi).abs() <= tol) || (sat_lo && (v - lo).abs() <= tol);
    let collimated = |values: &mut dyn Iterator<Item = f32>| {
        let line: Vec<f32> = values.collect();
        let mut sorted = line.clone();
        sorted.sort_by(f32::total_cmp);
        let median = sorted[sorted.len() / 2];
        let n = line.len() as f64;
        let near = line
            .iter()
            .filter(|v| (**v - median).abs() <= 1e-3 * range)
            .count();
        let sat = line.iter().filter(|v| saturated(**v)).count();
        near as f64 >= BORDER_LINE_FRACTION * n || sat as f64 >= BORDER_LINE_FRACTION * n
    };
    let run = |n: usize, line: &dyn Fn(usize) -> bool| {
        let cap = (n as f64 * MAX_BORDER_FRACTION) as usize;
        (0..cap).take_while(|&i| line(i)).count()
    };
    let row = |v: usize| collimated(&mut (0..w).map(|u| image.get(u, v)));
    let col = |u: usize| collimated(&mut (0..h).map(|v| image.get(u, v)));
    let border_lines = [
        run(h, &|i| row(i)),
        run(h, &|i| row(h - 1 - i)),
        run(w, &|i| col(i)),
        run(w, &|i| col(w - 1 - i)),
    ];
    // A found border is widened by a margin: the blades' penumbra and the halo that a
    // vendor's edge enhancement leaves along them carry no anatomy either.
    let widen = |lines: usize, side: usize| {
        if lines == 0 {
            0
        } else {
            (lines + ((BORDER_MARGIN_FRACTION * side as f64).ceil() as usize).max(2)).min(side / 2)
        }
    };
    let [top, bottom, left, right] = [
        widen(border_lines[0], h),
        widen(border_lines[1], h),
        widen(border_lines[2], w),
        widen(border_lines[3], w),
    ];
    let inside = |u: usize, v: usize| v >= top && v + bottom < h && u >= left && u + right < w;
    let mut mask: Vec<bool> = (0..w * h).map(|i| inside(i % w, i / w)).collect();
    let (markers, marker_pixels) = mask_markers(image, &mut mask, &|u, v| {
        inside(u, v) && saturated(image.get(u, v))
    });
    Exclusions {
        mask: Image2::new(w, h, mask).expect("the image's size"),
        border_lines,
        markers,
        marker_pixels,
    }
}

/// Mask the small 4-connected regions of `is_saturated` pixels with a 2-pixel margin; returns
/// the regions and pixels masked.
fn mask_markers(
    image: &Image2<f32>,
    mask: &mut [bool],
    is_saturated: &dyn Fn(usize, usize) -> bool,
) -> (usize, usize) {
    let (w, h) = (image.width, image.height);
    let max_pixels = ((w * h) as f64 * MAX_MARKER_FRACTION) as usize;
    let mut seen = vec![false; w * h];
    let (mut markers, mut pixels) = (0, 0);
    for start in 0..w * h {
        if seen[start] || !is_saturated(start % w, start / w) {
            continue;
        }
        let mut region = vec![start];
        seen[start] = true;
        let mut k = 0;
        while k < region.len() {
            let i = region[k];
            k += 1;
            let (u, v) = (i % w, i / w);
            let next = [
                (u > 0).then(|| i - 1),
                (u + 1 < w).then(|| i + 1),
                (v > 0).then(|| i - w),
                (v + 1 < h).then(|| i + w),
            ];
            for j in next.into_iter().flatten() {
                if !seen[j] && is_saturated(j % w, j / w) {
                    seen[j] = true;
                    region.push(j);
                }
            }
        }
        if region.len() > max_pixels {
            continue;
        }
        markers += 1;
        pixels += region.len();
        for &i in &region {
            let (u, v) = ((i % w) as isize, (i / w) as isize);
            for dv in -2..=2 {
                for du in -2..=2 {
                    let (x, y) = (u + du, v + dv);
                    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                        mask[y as usize * w + x as usize] = false;
                    }
                }
            }
        }
    }
    (markers, pixels)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Image2<f32> {
        let data = (0..w * h)
            .map(|i| ((i % w) as f32 * 0.37 + (i / w) as f32 * 0.11).sin() + 2.0)
            .collect();
        Image2::new(w, h, data).unwrap()
    }

    #[test]
    fn shutters_use_dicoms_one_based_pixels() {
        let r = Shutter::Rectangle {
            left: 2.0,
            right: 4.0,
            upper: 1.0,
            lower: 3.0,
        };
        let m = shutter_mask(std::slice::from_ref(&r), 6, 5).unwrap();
        let visible: Vec<(usize, usize)> = (0..30)
            .filter(|i| m.data[*i])
            .map(|i| (i % 6, i / 6))
            .collect();
        // Columns 2..=4 (1-based) are 1..=3 0-based, rows 1..=3 are 0..=2.
        assert_eq!(visible.len(), 9);
        assert!(visible.iter().all(|&(u, v)| (1..=3).contains(&u) && v <= 2));
        assert!(!r.exceeds(6, 5));
        let c = Shutter::Circle {
            row: 3.0,
            column: 3.0,
            radius: 1.0,
        };
        let m = shutter_mask(std::slice::from_ref(&c), 5, 5).unwrap();
        assert_eq!(m.data.iter().filter(|v| **v).count(), 5);
        assert!(!c.exceeds(5, 5));
        // A triangle: half of a square.
        let t = Shutter::Polygon(vec![[0.5, 0.5], [0.5, 10.5], [10.5, 0.5]]);
        let m = shutter_mask(&[t], 10, 10).unwrap();
        let n = m.data.iter().filter(|v| **v).count();
        assert!((45..=55).contains(&n), "{n}");
    }

    #[test]
    fn shutters_are_intersected_clipped_and_checked() {
        let wide = Shutter::Rectangle {
            left: -184.0,
            right: 4.0,
            upper: 2.0,
            lower: 99.0,
        };
        assert!(wide.exceeds(10, 10));
        let m = shutter_mask(std::slice::from_ref(&wide), 10, 10).unwrap();
        assert_eq!(m.data.iter().filter(|v| **v).count(), 4 * 9);
        let far = Shutter::Circle {
            row: 100.0,
            column: 100.0,
            radius: 3.0,
        };
        let e = shutter_mask(&[wide, far], 10, 10).unwrap_err();
        assert!(e.to_string().contains("visible"), "{e}");
        let bad = Shutter::Rectangle {
            left: 5.0,
            right: 4.0,
            upper: 1.0,
            lower: f64::NAN,
        };
        assert!(shutter_mask(&[bad], 10, 10).is_err());
    }

    #[test]
    fn a_rendered_image_keeps_every_pixel() {
        let e = find_exclusions(&ramp(64, 48));
        assert_eq!(e.border_lines, [0; 4]);
        assert_eq!(e.markers, 0);
        assert!(e.mask.data.iter().all(|&v| v));
    }

    #[test]
    fn collimated_borders_and_a_burned_in_marker_are_found() {
        let mut img = ramp(80, 60);
        let hi = 10.0;
        for v in 0..60 {
            for u in 0..80 {
                let border = !(5..57).contains(&v) || u < 7;
                let marker = (40..46).contains(&u) && (20..24).contains(&v);
                if border || marker {
                    img.data[v * 80 + u] = hi;
                }
            }
        }
        let e = find_exclusions(&img);
        assert_eq!(e.border_lines, [5, 3, 7, 0]);
        assert_eq!(e.markers, 1);
        assert_eq!(e.marker_pixels, 24);
        // The marker and a 2-pixel margin are masked, the rest of the inside kept.
        assert!(!e.mask.get(38, 18) && !e.mask.get(47, 25));
        assert!(e.mask.get(37, 18) && e.mask.get(50, 30));
        assert!(!e.mask.get(3, 30) && !e.mask.get(30, 58));
        // A constant (not saturated) border counts too.
        let mut img = ramp(40, 40);
        for v in 0..40 {
            img.data[v * 40 + 39] = 2.5;
        }
        assert_eq!(find_exclusions(&img).border_lines, [0, 0, 0, 1]);
    }
}
