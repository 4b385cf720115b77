//! Line, dashed-line and scatter charts to PNG, in pure Rust: `plotters` drawing into memory with
//! an embedded DejaVu Sans font (no font-kit, no fontconfig, no system libraries), encoded by the
//! `png` crate and written atomically.
//!
//! ```no_run
//! use xcav_plot::{render_png, Chart, Series, Style};
//! let chart = Chart {
//!     title: "latency".into(),
//!     x_label: "µs".into(),
//!     y_label: "fraction ≤ x".into(),
//!     x_log: true,
//!     y_log: false,
//!     series: vec![Series {
//!         name: "hop".into(),
//!         points: vec![(10.0, 0.5), (100.0, 1.0)],
//!         style: Style::Line,
//!     }],
//! };
//! render_png(&chart, std::path::Path::new("cdf.png"), 900, 600)?;
//! # Ok::<(), xcav_plot::PlotError>(())
//! ```
//!
//! Several charts stacked in one image, e.g. a tracking plot above a scatter of its error:
//!
//! ```no_run
//! use xcav_plot::{render_panels_png, Chart, Series, Style};
//! let t: Vec<f64> = (0..1000).map(|i| i as f64 * 0.01).collect();
//! let signal = |gain: f64| -> Vec<(f64, f64)> { t.iter().map(|&t| (t, gain * t.sin())).collect() };
//! let tracking = Chart {
//!     title: "boom angle".into(),
//!     x_label: "t [s]".into(),
//!     y_label: "angle [rad]".into(),
//!     series: vec![
//!         Series { name: "reference".into(), points: signal(1.0), style: Style::Dashed },
//!         // `Series::default()` is a solid line.
//!         Series { name: "measured".into(), points: signal(0.9), ..Series::default() },
//!     ],
//!     ..Chart::default()
//! };
//! let error = Chart {
//!     title: "tracking error".into(),
//!     x_label: "t [s]".into(),
//!     y_label: "error [rad]".into(),
//!     series: vec![Series { name: "error".into(), points: signal(0.1), style: Style::Points }],
//!     ..Chart::default()
//! };
//! render_panels_png(&[tracking, error], std::path::Path::new("fig.png"), 1000, 900)?;
//! # Ok::<(), xcav_plot::PlotError>(())
//! ```
#![warn(missing_docs)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

/// DejaVu Sans 2.37; its license is `fonts/LICENSE-DejaVu.txt`.
static FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
/// The family plotters asks for by default (mesh labels), so every text uses the embedded font.
const FAMILY: &str = "sans-serif";
/// Smallest accepted image side in px: below it the label areas leave no room for the plot.
pub const MIN_SIDE: u32 = 200;
/// Largest accepted image side in px (bounds the in-memory RGB buffer).
pub const MAX_SIDE: u32 = 16_384;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub enum Style {
    /// A solid line through the points in the given order (the default).
    #[default]
    Line,
    /// A dashed line through the points in the given order.
    Dashed,
    /// A small filled dot at every point and no connecting line (a scatter plot).
    Points,
}

/// One series of a chart: a line, a dashed line or a set of dots.
///
/// `Series::default()` is an unnamed, empty series drawn as a solid line.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// (x, y) points, drawn in the given order; NaN, infinite and (on log axes) non-positive
    /// coordinates are skipped.
    pub points: Vec<(f64, f64)>,
    /// Solid line, dashed line or dots. A line series with a single point shows it as a dot.
    pub style: Style,
}

/// A chart: title, axis labels, axis scales and the series to draw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Chart {
    /// Caption above the plot.
    pub title: String,
    /// Label of the x axis.
    pub x_label: String,
    /// Label of the y axis.
    pub y_label: String,
    /// Logarithmic x axis (points with x ≤ 0 are skipped).
    pub x_log: bool,
    /// Logarithmic y axis (points with y ≤ 0 are skipped).
    pub y_log: bool,
    /// The series, each in its own colour, in legend order.
    pub series: Vec<Series>,
}

