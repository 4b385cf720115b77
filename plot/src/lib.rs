//! Line charts to PNG, in pure Rust: `plotters` drawing into memory with an embedded DejaVu Sans
//! font (no font-kit, no fontconfig, no system libraries), encoded by the `image` crate and written
//! atomically.
//!
//! ```no_run
//! use xcav_plot::{render_png, Chart, Series};
//! let chart = Chart {
//!     title: "latency".into(),
//!     x_label: "µs".into(),
//!     y_label: "fraction ≤ x".into(),
//!     x_log: true,
//!     y_log: false,
//!     series: vec![Series { name: "hop".into(), points: vec![(10.0, 0.5), (100.0, 1.0)], dashed: false }],
//! };
//! render_png(&chart, std::path::Path::new("cdf.png"), 900, 600)?;
//! # Ok::<(), xcav_plot::PlotError>(())
//! ```
#![warn(missing_docs)]

use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use image::ImageEncoder;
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

/// One line of a chart.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// (x, y) points, drawn in the given order; NaN, infinite and (on log axes) non-positive
    /// coordinates are skipped.
    pub points: Vec<(f64, f64)>,
    /// Draw the line dashed instead of solid.
    pub dashed: bool,
}

/// A line chart: title, axis labels, axis scales and the series to draw.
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
    /// The lines, each in its own colour, in legend order.
    pub series: Vec<Series>,
}

/// Why a chart could not be rendered; every variant names the requested file.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The chart has no series.
    #[error("{path}: nothing to plot: the chart has no series")]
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
    /// The requested image size is outside `MIN_SIDE..=MAX_SIDE`.
    #[error(
        "{path}: image size {width}×{height} px is outside {MIN_SIDE}..={MAX_SIDE} px per side"
    )]
    Size {
        /// The requested file.
        path: PathBuf,
        /// Requested width in px.
        width: u32,
        /// Requested height in px.
        height: u32,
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
pub fn render_png(chart: &Chart, path: &Path, width: u32, height: u32) -> Result<(), PlotError> {
    let png = encode(chart, path, width, height)?;
    write_atomically(path, &png)
}

/// A series as drawn: its colour index and its plottable points.
struct Line<'a> {
    colour: usize,
    series: &'a Series,
    points: Vec<(f64, f64)>,
}

/// Draws and encodes the chart, touching no file.
fn encode(chart: &Chart, path: &Path, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    let p = || path.to_path_buf();
    if !(MIN_SIDE..=MAX_SIDE).contains(&width) || !(MIN_SIDE..=MAX_SIDE).contains(&height) {
        return Err(PlotError::Size {
            path: p(),
            width,
            height,
        });
    }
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
    let (x_lo, x_hi) =
        axis_range(all().map(|(x, _)| x), chart.x_log).map_err(|(lo, hi)| PlotError::Range {
            path: p(),
            axis: "x",
            lo,
            hi,
        })?;
    let (y_lo, y_hi) =
        axis_range(all().map(|(_, y)| y), chart.y_log).map_err(|(lo, hi)| PlotError::Range {
            path: p(),
            axis: "y",
            lo,
            hi,
        })?;
    register_font().map_err(|()| PlotError::Font { path: p() })?;

    let corner = legend_corner(&lines, (x_lo, x_hi, chart.x_log), (y_lo, y_hi, chart.y_log));
    // Both sides are ≤ MAX_SIDE, so the product fits easily.
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    let drawn = {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        let (xs, ys) = (x_lo..x_hi, y_lo..y_hi);
        // A panic inside plotters must not escape to the caller: report it as a render error.
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            match (chart.x_log, chart.y_log) {
                (false, false) => draw(&root, chart, &lines, corner, xs, ys),
                (true, false) => draw(&root, chart, &lines, corner, xs.log_scale(), ys),
                (false, true) => draw(&root, chart, &lines, corner, xs, ys.log_scale()),
                (true, true) => draw(&root, chart, &lines, corner, xs.log_scale(), ys.log_scale()),
            }
            .and_then(|()| root.present().map_err(|e| e.to_string()))
        }))
        .unwrap_or_else(|_| Err("the plotting library panicked".into()))
    };
    drawn.map_err(|reason| PlotError::Render { path: p(), reason })?;

    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| PlotError::Render {
            path: p(),
            reason: format!("PNG encoding: {e}"),
        })?;
    Ok(png)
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

