//! Run summaries computed from a recording, with the metric definitions of `excavator::metrics`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use excavator::metrics;
use shm_types::{cylinder_name, N_CYLINDERS, PHASE_TRACKING};
use xcav_recorder::Recording;

/// Prints the summary of a recording.
pub fn print(path: &Path) -> Result<()> {
    use std::io::Write;
    // A closed pipe (e.g. `| head`) is not an error worth a panic.
    let _ = writeln!(std::io::stdout(), "{}", summarize(path)?);
    Ok(())
}

/// The run summary of a recording as text.
pub fn summarize(path: &Path) -> Result<String> {
    let rec = Recording::open(path)?;
    let mut out = String::new();
    let ticks = rec.states.len();
    let last = rec.states.last();
    writeln!(out, "── run summary: {} ──", path.display())?;
    writeln!(
        out,
        "ticks {ticks}   late commands {}   missed deadlines {}   recorder drops {}",
        last.map_or(0, |s| s.late_commands),
        last.map_or(0, |s| s.overruns),
        rec.total_drops()
    )?;
    for c in 0..N_CYLINDERS {
        let published = rec.weights[c].len();
        let newest = rec.weights[c].iter().map(|w| w.version).max().unwrap_or(0);
        let applied = rec.commands[c]
            .iter()
            .map(|m| m.weights_version)
            .max()
            .unwrap_or(0);
        writeln!(
            out,
            "{:<6} commands {:>6}   weights published {published:>4} (newest v{newest})   applied v{applied}",
            cylinder_name(c),
            rec.commands[c].len()
        )?;
    }
    // Speed tracking and height error over the tracking phase: setpoint(k) against truth(k).
    let mut truths = std::collections::BTreeMap::new();
    for t in &rec.truths {
        truths.insert(t.header.tick, t);
    }
    let tracked: Vec<_> = rec
        .setpoints
        .iter()
        .filter(|s| s.phase == PHASE_TRACKING)
        .filter_map(|s| truths.get(&s.header.tick).map(|t| (s, *t)))
        .collect();
    if tracked.is_empty() {
        writeln!(out, "no tracking phase recorded")?;
        return Ok(out);
    }
    for c in 0..N_CYLINDERS {
        let v_ref: Vec<f64> = tracked.iter().map(|(s, _)| s.v[c]).collect();
        let v: Vec<f64> = tracked.iter().map(|(_, t)| t.v[c]).collect();
        writeln!(
            out,
            "{:<6} speed tracking RMSE {:>6.2} % of max|v_R|   R² {:>6.3}",
            cylinder_name(c),
            metrics::rmse_percent(&v_ref, &v),
            metrics::r2(&v_ref, &v)
        )?;
    }
    let period = rec
        .states
        .windows(2)
        .next()
        .map_or(0.01, |w| (w[1].time_s - w[0].time_s).max(1e-6));
    let t: Vec<f64> = tracked
        .iter()
        .map(|(s, _)| s.header.tick as f64 * period)
        .collect();
    let e: Vec<f64> = tracked.iter().map(|(s, tr)| tr.tcp[1] - s.tcp[1]).collect();
    let h = metrics::height_error_stats(&t, &e);
    writeln!(
        out,
        "height error: RMSE {:.2} cm   max {:.2} cm   within ±2 cm {:.1} %   within ±3 cm {:.1} %   converged {}",
        h.rmse_cm,
        h.max_abs_cm,
        100.0 * h.within_2cm,
        100.0 * h.within_3cm,
        h.convergence_time_s.map_or("never".to_string(), |t| format!("after {t:.1} s"))
    )?;
    // First vs last third of the tracking phase: does online learning pay off?
    let n = e.len();
    if n >= 30 {
        let third = n / 3;
        let rms =
            |x: &[f64]| (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt() * 100.0;
        writeln!(
            out,
            "height RMSE first third {:.2} cm → last third {:.2} cm",
            rms(&e[..third]),
            rms(&e[n - third..])
        )?;
    }
    Ok(out)
}