/// Why a chart could not be rendered; every variant names the requested file.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// There is no series: the chart has none, or there is no chart at all.
    #[error("{path}: nothing to plot: no series")]
    Empty {
        /// The requested file.
        path: PathBuf,
    },
    /// No series has a point that can be drawn on the chart's axes.
    #[error(
        "{path}: no plottable points (NaN and infinite values are skipped, and values ≤ 0 on log axes)"
    )]
    NoPoints {
        /// The requested file.
        path: PathBuf,
    },
    /// The requested image size is outside `MIN_SIDE..=MAX_SIDE`, or (stacked panels) leaves a
    /// panel less than `MIN_SIDE` high.
    #[error("{path}: image size {width}×{height} px {}", size_rule(*.panels))]
    Size {
        /// The requested file.
        path: PathBuf,
        /// Requested width in px.
        width: u32,
        /// Requested height in px.
        height: u32,
        /// Number of panels stacked in the image (1 for [`render_png`]).
        panels: usize,
    },
    /// The data span more than an f64 axis can hold (e.g. −1e308 to 1e308).
    #[error("{path}: the {axis} axis range {lo} .. {hi} cannot be drawn")]
    Range {
        /// The requested file.
        path: PathBuf,
        /// `x` or `y`.
        axis: &'static str,
        /// Smallest value.
        lo: f64,
        /// Largest value.
        hi: f64,
    },
    /// The embedded font could not be registered with plotters.
    #[error("{path}: the embedded font could not be loaded")]
    Font {
        /// The requested file.
        path: PathBuf,
    },
    /// Drawing or PNG encoding failed.
    #[error("{path}: rendering failed: {reason}")]
    Render {
        /// The requested file.
        path: PathBuf,
        /// What plotters or the encoder reported.
        reason: String,
    },
    /// Writing the file failed; the final name was not touched.
    #[error("{path}: {op}: {source}")]
    Io {
        /// The requested file.
        path: PathBuf,
        /// What was being done, e.g. `writing /tmp/a.png.part`.
        op: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// Renders `chart` as a `width × height` PNG at `path`.
///
/// Axis ranges follow the data (with a small margin); log axes skip non-positive points. The
/// image is drawn in memory, written to `<path>.part` and renamed onto `path`, so a failure never
/// leaves a partial file under the final name (an existing file there stays as it was).
///
/// # Errors
///
/// [`PlotError::Size`] if a side is outside `MIN_SIDE..=MAX_SIDE`, [`PlotError::Empty`] if the
/// chart has no series, [`PlotError::NoPoints`] / [`PlotError::Range`] if its data cannot be
/// drawn, and [`PlotError::Font`], [`PlotError::Render`] or [`PlotError::Io`] if drawing or
/// writing fails.
pub fn render_png(chart: &Chart, path: &Path, width: u32, height: u32) -> Result<(), PlotError> {
    let png = encode(std::slice::from_ref(chart), path, width, height)?;
    write_atomically(path, &png)
}

/// Renders `charts` stacked top to bottom as panels of one `width × height` PNG at `path`.
///
/// Every panel is a complete chart as [`render_png`] draws it (its own title, axes, ranges,
/// colours and legend); the panels share the width and split the height evenly (sizes differ
/// by at most one pixel when `height` is not a multiple of the number of panels). The file is
/// written atomically like [`render_png`]'s.
///
/// # Errors
///
/// As [`render_png`], where the size limits apply to the whole image, plus:
/// [`PlotError::Empty`] if `charts` is empty (or any chart has no series), and
/// [`PlotError::Size`] if a panel would be less than [`MIN_SIDE`] high, i.e. if
/// `height / charts.len() < MIN_SIDE`. Nothing is written unless every panel can be drawn.
pub fn render_panels_png(
    charts: &[Chart],
    path: &Path,
    width: u32,
    height: u32,
) -> Result<(), PlotError> {
    let png = encode(charts, path, width, height)?;
    write_atomically(path, &png)
}

/// The size rule broken by a [`PlotError::Size`] for `panels` stacked panels.
fn size_rule(panels: usize) -> String {
    if panels > 1 {
        format!(
            "for {panels} panels: each side must be within {MIN_SIDE}..={MAX_SIDE} px \
             and each panel at least {MIN_SIDE} px high"
        )
    } else {
        format!("is outside {MIN_SIDE}..={MAX_SIDE} px per side")
    }
}

/// A series as drawn: its colour index and its plottable points.
struct Line<'a> {
    colour: usize,
    series: &'a Series,
    points: Vec<(f64, f64)>,
}

/// A chart checked and ready to draw: its plottable series, axis ranges and legend corner.
struct Panel<'a> {
    chart: &'a Chart,
    lines: Vec<Line<'a>>,
    x: (f64, f64),
    y: (f64, f64),
    corner: SeriesLabelPosition,
}

/// Checks the sizes and the data, then draws `charts` as stacked panels and encodes the PNG,
/// touching no file. One chart is one panel filling the image.
fn encode(charts: &[Chart], path: &Path, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    let p = || path.to_path_buf();
    let size_error = || PlotError::Size {
        path: p(),
        width,
        height,
        panels: charts.len(),
    };
    if !(MIN_SIDE..=MAX_SIDE).contains(&width) || !(MIN_SIDE..=MAX_SIDE).contains(&height) {
        return Err(size_error());
    }
    if charts.is_empty() {
        return Err(PlotError::Empty { path: p() });
    }
    // The shortest panel (split_evenly gives the remainder rows to the first panels).
    if (height as usize / charts.len()) < MIN_SIDE as usize {
        return Err(size_error());
    }
    let panels = charts
        .iter()
        .map(|chart| prepare(chart, path))
        .collect::<Result<Vec<_>, _>>()?;
    register_font().map_err(|()| PlotError::Font { path: p() })?;

    // Both sides are ≤ MAX_SIDE, so the product fits easily.
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    let drawn = {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        // A panic inside plotters must not escape to the caller: report it as a render error.
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let areas = root.split_evenly((panels.len(), 1));
            for (area, panel) in areas.iter().zip(&panels) {
                draw_panel(area, panel)?;
            }
            root.present().map_err(|e| e.to_string())
        }))
        .unwrap_or_else(|_| Err("the plotting library panicked".into()))
    };
    drawn.map_err(|reason| PlotError::Render { path: p(), reason })?;

    let mut png = Vec::new();
    let mut encoder = png::Encoder::new(&mut png, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .and_then(|mut w| w.write_image_data(&rgb))
        .map_err(|e| PlotError::Render {
            path: p(),
            reason: format!("PNG encoding: {e}"),
        })?;
    Ok(png)
}

