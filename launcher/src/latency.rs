//! `xcav latency RECORDING`: the per-hop latency table of any recording, as text, Markdown, JSON and
//! PNG.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use xcav_latency::LatencyReport;
use xcav_recorder::Recording;

/// `xcav latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// The MCAP recording.
    pub recording: PathBuf,
    /// Print JSON instead of the table.
    #[arg(long, conflicts_with = "markdown")]
    pub json: bool,
    /// Print the table as Markdown, rendered from the JSON (what docs/ checks its tables
    /// against: `xcav_latency::markdown_table`).
    #[arg(long)]
    pub markdown: bool,
    /// Draw the cumulative distribution of the critical-path hops (plant publish, state →
    /// controller, sensor → command, command → plant, sensor → actuator, period error, learner
    /// step) into this PNG; the table and JSON have every hop.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

/// Prints (and writes) the per-hop latency of a recording.
pub fn run(a: LatencyArgs) -> Result<()> {
    let rec = Recording::open(&a.recording)?;
    let report = LatencyReport::of(&rec);
    let mut out = std::io::stdout();
    // A closed pipe (e.g. `| head`) is not an error worth a panic.
    let _ = if a.json {
        writeln!(out, "{:#}", report.to_json())
    } else if a.markdown {
        write!(out, "{}", xcav_latency::markdown_table(&report.to_json())?)
    } else {
        writeln!(out, "{report}")
    };
    if let Some(png) = &a.png {
        report.write_cdf_png(png)?;
    }
    Ok(())
}
