//! `xcav latency RECORDING`: the per-hop latency table of any recording, as text, JSON and PNG.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use xcav_latency::LatencyReport;
use xcav_recorder::Recording;

/// `xcav latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// The MCAP recording.
    pub recording: PathBuf,
    /// Print JSON instead of the table (`-`) or also write it to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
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
    match &a.json {
        Some(p) if p.as_os_str() == "-" => {
            let _ = writeln!(out, "{:#}", report.to_json());
        }
        Some(p) => {
            let _ = writeln!(out, "{report}");
            write_atomically(p, format!("{:#}\n", report.to_json()).as_bytes())?;
        }
        // A closed pipe (e.g. `| head`) is not an error worth a panic.
        None => {
            let _ = writeln!(out, "{report}");
        }
    }
    if let Some(png) = &a.png {
        report.write_cdf_png(png)?;
    }
    Ok(())
}

/// Writes `bytes` to `<path>.part` and renames it, so a failure never leaves half a file.
pub(crate) fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    let mut part = path.as_os_str().to_owned();
    part.push(".part");
    let part = PathBuf::from(part);
    std::fs::write(&part, bytes).with_context(|| format!("writing {}", part.display()))?;
    std::fs::rename(&part, path)
        .with_context(|| format!("renaming {} to {}", part.display(), path.display()))
}