/// Picks the plottable points of `chart` and works out its axis ranges and legend corner.
fn prepare<'a>(chart: &'a Chart, path: &Path) -> Result<Panel<'a>, PlotError> {
    let p = || path.to_path_buf();
    if chart.series.is_empty() {
        return Err(PlotError::Empty { path: p() });
    }
    let keep = |&(x, y): &(f64, f64)| {
        x.is_finite() && y.is_finite() && (!chart.x_log || x > 0.0) && (!chart.y_log || y > 0.0)
    };
    // Series without plottable points are left out of plot and legend.
    let lines: Vec<Line<'_>> = chart
        .series
        .iter()
        .enumerate()
        .map(|(colour, series)| Line {
            colour,
            series,
            points: series.points.iter().copied().filter(keep).collect(),
        })
        .filter(|l| !l.points.is_empty())
        .collect();
    if lines.is_empty() {
        return Err(PlotError::NoPoints { path: p() });
    }
    let all = || lines.iter().flat_map(|l| l.points.iter().copied());
    let x =
        axis_range(all().map(|(x, _)| x), chart.x_log).map_err(|(lo, hi)| PlotError::Range {
            path: p(),
            axis: "x",
            lo,
            hi,
        })?;
    let y =
        axis_range(all().map(|(_, y)| y), chart.y_log).map_err(|(lo, hi)| PlotError::Range {
            path: p(),
            axis: "y",
            lo,
            hi,
        })?;
    let corner = legend_corner(&lines, (x.0, x.1, chart.x_log), (y.0, y.1, chart.y_log));
    Ok(Panel {
        chart,
        lines,
        x,
        y,
        corner,
    })
}

/// Draws one panel on `area`, whatever its pair of linear / log axes.
fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    panel: &Panel<'_>,
) -> Result<(), String> {
    let (xs, ys) = (panel.x.0..panel.x.1, panel.y.0..panel.y.1);
    match (panel.chart.x_log, panel.chart.y_log) {
        (false, false) => draw(area, panel, xs, ys),
        (true, false) => draw(area, panel, xs.log_scale(), ys),
        (false, true) => draw(area, panel, xs, ys.log_scale()),
        (true, true) => draw(area, panel, xs.log_scale(), ys.log_scale()),
    }
}

/// Registers the embedded font once per process; the outcome is remembered.
fn register_font() -> Result<(), ()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(())
    }
}

/// Drawing range of one axis, with a small margin; `Err((lo, hi))` when it cannot be drawn.
fn axis_range(values: impl Iterator<Item = f64>, log: bool) -> Result<(f64, f64), (f64, f64)> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    const MARGIN: f64 = 0.03;
    let range = if log {
        // Margins in decades, so they look the same as on a linear axis.
        let (l, h) = (lo.ln(), hi.ln());
        let pad = if h > l {
            (h - l) * MARGIN
        } else {
            std::f64::consts::LN_2
        };
        let (a, b) = ((l - pad).exp(), (h + pad).exp());
        // Near the ends of the f64 range the margin would under- or overflow: drop it.
        if a > 0.0 && b.is_finite() {
            (a, b)
        } else if h > l {
            (lo, hi)
        } else {
            (lo * 0.5, hi * 2.0)
        }
    } else {
        let span = hi - lo;
        let pad = if span > 0.0 {
            span * MARGIN
        } else {
            (lo.abs() * 0.05).max(1.0)
        };
        (lo - pad, hi + pad)
    };
    let ok = range.0.is_finite()
        && range.1.is_finite()
        && range.0 < range.1
        && (range.1 - range.0).is_finite()
        && (!log || (range.0 > 0.0 && (range.1 / range.0).is_finite()));
    if ok {
        Ok(range)
    } else {
        Err((lo, hi))
    }
}

/// The series colour for index `i`: Tableau 10, then hues spread by the golden ratio.
fn colour(i: usize) -> RGBColor {
    const TAB10: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    match TAB10.get(i) {
        Some(&(r, g, b)) => RGBColor(r, g, b),
        None => {
            let h = ((i - TAB10.len()) as f64 * 0.618_033_988_75 + 0.05).fract();
            hsl_to_rgb(h, 0.65, 0.45)
        }
    }
}