/// Compact tick label: plain decimals for moderate magnitudes, scientific otherwise.
fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e6).contains(&a) {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

/// Draws mesh, lines and legend on `root` for any pair of linear / log axes.
fn draw<X, Y>(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    chart: &Chart,
    lines: &[Line<'_>],
    corner: SeriesLabelPosition,
    x: X,
    y: Y,
) -> Result<(), String>
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let mut ctx = ChartBuilder::on(root)
        .caption(&chart.title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x, y)
        .map_err(err)?;
    let fmt = |v: &f64| tick_label(*v);
    ctx.configure_mesh()
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .x_label_formatter(&fmt)
        .y_label_formatter(&fmt)
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for Line {
        colour: i,
        series: s,
        points: pts,
    } in lines
    {
        let style = colour(*i).stroke_width(2);
        let anno = if pts.len() == 1 {
            // One point makes no line: mark it.
            ctx.draw_series(std::iter::once(Circle::new(pts[0], 4, style.filled())))
                .map_err(err)?
        } else if s.dashed {
            ctx.draw_series(DashedLineSeries::new(pts.iter().copied(), 8, 5, style))
                .map_err(err)?
        } else {
            ctx.draw_series(LineSeries::new(pts.iter().copied(), style))
                .map_err(err)?
        };
        if s.dashed {
            anno.label(s.name.as_str()).legend(move |(x, y)| {
                DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 4, style)
            });
        } else {
            anno.label(s.name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
        }
    }
    ctx.configure_series_labels()
        .position(corner)
        .label_font((FAMILY, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// Writes `bytes` to `<path>.part`, syncs it and renames it onto `path`.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    let mut part = OsString::from(path.as_os_str());
    part.push(".part");
    let part = PathBuf::from(part);
    let io = |op: String| {
        let path = path.to_path_buf();
        move |source| PlotError::Io { path, op, source }
    };
    let written = std::fs::File::create(&part).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    if let Err(e) = written {
        let _ = std::fs::remove_file(&part);
        return Err(io(format!("writing {}", part.display()))(e));
    }
    if let Err(e) = std::fs::rename(&part, path) {
        let _ = std::fs::remove_file(&part);
        return Err(io(format!("renaming {} into place", part.display()))(e));
    }
    Ok(())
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
                    dashed: false,
                },
                Series {
                    name: "dashed".into(),
                    points: (1..=50)
                        .map(|i| (i as f64 * 20.0, i as f64 / 50.0))
                        .collect(),
                    dashed: true,
                },
                Series {
                    name: "single point".into(),
                    points: vec![(300.0, 0.5)],
                    dashed: false,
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
            let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).unwrap();
            assert_eq!((img.width(), img.height()), (640, 400));
            // Something besides the white background was drawn.
            assert!(img.to_rgb8().pixels().any(|p| p.0 != [255, 255, 255]));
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
                dashed: false,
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
                    dashed: false,
                }],
                ..chart(x_log, y_log)
            };
            let path = dir.path().join(format!("flat-{x_log}.png"));
            render_png(&c, &path, MIN_SIDE, MIN_SIDE).unwrap();
            assert_eq!(std::fs::read(&path).unwrap()[..8], PNG_SIGNATURE);
        }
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
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(1000.0), "1000");
        assert_eq!(tick_label(1e7), "1e7");
        assert_eq!(tick_label(1e-5), "1e-5");
    }
}
