//! `xcav latency RECORDING`: the per-hop latency table of any recording, as text, Markdown, JSON and
//! PNG; `xcav latency --compare FILE`: several runs' reports side by side.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use xcav_latency::{Comparison, LatencyReport};
use xcav_recorder::Recording;

/// `xcav latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// The MCAP recording.
    #[arg(required_unless_present = "compare")]
    pub recording: Option<PathBuf>,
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
    /// Instead of a recording: print the Markdown table of a comparison file (TOML: columns of
    /// hops and statistics, one row per run's `--json` report, paths relative to the file;
    /// `xcav_latency::Comparison`).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["recording", "json", "markdown", "png"])]
    pub compare: Option<PathBuf>,
}

/// Prints (and writes) the per-hop latency of a recording, or a comparison's table.
pub fn run(a: LatencyArgs) -> Result<()> {
    if let Some(file) = &a.compare {
        // A closed pipe (e.g. `| head`) is not an error worth a panic.
        let _ = write!(std::io::stdout(), "{}", Comparison::render_file(file)?);
        return Ok(());
    }
    let Some(recording) = &a.recording else {
        anyhow::bail!("a recording or --compare FILE is needed");
    };
    let rec = Recording::open(recording)?;
    let report = LatencyReport::of(&rec);
    let mut out = std::io::stdout();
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