/// HSL (all in 0..1) to RGB.
fn hsl_to_rgb(h: f64, s: f64, l: f64) -> RGBColor {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let hp = h * 6.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let q = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    RGBColor(q(r), q(g), q(b))
}

/// The plot corner with the fewest data points, so the legend hides as little as possible.
fn legend_corner(
    lines: &[Line<'_>],
    (x_lo, x_hi, x_log): (f64, f64, bool),
    (y_lo, y_hi, y_log): (f64, f64, bool),
) -> SeriesLabelPosition {
    let unit = |v: f64, lo: f64, hi: f64, log: bool| {
        if log {
            (v.ln() - lo.ln()) / (hi.ln() - lo.ln())
        } else {
            (v - lo) / (hi - lo)
        }
    };
    // Counts in the corners: upper right, upper left, lower right, lower left (preference order).
    let mut counts = [0usize; 4];
    for (x, y) in lines.iter().flat_map(|l| l.points.iter().copied()) {
        let (u, v) = (unit(x, x_lo, x_hi, x_log), unit(y, y_lo, y_hi, y_log));
        let (left, right, low, high) = (u < 0.4, u > 0.6, v < 0.4, v > 0.6);
        counts[0] += usize::from(right && high);
        counts[1] += usize::from(left && high);
        counts[2] += usize::from(right && low);
        counts[3] += usize::from(left && low);
    }
    let best = (0..4).min_by_key(|&i| counts[i]).unwrap_or(0);
    [
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::LowerRight,
        SeriesLabelPosition::LowerLeft,
    ][best]
        .clone()
}

/// Compact tick label: plain decimals for moderate magnitudes, scientific (up to four significant
/// digits) otherwise. Values with magnitude ≤ `zero_below` are shown as `0`: a tick meant to be
/// zero often comes out as ±1e-17 from the range arithmetic.
fn tick_label(v: f64, zero_below: f64) -> String {
    let a = v.abs();
    if a == 0.0 || a <= zero_below {
        "0".into()
    } else if !(1e-3..1e6).contains(&a) {
        let s = format!("{v:.3e}");
        let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
        let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
        format!("{mantissa}e{exponent}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

/// Offsets in px of the 1 px lines that make up a 2 px wide line. plotters' own wide lines are
/// polygons whose inner corners shoot far out at the sharp turns of noisy data; these cannot.
const BRUSH: [(i32, i32); 4] = [(0, 0), (1, 0), (0, 1), (1, 1)];
/// Dash and gap lengths in px of a [`Style::Dashed`] line.
const DASH: (f64, f64) = (8.0, 5.0);
/// Radius in px of the dots of a [`Style::Points`] series.
const DOT_RADIUS: u32 = 2;
/// Radius in px of the dot that marks a line series with a single point (or pixel).
const LONE_POINT_RADIUS: u32 = 4;

/// Draws background, mesh, series and legend of `panel` on `area` with the given axes.
fn draw<X, Y>(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    panel: &Panel<'_>,
    x: X,
    y: Y,
) -> Result<(), String>
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let chart = panel.chart;
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    area.fill(&WHITE).map_err(err)?;
    let mut ctx = ChartBuilder::on(area)
        .caption(&chart.title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x, y)
        .map_err(err)?;
    // On linear axes, ticks within a billionth of the span of zero are zero.
    let zero_below = |(lo, hi): (f64, f64), log: bool| if log { 0.0 } else { (hi - lo) * 1e-9 };
    let (x_zero, y_zero) = (
        zero_below(panel.x, chart.x_log),
        zero_below(panel.y, chart.y_log),
    );
    let x_fmt = |v: &f64| tick_label(*v, x_zero);
    let y_fmt = |v: &f64| tick_label(*v, y_zero);
    ctx.configure_mesh()
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for Line {
        colour: i,
        series: s,
        points: pts,
    } in &panel.lines
    {
        let line = colour(*i).stroke_width(2);
        let dot = colour(*i).filled();
        let anno = match s.style {
            Style::Points => {
                let pixels = distinct_pixels(pts, |p| ctx.backend_coord(p));
                ctx.draw_series(pixels.into_iter().map(|p| Circle::new(p, DOT_RADIUS, dot)))
                    .map_err(err)?
            }
            Style::Line | Style::Dashed => {
                let base = area.get_base_pixel();
                let mut path: Vec<(i32, i32)> = pts
                    .iter()
                    .map(|p| {
                        let (x, y) = ctx.backend_coord(p);
                        (x - base.0, y - base.1)
                    })
                    .collect();
                path.dedup();
                stroke(area, &path, s.style == Style::Dashed, colour(*i))?;
                // Nothing more to draw, but the legend entry hangs on a drawn series.
                ctx.draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
                    .map_err(err)?
            }
        };
        let anno = anno.label(s.name.as_str());
        match s.style {
            Style::Line => {
                anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], line));
            }
            Style::Dashed => {
                anno.legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 4, line)
                });
            }
            Style::Points => {
                anno.legend(move |(x, y)| Circle::new((x + 12, y), DOT_RADIUS + 1, dot));
            }
        }
    }
    ctx.configure_series_labels()
        .position(panel.corner.clone())
        .label_font((FAMILY, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// Draws the pixel path `path` (in `area`'s coordinates) 2 px wide, solid or dashed; a path on
/// a single pixel (one point, or all points on one pixel) makes no line and gets a dot instead.
fn stroke(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    path: &[(i32, i32)],
    dashed: bool,
    colour: RGBColor,
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    if let [only] = path {
        return area
            .draw(&Circle::new(*only, LONE_POINT_RADIUS, colour.filled()))
            .map_err(err);
    }
    let runs = if dashed {
        dash_runs(path, DASH)
    } else {
        vec![path.to_vec()]
    };
    let thin = colour.stroke_width(1);
    for run in &runs {
        for (dx, dy) in BRUSH {
            let moved: Vec<_> = run.iter().map(|&(x, y)| (x + dx, y + dy)).collect();
            area.draw(&PathElement::new(moved, thin)).map_err(err)?;
        }
    }
    Ok(())
}

/// The dashes of the pixel path `path`: pieces `on` px long separated by gaps `off` px long,
/// measured along the path.
fn dash_runs(path: &[(i32, i32)], (on, off): (f64, f64)) -> Vec<Vec<(i32, i32)>> {
    let mut runs = Vec::new();
    let Some(&first) = path.first() else {
        return runs;
    };
    let mut run = vec![first];
    let (mut drawing, mut left) = (true, on);
    for w in path.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (dx, dy) = (f64::from(b.0 - a.0), f64::from(b.1 - a.1));
        let len = dx.hypot(dy);
        let mut done = 0.0;
        // Every dash or gap that ends inside this segment.
        while len - done > left {
            done += left;
            let at = (
                (f64::from(a.0) + dx * done / len).round() as i32,
                (f64::from(a.1) + dy * done / len).round() as i32,
            );
            if drawing {
                run.push(at);
                runs.push(std::mem::take(&mut run));
            } else {
                run.push(at);
            }
            drawing = !drawing;
            left = if drawing { on } else { off };
        }
        left -= len - done;
        if drawing {
            run.push(b);
        }
    }
    if drawing && run.len() > 1 {
        runs.push(run);
    }
    runs
}

/// The points of `pts` that land on distinct pixels under `to_pixel`, in their first order.
///
/// Dots on the same pixel look the same however often they are drawn, so a dense scatter costs
/// one dot per covered pixel instead of one per point.
fn distinct_pixels(
    pts: &[(f64, f64)],
    to_pixel: impl Fn(&(f64, f64)) -> (i32, i32),
) -> Vec<(f64, f64)> {
    let mut seen = std::collections::HashSet::with_capacity(pts.len().min(1 << 16));
    pts.iter()
        .copied()
        .filter(|p| seen.insert(to_pixel(p)))
        .collect()
}

/// Writes `bytes` whole or not at all ([`atomic_write`]).
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    atomic_write::write_atomically(path, bytes).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        op: "writing".into(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chart(x_log: bool, y_log: bool) -> Chart {
        Chart {
            title: "Test chart µs".into(),
            x_label: "x [µs]".into(),
            y_label: "fraction ≤ x".into(),
            x_log,
            y_log,
            series: vec![
                Series {
                    name: "solid".into(),
                    points: (1..=50)
                        .map(|i| (i as f64 * 10.0, i as f64 / 50.0))
                        .collect(),
                    style: Style::Line,
                },
                Series {
                    name: "dashed".into(),
                    points: (1..=50)
                        .map(|i| (i as f64 * 20.0, i as f64 / 50.0))
                        .collect(),
                    style: Style::Dashed,
                },
                Series {
                    name: "single point".into(),
                    points: vec![(300.0, 0.5)],
                    style: Style::Line,
                },
            ],
        }
    }

    const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

    #[test]
    fn renders_a_png_of_the_requested_size_on_every_axis_kind() {
        let dir = tempfile::tempdir().unwrap();
        for (x_log, y_log) in [(false, false), (true, false), (false, true), (true, true)] {
            let path = dir.path().join(format!("chart-{x_log}-{y_log}.png"));
            render_png(&chart(x_log, y_log), &path, 640, 400).unwrap();
            let bytes = std::fs::read(&path).unwrap();
            assert_eq!(bytes[..8], PNG_SIGNATURE);
            let img = Rgb::decode(&bytes);
            assert_eq!(img.dimensions(), (640, 400));
            // Something besides the white background was drawn.
            assert!(img.data.chunks(3).any(|p| p != [255, 255, 255]));
        }
        // No `.part` file stays behind.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert!(names.iter().all(|n| n.ends_with(".png")), "{names:?}");
    }

    #[test]
    fn errors_name_the_file_and_leave_it_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keep.png");
        std::fs::write(&path, b"old").unwrap();
        let mut empty = chart(false, false);
        empty.series.clear();
        let mut nonpositive = chart(true, false);
        for s in &mut nonpositive.series {
            s.points = vec![(0.0, 1.0), (-5.0, 2.0), (f64::NAN, 1.0)];
        }
        let huge = Chart {
            series: vec![Series {
                name: "huge".into(),
                points: vec![(-1e308, 0.0), (1e308, 1.0)],
                style: Style::Line,
            }],
            ..chart(false, false)
        };
        let cases = [
            render_png(&empty, &path, 640, 400).unwrap_err(),
            render_png(&nonpositive, &path, 640, 400).unwrap_err(),
            render_png(&huge, &path, 640, 400).unwrap_err(),
            render_png(&chart(false, false), &path, 10, 400).unwrap_err(),
        ];
        assert!(matches!(cases[0], PlotError::Empty { .. }));
        assert!(matches!(cases[1], PlotError::NoPoints { .. }));
        assert!(matches!(cases[2], PlotError::Range { axis: "x", .. }));
        assert!(matches!(cases[3], PlotError::Size { .. }));
        for e in &cases {
            assert!(e.to_string().contains("keep.png"), "{e}");
        }
        assert_eq!(std::fs::read(&path).unwrap(), b"old");

        let missing_dir = dir.path().join("no-such-dir").join("a.png");
        let e = render_png(&chart(false, false), &missing_dir, 640, 400).unwrap_err();
        assert!(matches!(e, PlotError::Io { .. }));
        assert!(e.to_string().contains("a.png"), "{e}");
    }

    #[test]
    fn degenerate_ranges_still_render() {
        let dir = tempfile::tempdir().unwrap();
        for (x_log, y_log) in [(false, false), (true, true)] {
            let c = Chart {
                series: vec![Series {
                    name: "constant".into(),
                    points: vec![(5.0, 2.0), (5.0, 2.0)],
                    style: Style::Line,
                }],
                ..chart(x_log, y_log)
            };
            let path = dir.path().join(format!("flat-{x_log}.png"));
            render_png(&c, &path, MIN_SIDE, MIN_SIDE).unwrap();
            assert_eq!(std::fs::read(&path).unwrap()[..8], PNG_SIGNATURE);
        }
    }

    /// A decoded 8-bit RGB image.
    struct Rgb {
        width: u32,
        height: u32,
        data: Vec<u8>,
    }

    impl Rgb {
        fn decode(bytes: &[u8]) -> Self {
            let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
                .read_info()
                .unwrap();
            let mut data = vec![0; reader.output_buffer_size().unwrap()];
            let info = reader.next_frame(&mut data).unwrap();
            assert_eq!(
                (info.color_type, info.bit_depth),
                (png::ColorType::Rgb, png::BitDepth::Eight)
            );
            data.truncate(info.buffer_size());
            Self {
                width: info.width,
                height: info.height,
                data,
            }
        }

        fn dimensions(&self) -> (u32, u32) {
            (self.width, self.height)
        }

        fn get_pixel(&self, x: u32, y: u32) -> [u8; 3] {
            let i = 3 * (y as usize * self.width as usize + x as usize);
            [self.data[i], self.data[i + 1], self.data[i + 2]]
        }
    }

    /// The decoded image at `path`.
    fn decode(path: &Path) -> Rgb {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(bytes[..8], PNG_SIGNATURE);
        Rgb::decode(&bytes)
    }

    /// Pixels with x in `xs` and y in `ys` that show colour `c`: `c` itself, or `c` blended over
    /// the white background with at least half coverage (1 px lines are antialiased).
    fn count(img: &Rgb, xs: std::ops::Range<u32>, ys: std::ops::Range<u32>, c: RGBColor) -> usize {
        let c = [c.0, c.1, c.2].map(f64::from);
        let shows_c = |p: [u8; 3]| {
            // Coverage from the channel where `c` is darkest, then the others must agree.
            let k = (0..3).min_by(|&i, &j| c[i].total_cmp(&c[j])).unwrap();
            let a = (255.0 - f64::from(p[k])) / (255.0 - c[k]);
            (0.5..=1.0 + 1e-9).contains(&a)
                && (0..3).all(|i| (f64::from(p[i]) - (255.0 - a * (255.0 - c[i]))).abs() <= 12.0)
        };
        ys.flat_map(|y| xs.clone().map(move |x| (x, y)))
            .filter(|&(x, y)| shows_c(img.get_pixel(x, y)))
            .count()
    }

    fn one_series(points: Vec<(f64, f64)>, style: Style) -> Chart {
        Chart {
            series: vec![Series {
                name: "s".into(),
                points,
                style,
            }],
            ..chart(false, false)
        }
    }

    fn file_names(dir: &Path) -> Vec<String> {
        let mut names: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn series_default_to_a_solid_line() {
        assert_eq!(Style::default(), Style::Line);
        assert_eq!(Series::default().style, Style::Line);
    }

    #[test]
    fn a_points_series_draws_dots_in_the_plot_area() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scatter.png");
        // A 21 × 21 grid over the whole plot; the legend takes one corner.
        let grid = (0..21)
            .flat_map(|i| (0..21).map(move |j| (f64::from(i), f64::from(j))))
            .collect();
        render_png(&one_series(grid, Style::Points), &path, 800, 600).unwrap();
        let img = decode(&path);
        assert_eq!(img.dimensions(), (800, 600));
        // The middle of the image is inside the plot, away from legend, labels and title.
        let middle = count(&img, 280..520, 210..390, colour(0));
        assert!(middle > 40 * 5, "{middle} pixels of the series colour");
    }

    #[test]
    fn points_are_not_connected() {
        let dir = tempfile::tempdir().unwrap();
        let two = vec![(0.0, 0.0), (10.0, 10.0)];
        let pixels = |style: Style| {
            let path = dir.path().join(format!("{style:?}.png"));
            render_png(&one_series(two.clone(), style), &path, 800, 600).unwrap();
            count(&decode(&path), 0..800, 0..600, colour(0))
        };
        let (dots, line) = (pixels(Style::Points), pixels(Style::Line));
        // Two dots and the legend's dot against a diagonal across the whole plot.
        assert!(dots > 0, "no dot drawn");
        assert!(line > 4 * dots, "dots {dots}, line {line}");
    }

    #[test]
    fn dense_scatters_and_noisy_lines_render_inside_the_plot() {
        let dir = tempfile::tempdir().unwrap();
        // A zigzag: plotters' own wide lines shoot spikes out of its sharp turns.
        let zigzag: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (f64::from(i), f64::from(i % 2) + f64::from(i % 7) * 0.01))
            .collect();
        // Many points on few pixels.
        let scatter: Vec<(f64, f64)> = (0..20_000)
            .map(|i| (f64::from(i % 100), f64::from(i % 37) / 37.0))
            .collect();
        for (name, c) in [
            ("line", one_series(zigzag.clone(), Style::Line)),
            ("dashed", one_series(zigzag, Style::Dashed)),
            ("points", one_series(scatter, Style::Points)),
        ] {
            let path = dir.path().join(format!("{name}.png"));
            render_png(&c, &path, 600, 400).unwrap();
            let img = decode(&path);
            // Inside: the plot; outside: the title band above it and the tick labels below it.
            assert!(count(&img, 0..600, 60..340, colour(0)) > 1000, "{name}");
            assert_eq!(count(&img, 0..600, 0..35, colour(0)), 0, "{name}");
            assert_eq!(count(&img, 0..600, 375..400, colour(0)), 0, "{name}");
        }
    }

    #[test]
    fn a_series_on_one_pixel_is_marked() {
        let dir = tempfile::tempdir().unwrap();
        for style in [Style::Line, Style::Dashed, Style::Points] {
            let path = dir.path().join(format!("{style:?}.png"));
            let c = one_series(vec![(5.0, 2.0); 3], style);
            render_png(&c, &path, 600, 400).unwrap();
            // The degenerate range puts the point in the middle.
            let middle = count(&decode(&path), 200..400, 120..280, colour(0));
            assert!(middle > 0, "{style:?}");
        }
    }

    #[test]
    fn panels_stack_complete_charts() {
        let dir = tempfile::tempdir().unwrap();
        let mut scatter = chart(true, true);
        for s in &mut scatter.series {
            s.style = Style::Points;
        }
        let charts = [chart(false, false), chart(true, false), scatter];
        // 601 is not a multiple of 3: the panels differ by a pixel.
        for (width, height) in [(640, 3 * MIN_SIDE), (700, 601), (500, 1200)] {
            let path = dir.path().join(format!("panels-{height}.png"));
            render_panels_png(&charts, &path, width, height).unwrap();
            let img = decode(&path);
            assert_eq!(img.dimensions(), (width, height));
            // Every panel has its own first series (colour 0) and its own title, in its third.
            let third = height / 3;
            for k in 0..3 {
                let band = k * third..(k + 1) * third;
                assert!(count(&img, 0..width, band, colour(0)) > 20, "panel {k}");
                let title = k * third..k * third + 30;
                let ink = (title.clone())
                    .flat_map(|y| (0..width).map(move |x| (x, y)))
                    .filter(|&(x, y)| img.get_pixel(x, y)[0] < 128)
                    .count();
                assert!(ink > 50, "panel {k} has no title");
            }
        }
        assert!(file_names(dir.path()).iter().all(|n| n.ends_with(".png")));
    }

    #[test]
    fn one_panel_is_the_single_chart() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
        render_png(&chart(true, false), &a, 640, 400).unwrap();
        render_panels_png(&[chart(true, false)], &b, 640, 400).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    }

    #[test]
    fn panel_errors_name_the_file_and_leave_it_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keep.png");
        std::fs::write(&path, b"old").unwrap();
        let good = || chart(false, false);
        let no_series = Chart {
            series: vec![],
            ..good()
        };
        let no_points = Chart {
            series: vec![Series {
                name: "nan".into(),
                points: vec![(f64::NAN, 1.0)],
                style: Style::Points,
            }],
            ..good()
        };
        let panels = |charts: &[Chart], width, height| {
            render_panels_png(charts, &path, width, height).unwrap_err()
        };
        let cases = [
            (panels(&[], 640, 400), "Empty"),
            (panels(&[good(), no_series], 640, 800), "Empty"),
            (panels(&[no_points, good()], 640, 800), "NoPoints"),
            // A panel lower than MIN_SIDE.
            (
                panels(&[good(), good(), good()], 640, 3 * MIN_SIDE - 1),
                "Size",
            ),
            // Limits of the whole image, though each panel would be fine.
            (panels(&[good(), good()], 640, MAX_SIDE + 2), "Size"),
            (panels(&[good()], MIN_SIDE - 1, 400), "Size"),
            (panels(&[good()], MAX_SIDE + 1, 400), "Size"),
        ];
        assert!(
            cases[3]
                .0
                .to_string()
                .contains("each panel at least 200 px high"),
            "{}",
            cases[3].0
        );
        for (i, (e, kind)) in cases.iter().enumerate() {
            assert!(format!("{e:?}").starts_with(kind), "case {i}: {e:?}");
            assert!(e.to_string().contains("keep.png"), "case {i}: {e}");
        }
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(file_names(dir.path()), ["keep.png"]);

        let missing_dir = dir.path().join("no-such-dir").join("a.png");
        let e = render_panels_png(&[good(), good()], &missing_dir, 640, 800).unwrap_err();
        assert!(matches!(e, PlotError::Io { .. }), "{e:?}");
        assert!(e.to_string().contains("a.png"), "{e}");
    }

    #[test]
    fn dashes_follow_the_path() {
        let straight: Vec<(i32, i32)> = (0..=100).map(|x| (x, 7)).collect();
        let runs = dash_runs(&straight, (8.0, 5.0));
        let spans: Vec<(i32, i32)> = runs.iter().map(|r| (r[0].0, r.last().unwrap().0)).collect();
        // Dash, gap, dash ... every 13 px; the last dash is cut by the end of the path.
        let expected: Vec<(i32, i32)> = (0..8).map(|k| (13 * k, (13 * k + 8).min(100))).collect();
        assert_eq!(spans, expected);
        assert!(runs.iter().flatten().all(|&(_, y)| y == 7));
        // Across corners too: the two legs of an L add up.
        let corner = [(0, 0), (10, 0), (10, 10)];
        let runs = dash_runs(&corner, (8.0, 5.0));
        assert_eq!(runs, [vec![(0, 0), (8, 0)], vec![(10, 3), (10, 10)]]);
        assert!(dash_runs(&[], (8.0, 5.0)).is_empty());
    }

    #[test]
    fn scatter_points_are_kept_once_per_pixel() {
        let pts = [(0.1, 0.1), (0.2, 0.2), (1.0, 0.0), (0.3, 0.4), (2.0, 2.0)];
        let kept = distinct_pixels(&pts, |&(x, y)| (x as i32, y as i32));
        assert_eq!(kept, [(0.1, 0.1), (1.0, 0.0), (2.0, 2.0)]);
    }

    #[test]
    fn colours_are_distinct() {
        let cs: Vec<_> = (0..40)
            .map(|i| {
                let c = colour(i);
                (c.0, c.1, c.2)
            })
            .collect();
        for (i, a) in cs.iter().enumerate() {
            assert!(cs[..i].iter().all(|b| b != a), "colour {i} repeats");
        }
    }

    #[test]
    fn tick_labels_are_compact() {
        assert_eq!(tick_label(0.0, 0.0), "0");
        assert_eq!(tick_label(0.25, 0.0), "0.25");
        assert_eq!(tick_label(1000.0, 0.0), "1000");
        assert_eq!(tick_label(1e7, 0.0), "1e7");
        assert_eq!(tick_label(1e-5, 0.0), "1e-5");
        assert_eq!(tick_label(1.5e-4, 0.0), "1.5e-4");
        assert_eq!(tick_label(-2.5e7, 0.0), "-2.5e7");
        // Range arithmetic leaves a zero tick slightly off.
        assert_eq!(tick_label(-2.2e-16, 1e-9), "0");
        assert_eq!(tick_label(1e-17, 0.0), "1e-17");
    }
}
