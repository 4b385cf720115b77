//! Renders a control-paper style figure and times it:
//! `cargo run --release -p xcav-plot --example panels -- out.png`.
//!
//! Three panels of 10 000-point lines and a 20 000-point scatter, the size `xcav evaluate` draws.
use std::time::Instant;

use xcav_plot::{render_panels_png, Chart, Series, Style};

fn main() -> Result<(), xcav_plot::PlotError> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "panels.png".into());
    let n = 10_000;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
    // A deterministic wiggle so the lines are not smooth (like measured signals).
    let noise = |i: usize| ((i as f64 * 12.9898).sin() * 43_758.545).fract() - 0.5;
    let reference: Vec<(f64, f64)> = t.iter().map(|&t| (t, (0.3 * t).sin())).collect();
    let measured: Vec<(f64, f64)> = t
        .iter()
        .enumerate()
        .map(|(i, &t)| (t, 0.95 * (0.3 * t - 0.05).sin() + 0.02 * noise(i)))
        .collect();
    let error: Vec<(f64, f64)> = reference
        .iter()
        .zip(&measured)
        .map(|(r, m)| (r.0, m.1 - r.1))
        .collect();
    let scatter: Vec<(f64, f64)> = (0..2 * n)
        .map(|i| {
            let v = (i as f64 * 0.37).sin() * 0.8;
            (v, 0.7 * v + 0.1 * noise(i + 7))
        })
        .collect();
    let charts = [
        Chart {
            title: "Boom angle tracking".into(),
            x_label: "t [s]".into(),
            y_label: "angle [rad]".into(),
            series: vec![
                Series {
                    name: "reference".into(),
                    points: reference,
                    style: Style::Dashed,
                },
                Series {
                    name: "measured".into(),
                    points: measured,
                    style: Style::Line,
                },
            ],
            ..Chart::default()
        },
        Chart {
            title: "Tracking error".into(),
            x_label: "t [s]".into(),
            y_label: "error [rad]".into(),
            series: vec![Series {
                name: "measured − reference".into(),
                points: error,
                ..Series::default()
            }],
            ..Chart::default()
        },
        Chart {
            title: "Predicted against measured velocity".into(),
            x_label: "measured [rad/s]".into(),
            y_label: "predicted [rad/s]".into(),
            series: vec![Series {
                name: "samples".into(),
                points: scatter,
                style: Style::Points,
            }],
            ..Chart::default()
        },
    ];
    let start = Instant::now();
    render_panels_png(&charts, std::path::Path::new(&out), 1200, 1500)?;
    println!(
        "{out}: rendered in {:.0} ms",
        start.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}
