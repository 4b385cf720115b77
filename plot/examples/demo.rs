//! Renders a sample chart: `cargo run -p xcav-plot --example demo -- out.png`.
use xcav_plot::{render_png, Chart, Series, Style};

fn main() -> Result<(), xcav_plot::PlotError> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "demo.png".into());
    let cdf = |scale: f64| -> Vec<(f64, f64)> {
        (1..=200)
            .map(|i| {
                let q = i as f64 / 200.0;
                (scale * (1.0 + 10.0 * q.powi(6)), q)
            })
            .collect()
    };
    let chart = Chart {
        title: "Latency CDF (demo)".into(),
        x_label: "latency [µs]".into(),
        y_label: "fraction of samples ≤ x".into(),
        x_log: true,
        y_log: false,
        series: vec![
            Series {
                name: "plant: sampled → published".into(),
                points: cdf(20.0),
                style: Style::Line,
            },
            Series {
                name: "sensor → command boom".into(),
                points: cdf(150.0),
                style: Style::Line,
            },
            Series {
                name: "sensor → command arm".into(),
                points: cdf(180.0),
                style: Style::Dashed,
            },
        ],
    };
    render_png(&chart, std::path::Path::new(&out), 900, 560)
}
