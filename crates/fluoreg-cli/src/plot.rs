//! Study plots with plotters, each written as PNG and SVG.
//!
//! plotters draws into memory (an RGB buffer, an SVG string) and `fluoreg-io` writes the
//! files atomically. Text in the PNGs uses DejaVu Sans, embedded by the `dejavu` crate, so
//! nothing depends on the fonts a machine has installed.

use std::io::Write;
use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Result};
use fluoreg::Image2;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

/// One named set of points.
pub struct Series {
    /// Legend text.
    pub name: String,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
}

/// What to draw.
pub enum Plot {
    /// Points per series, optionally with the line y = x.
    Scatter {
        /// Caption.
        title: String,
        /// Horizontal axis label, with units.
        x_label: String,
        /// Vertical axis label, with units.
        y_label: String,
        /// The point sets.
        series: Vec<Series>,
        /// Draw y = x (no improvement).
        diagonal: bool,
        /// Fix the vertical range to `[0, y_max]` (a zoom).
        y_max: Option<f64>,
    },
    /// Lines with markers, the vertical axis a percentage.
    Rate {
        /// Caption.
        title: String,
        /// Horizontal axis label, with units.
        x_label: String,
        /// Vertical axis label, with units.
        y_label: String,
        /// The curves.
        series: Vec<Series>,
    },
    /// Curves against time (any sign), each with an optional thin truth curve of its colour,
    /// and vertical marks (lost frames).
    Lines {
        /// Caption.
        title: String,
        /// Horizontal axis label, with units.
        x_label: String,
        /// Vertical axis label, with units.
        y_label: String,
        /// The curves.
        series: Vec<Series>,
        /// `truth[i]` is `series[i]`'s truth (empty: none known).
        truth: Vec<Series>,
        /// Horizontal positions to mark with a vertical line, and the marks' legend.
        marks: (Vec<f64>, String),
    },
}

const SIZE: (u32, u32) = (800, 600);
const FONT: &str = "sans-serif";

fn colour(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 6] = [
        RGBColor(214, 39, 40),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
    ];
    COLOURS[i % COLOURS.len()]
}

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is a valid TrueType file built into the binary; a failure here would leave
        // the PNGs without text, which `save_plot` cannot detect, so it is ignored.
        let _ = register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Write `plot` as `stem.png` and `stem.svg`.
pub fn save_plot(stem: &Path, plot: &Plot) -> Result<()> {
    let rgb = render_rgb(plot)?;
    let image = Image2::new(
        SIZE.0 as usize,
        SIZE.1 as usize,
        rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    )?;
    fluoreg_io::write_png_rgb(&stem.with_extension("png"), &image)?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        draw(&root, plot)?;
        root.present().map_err(|e| anyhow!("plot: {e}"))?;
    }
    fluoreg_io::atomic_write(&stem.with_extension("svg"), |w| w.write_all(svg.as_bytes()))?;
    Ok(())
}

/// The plot as `SIZE` RGB pixels, row-major.
fn render_rgb(plot: &Plot) -> Result<Vec<u8>> {
    register_fonts();
    let mut rgb = vec![255u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
        draw(&root, plot)?;
        root.present().map_err(|e| anyhow!("plot: {e}"))?;
    }
    Ok(rgb)
}

/// A range `[0, max]` that holds every value with a margin (at least `[0, 1]`).
fn axis_max(values: impl Iterator<Item = f64>) -> f64 {
    let m = values.filter(|v| v.is_finite()).fold(0.0f64, f64::max);
    if m > 0.0 {
        m * 1.05
    } else {
        1.0
    }
}

/// Title, axis labels and series of a plot.
fn parts(plot: &Plot) -> (&str, &str, &str, &[Series]) {
    match plot {
        Plot::Scatter {
            title,
            x_label,
            y_label,
            series,
            ..
        }
        | Plot::Rate {
            title,
            x_label,
            y_label,
            series,
        }
        | Plot::Lines {
            title,
            x_label,
            y_label,
            series,
            ..
        } => (title, x_label, y_label, series),
    }
}

/// The axes' ranges: `[0, x_max]`, and `[y_min, y_max]` the data's with a margin (from 0 but
/// for curves against time, which take any sign); a scatter with its diagonal is square, a
/// rate runs to 105 %.
fn ranges(plot: &Plot) -> (f64, f64, f64) {
    let series = parts(plot).3;
    let all = || series.iter().flat_map(|s| s.points.iter());
    let x_max = axis_max(all().map(|p| p.0));
    let y_max = match plot {
        Plot::Scatter { y_max: Some(m), .. } => *m,
        Plot::Scatter { diagonal: true, .. } => axis_max(all().map(|p| p.1)).max(x_max),
        Plot::Scatter { .. } => axis_max(all().map(|p| p.1)),
        Plot::Rate { .. } => 105.0,
        Plot::Lines { truth, .. } => {
            let ys: Vec<f64> = all()
                .chain(truth.iter().flat_map(|s| s.points.iter()))
                .map(|p| p.1)
                .filter(|v| v.is_finite())
                .collect();
            let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
            let pad = ((hi - lo) * 0.08).max(0.5);
            return (x_max, lo - pad, hi + pad);
        }
    };
    (x_max, 0.0, y_max)
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, plot: &Plot) -> Result<()> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e}");
    root.fill(&WHITE).map_err(e)?;
    let (title, x_label, y_label, series) = parts(plot);
    let (x_max, y_min, y_max) = ranges(plot);
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..x_max, y_min..y_max)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(e)?;
    if let Plot::Scatter { diagonal: true, .. } = plot {
        let end = x_max.min(y_max);
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (end, end)],
                BLACK.mix(0.4).stroke_width(1),
            ))
            .map_err(e)?
            .label("no change (y = x)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.mix(0.4)));
    }
    for (i, s) in series.iter().enumerate() {
        draw_series(&mut chart, plot, i, s, y_max)?;
    }
    if let Plot::Lines {
        marks: (marks, legend),
        ..
    } = plot
    {
        draw_marks(&mut chart, marks, legend, y_min, y_max)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .draw()
        .map_err(e)?;
    Ok(())
}

/// The chart every plot draws on.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draw series `i` of `plot` in its colour, as the plot's kind draws it.
fn draw_series<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    plot: &Plot,
    i: usize,
    s: &Series,
    y_max: f64,
) -> Result<()> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e}");
    let c = colour(i);
    let style = c.filled();
    let points: Vec<(f64, f64)> = s
        .points
        .iter()
        .copied()
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    match plot {
        Plot::Scatter { .. } => {
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|&p| Circle::new((p.0, p.1.min(y_max)), 4, c.mix(0.7).filled())),
                )
                .map_err(e)?
                .label(format!("{} ({} runs)", s.name, points.len()))
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, style));
        }
        Plot::Rate { .. } => {
            // Later curves are drawn thinner so that equal curves stay visible.
            let width: u32 = if i == 0 { 4 } else { 2 };
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    c.stroke_width(width),
                ))
                .map_err(e)?
                .label(s.name.clone())
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], c.stroke_width(width))
                });
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, width + 2, style)))
                .map_err(e)?;
        }
        Plot::Lines { truth, .. } => {
            chart
                .draw_series(LineSeries::new(points.iter().copied(), c.stroke_width(2)))
                .map_err(e)?
                .label(s.name.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
            if let Some(t) = truth.get(i) {
                let light = c.mix(0.45);
                chart
                    .draw_series(LineSeries::new(
                        t.points.iter().copied(),
                        light.stroke_width(1),
                    ))
                    .map_err(e)?
                    .label(t.name.clone())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], light));
            }
        }
    }
    Ok(())
}

/// Vertical lines at `marks`, red, with one legend entry.
fn draw_marks<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    marks: &[f64],
    legend: &str,
    y_min: f64,
    y_max: f64,
) -> Result<()> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e}");
    let red = RGBColor(200, 0, 0).mix(0.35);
    for (n, &m) in marks.iter().enumerate() {
        let drawn = chart
            .draw_series(LineSeries::new(
                [(m, y_min), (m, y_max)],
                red.stroke_width(1),
            ))
            .map_err(e)?;
        if n == 0 {
            drawn
                .label(legend.to_string())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], red));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_written_as_png_and_svg_with_their_text() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("scatter");
        let plot = Plot::Scatter {
            title: "Initial vs final mTRE".into(),
            x_label: "initial mTRE (mm)".into(),
            y_label: "final mTRE (mm)".into(),
            series: vec![Series {
                name: "mrf".into(),
                points: vec![(10.0, 0.3), (25.0, 0.4), (f64::NAN, 1.0)],
            }],
            diagonal: true,
            y_max: None,
        };
        save_plot(&stem, &plot).unwrap();
        let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
        assert!(svg.contains("initial mTRE (mm)") && svg.contains("mrf (2 runs)"));
        let png = std::fs::read(stem.with_extension("png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        // The caption is drawn with the embedded font: the band above the chart (margin 15
        // px, 20 px text) holds dark pixels.
        let rgb = render_rgb(&plot).unwrap();
        let dark = (0..35 * SIZE.0 as usize)
            .filter(|&i| rgb[3 * i] < 100 && rgb[3 * i + 1] < 100)
            .count();
        assert!(dark > 100, "{dark} dark pixels in the caption band");
    }
}
