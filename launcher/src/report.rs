//! Run summaries computed from a recording, with the metric definitions of `excavator::metrics`.

use std::fmt;
use std::path::Path;

use anyhow::Result;
use excavator::metrics::{self, HeightErrorStats};
use shm_types::{cylinder_name, FAULT_BAD_COMMAND, N_CYLINDERS, PHASE_TRACKING};
use xcav_latency::LatencyReport;
use xcav_recorder::Recording;

/// `xcav report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// The MCAP recording.
    pub recording: std::path::PathBuf,
    /// The machine description of the run (`plant.machine`): for a recording without the
    /// true state (an external plant), speed tracking and height error come from the measured
    /// lengths through its kinematics.
    #[arg(long)]
    pub machine: Option<std::path::PathBuf>,
    /// Print JSON instead of the summary's text.
    #[arg(long)]
    pub json: bool,
}

/// Prints the summary of a recording.
pub fn print(a: &ReportArgs) -> Result<()> {
    use std::io::Write;
    let s = match &a.machine {
        Some(m) => {
            Summary::of_with_machine(&a.recording, &excavator::MachineDescription::load(m)?)?
        }
        None => Summary::of(&a.recording)?,
    };
    let mut out = std::io::stdout();
    // A closed pipe (e.g. `| head`) is not an error worth a panic.
    let _ = if a.json {
        writeln!(out, "{:#}", s.to_json())
    } else {
        writeln!(out, "{s}")
    };
    Ok(())
}

/// Per-cylinder figures of a run.
#[derive(Debug, Clone, Default)]
pub struct CylinderSummary {
    /// Commands recorded.
    pub commands: usize,
    /// Weight messages published by the learner.
    pub weights_published: usize,
    /// Newest weights version published.
    pub newest_version: u64,
    /// Newest weights version a command was computed with.
    pub applied_version: u64,
    /// Commands whose inputs were implausible (`input_faults` ≠ 0).
    pub flagged_inputs: usize,
    /// Commands the safety envelope changed (`envelope` ≠ 0), per `ENVELOPE_*` bit.
    pub envelope: [usize; xcav_envelope::ENVELOPE_BIT_COUNT],
    /// Speed tracking over the tracking phase: RMSE(v_R − v) / max|v_R| [%] and R²
    /// (`None` without a tracking phase), leaving out the ticks a zeroed command shaped
    /// ([`overridden_ticks`]).
    pub speed: Option<(f64, f64)>,
}

/// Ticks after a command the safety envelope zeroed (`ENVELOPE_ZEROED`, any cylinder) over
/// which the plant's motion is still the envelope's, not the controller's: the dead time, the
/// spool and the pump settling [ticks].
pub const OVERRIDE_SETTLE_TICKS: u64 = 50;

/// The plant ticks whose motion a command the safety envelope zeroed shaped: tick j of such a
/// command to j + [`OVERRIDE_SETTLE_TICKS`]. Speed tracking judges the controller's inverse, so
/// it leaves them out (and says how many); the height error, the tool's result, keeps them.
pub fn overridden_ticks(rec: &Recording) -> std::collections::BTreeSet<u64> {
    let mut out = std::collections::BTreeSet::new();
    for m in rec.commands.iter().flatten() {
        if m.envelope & shm_types::ENVELOPE_ZEROED != 0 {
            let j = m.header.tick;
            out.extend(j..=j.saturating_add(OVERRIDE_SETTLE_TICKS));
        }
    }
    out
}

/// The summary of one run.
#[derive(Debug, Clone)]
pub struct Summary {
    /// The recording.
    pub file: String,
    /// Plant states recorded.
    pub ticks: usize,
    /// Commands that missed their tick (plant counter).
    pub late_commands: u64,
    /// Plant periods that started late (realtime).
    pub overruns: u64,
    /// Samples the recorder lost.
    pub drops: Option<u64>,
    /// Set when the recorder stopped early (`record.max_bytes`, a full disk).
    pub truncated: Option<xcav_recorder::Truncation>,
    /// Set when the recording was recovered from a stopped recorder's `.part`.
    pub recovered: Option<xcav_recorder::Recovery>,
    /// States that report a bad command applied as 0 (`FAULT_BAD_COMMAND`).
    pub bad_commands: usize,
    /// Boom, arm, bucket.
    pub cylinders: [CylinderSummary; N_CYLINDERS],
    /// Height error over the tracking phase.
    pub height: Option<HeightErrorStats>,
    /// Height RMSE [cm] over the first and the last third of the tracking phase.
    pub height_thirds: Option<(f64, f64)>,
    /// Per-hop latency from the recorded stamps (the same table as `xcav latency`).
    pub latency: LatencyReport,
    /// Speed tracking and height error come from the measured lengths (no true state was
    /// recorded: an external plant), not from `xcav/plant/truth`.
    pub measured: bool,
    /// Tracking-phase ticks left out of speed tracking because the safety envelope had zeroed
    /// a command that shaped them ([`overridden_ticks`]).
    pub speed_left_out: usize,
}

/// Half-window of the centred difference that turns measured lengths into speeds [ticks]:
/// v(k) = (s(k + w) − s(k − w)) / (2 w dt).
pub const MEASURED_SPEED_HALF_WINDOW: usize = 2;

impl Summary {
    /// Reads a recording and computes its summary.
    pub fn of(path: &Path) -> Result<Self> {
        Ok(Self::of_recording(
            &Recording::open(path)?,
            &path.display().to_string(),
        ))
    }

    /// Reads a recording and computes its summary; without a true state in it, speed tracking
    /// and height error are computed from the measured lengths with `machine`'s kinematics.
    pub fn of_with_machine(path: &Path, machine: &excavator::MachineDescription) -> Result<Self> {
        let rec = Recording::open(path)?;
        let file = path.display().to_string();
        if rec.truths.is_empty() {
            Ok(Self::of_measured(&rec, &file, machine))
        } else {
            Ok(Self::of_recording(&rec, &file))
        }
    }

    /// The summary of a recording without a true state: the tracking figures from the
    /// measured lengths — speeds by a centred difference over ±[`MEASURED_SPEED_HALF_WINDOW`]
    /// ticks, the TCP by `machine`'s forward kinematics — against the setpoint of the same tick.
    pub fn of_measured(
        rec: &Recording,
        file: &str,
        machine: &excavator::MachineDescription,
    ) -> Self {
        let kin = excavator::Kinematics::new(machine);
        let w = MEASURED_SPEED_HALF_WINDOW as u64;
        let by_tick: std::collections::BTreeMap<u64, &shm_types::PlantState> =
            rec.states.iter().map(|s| (s.header.tick, s)).collect();
        let period = rec
            .states
            .windows(2)
            .next()
            .map_or(0.01, |w| (w[1].time_s - w[0].time_s).max(1e-6));
        let mut truths = Vec::new();
        for (&k, st) in &by_tick {
            let (Some(before), Some(after)) = (
                k.checked_sub(w).and_then(|j| by_tick.get(&j)),
                by_tick.get(&(k + w)),
            ) else {
                continue;
            };
            let Ok(pose) = kin.forward(st.s) else {
                continue;
            };
            let mut t = shm_types::PlantTruth {
                header: st.header,
                s: st.s,
                tcp: [pose.x, pose.z, pose.phi],
                ..Default::default()
            };
            for c in 0..N_CYLINDERS {
                t.v[c] = (after.s[c] - before.s[c]) / (2.0 * w as f64 * period);
            }
            truths.push(t);
        }
        let mut with = Recording {
            truths,
            ..Recording::default()
        };
        with.states.clone_from(&rec.states);
        with.setpoints.clone_from(&rec.setpoints);
        with.commands.clone_from(&rec.commands);
        let mut s = Self::of_recording(&with, file);
        // Everything but the tracking figures from the recording itself.
        let whole = Self::of_recording(rec, file);
        s.cylinders = std::array::from_fn(|c| CylinderSummary {
            speed: s.cylinders[c].speed,
            ..whole.cylinders[c].clone()
        });
        s.latency = whole.latency;
        s.measured = s.height.is_some();
        s
    }

    /// The summary of an opened recording named `file`.
    pub fn of_recording(rec: &Recording, file: &str) -> Self {
        let last = rec.states.last();
        let mut s = Summary {
            file: file.to_string(),
            ticks: rec.states.len(),
            late_commands: last.map_or(0, |s| s.late_commands),
            overruns: last.map_or(0, |s| s.overruns),
            drops: rec.total_drops(),
            truncated: rec.truncated.clone(),
            recovered: rec.recovered.clone(),
            bad_commands: rec
                .states
                .iter()
                .filter(|s| s.faults & FAULT_BAD_COMMAND != 0)
                .count(),
            cylinders: Default::default(),
            height: None,
            height_thirds: None,
            latency: LatencyReport::of(rec),
            measured: false,
            speed_left_out: 0,
        };
        for (c, cs) in s.cylinders.iter_mut().enumerate() {
            cs.commands = rec.commands[c].len();
            cs.flagged_inputs = rec.commands[c]
                .iter()
                .filter(|m| m.input_faults != 0)
                .count();
            for m in &rec.commands[c] {
                for (bit, n) in cs.envelope.iter_mut().enumerate() {
                    *n += usize::from(m.envelope & (1 << bit) != 0);
                }
            }
            cs.weights_published = rec.weights[c].len();
            cs.newest_version = rec.weights[c].iter().map(|w| w.version).max().unwrap_or(0);
            cs.applied_version = rec.commands[c]
                .iter()
                .map(|m| m.weights_version)
                .max()
                .unwrap_or(0);
        }
        // Speed tracking and height error over the tracking phase: setpoint(k) against truth(k).
        let truths: std::collections::BTreeMap<u64, _> =
            rec.truths.iter().map(|t| (t.header.tick, t)).collect();
        let mut tracked: Vec<_> = rec
            .setpoints
            .iter()
            .filter(|sp| sp.phase == PHASE_TRACKING)
            .filter_map(|sp| truths.get(&sp.header.tick).map(|t| (sp, *t)))
            .collect();
        // In tick order, whatever order a (foreign or damaged) recording holds them in: the
        // times below start at the first tracked tick and never run backwards.
        tracked.sort_by_key(|(sp, _)| sp.header.tick);
        let Some(first) = tracked.first() else {
            return s;
        };
        let overridden = overridden_ticks(rec);
        let judged: Vec<_> = tracked
            .iter()
            .filter(|(sp, _)| !overridden.contains(&sp.header.tick))
            .collect();
        s.speed_left_out = tracked.len() - judged.len();
        for (c, cs) in s.cylinders.iter_mut().enumerate() {
            let v_ref: Vec<f64> = judged.iter().map(|(sp, _)| sp.v[c]).collect();
            let v: Vec<f64> = judged.iter().map(|(_, t)| t.v[c]).collect();
            cs.speed = (!judged.is_empty())
                .then(|| (metrics::rmse_percent(&v_ref, &v), metrics::r2(&v_ref, &v)));
        }
        let period = rec
            .states
            .windows(2)
            .next()
            .map_or(0.01, |w| (w[1].time_s - w[0].time_s).max(1e-6));
        // Time since the tracking phase began: the approach is not part of the task.
        let t0 = first.0.header.tick;
        let t: Vec<f64> = tracked
            .iter()
            .map(|(sp, _)| sp.header.tick.saturating_sub(t0) as f64 * period)
            .collect();
        let e: Vec<f64> = tracked
            .iter()
            .map(|(sp, tr)| tr.tcp[1] - sp.tcp[1])
            .collect();
        s.height = Some(metrics::height_error_stats(&t, &e));
        let n = e.len();
        if n >= 30 {
            let third = n / 3;
            let rmse_cm = |r: std::ops::Range<usize>| {
                metrics::height_error_stats(&t[r.clone()], &e[r]).rmse_cm
            };
            s.height_thirds = Some((rmse_cm(0..third), rmse_cm(n - third..n)));
        }
        s
    }
}

/// A finite number, or `null` (what is not defined, e.g. a height error without a tracking
/// phase, is `null`, never a made-up value).
fn num(x: f64) -> serde_json::Value {
    serde_json::Number::from_f64(x).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

impl Summary {
    /// The summary as JSON: the same figures as the text, in SI units named in the keys.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::json;
        let cylinders: serde_json::Map<String, serde_json::Value> = self
            .cylinders
            .iter()
            .enumerate()
            .map(|(c, cs)| {
                (
                    cylinder_name(c).to_string(),
                    json!({
                        "commands": cs.commands,
                        "weights_published": cs.weights_published,
                        "newest_version": cs.newest_version,
                        "applied_version": cs.applied_version,
                        "flagged_inputs": cs.flagged_inputs,
                        "speed_tracking_rmse_percent": cs.speed.map(|s| num(s.0)),
                        "speed_tracking_r2": cs.speed.map(|s| num(s.1)),
                    }),
                )
            })
            .collect();
        json!({
            "file": self.file,
            "ticks": self.ticks,
            "late_commands": self.late_commands,
            "missed_deadlines": self.overruns,
            "recorder_drops": self.drops,
            "truncated": self.truncated.as_ref().map(|t| json!({
                "reason": t.reason.to_string(),
                "left_out": t.left_out,
                "at_log_time_ns": t.at_log_time_ns,
            })),
            "recovered": self.recovered.as_ref().map(|r| json!({
                "by": r.by,
                "dropped_bytes": r.dropped_bytes,
            })),
            "bad_commands": self.bad_commands,
            "tracking_from": if self.measured { "measured lengths" } else { "true state" },
            "speed_tracking_left_out_ticks": self.speed_left_out,
            "cylinders": cylinders,
            "height_error": self.height.as_ref().map(|h| json!({
                "rmse_cm": num(h.rmse_cm),
                "max_abs_cm": num(h.max_abs_cm),
                "within_2cm": num(h.within_2cm),
                "within_3cm": num(h.within_3cm),
                "convergence_time_s": h.convergence_time_s.map(num),
                "samples": h.samples,
                "rmse_first_third_cm": self.height_thirds.map(|t| num(t.0)),
                "rmse_last_third_cm": self.height_thirds.map(|t| num(t.1)),
            })),
            "latency": self.latency.to_json(),
        })
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "── run summary: {} ──", self.file)?;
        writeln!(
            f,
            "ticks {}   late commands {}   missed deadlines {}   recorder drops {}",
            self.ticks,
            self.late_commands,
            self.overruns,
            self.drops.map_or_else(
                || "unknown (no xcav.drops metadata)".to_string(),
                |d| d.to_string()
            )
        )?;
        if let Some(t) = &self.truncated {
            writeln!(
                f,
                "recording truncated at {}: {} later messages not recorded; the figures below \
                 cover the recorded part only",
                t.reason, t.left_out
            )?;
        }
        if let Some(r) = &self.recovered {
            writeln!(
                f,
                "recording recovered by {} from the .part its stopped recorder left: it ends \
                 where the recorder stopped ({} bytes of an incomplete chunk left out)",
                r.by, r.dropped_bytes
            )?;
        }
        if self.bad_commands > 0 {
            writeln!(
                f,
                "bad commands (non-finite or beyond ±100 %) applied as 0 in {} states",
                self.bad_commands
            )?;
        }
        for (c, cs) in self.cylinders.iter().enumerate() {
            writeln!(
                f,
                "{:<6} commands {:>6}   weights published {:>4} (newest v{})   applied v{}{}",
                cylinder_name(c),
                cs.commands,
                cs.weights_published,
                cs.newest_version,
                cs.applied_version,
                if cs.flagged_inputs > 0 {
                    format!("   implausible inputs in {} commands", cs.flagged_inputs)
                } else {
                    String::new()
                },
            )?;
        }
        // Only when the envelope acted: a run inside it reads as before.
        for (c, cs) in self.cylinders.iter().enumerate() {
            let acted: Vec<String> = xcav_envelope::ENVELOPE_BIT_NAMES
                .iter()
                .zip(&cs.envelope)
                .filter(|(_, n)| **n > 0)
                .map(|(name, n)| format!("{name} {n}"))
                .collect();
            if !acted.is_empty() {
                writeln!(
                    f,
                    "{:<6} safety envelope changed commands: {}",
                    cylinder_name(c),
                    acted.join(", ")
                )?;
            }
        }
        writeln!(
            f,
            "latency per hop (recorded stamps; `xcav latency` prints the same):"
        )?;
        writeln!(f, "{}", self.latency)?;
        let Some(h) = &self.height else {
            return writeln!(
                f,
                "no height error: the recording has no true TCP (`xcav/plant/truth`, simulator only) or no tracking phase"
            );
        };
        if self.measured {
            writeln!(
                f,
                "no true state recorded: speed tracking and height error from the measured lengths \
                 (centred difference over ±{MEASURED_SPEED_HALF_WINDOW} ticks, the machine's kinematics)"
            )?;
        }
        if self.speed_left_out > 0 {
            writeln!(
                f,
                "speed tracking leaves out {} ticks the safety envelope shaped (a zeroed command and {OVERRIDE_SETTLE_TICKS} ticks after it)",
                self.speed_left_out
            )?;
        }
        for (c, cs) in self.cylinders.iter().enumerate() {
            if let Some((rmse, r2)) = cs.speed {
                writeln!(
                    f,
                    "{:<6} speed tracking RMSE {rmse:>6.2} % of max|v_R|   R² {r2:>6.3}",
                    cylinder_name(c)
                )?;
            }
        }
        writeln!(
            f,
            "height error: RMSE {:.2} cm   max {:.2} cm   within ±2 cm {:.1} %   within ±3 cm {:.1} %   converged {}",
            h.rmse_cm,
            h.max_abs_cm,
            100.0 * h.within_2cm,
            100.0 * h.within_3cm,
            h.convergence_time_s.map_or("never".to_string(), |t| format!("{t:.1} s into tracking"))
        )?;
        if let Some((a, b)) = self.height_thirds {
            writeln!(
                f,
                "height RMSE first third {a:.2} cm → last third {b:.2} cm"
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{PlantState, PlantTruth, Setpoint};

    /// Without a true state, the tracking figures come from the measured lengths: a plant that
    /// follows the setpoint's speed exactly 1 cm below its TCP path scores ~0 % and 1 cm.
    #[test]
    fn a_recording_without_truth_is_scored_from_the_measured_lengths() {
        let machine = excavator::MachineDescription::default_machine();
        let kin = excavator::Kinematics::new(&machine);
        let dt = 0.01;
        let at = |k: u64| {
            let x = 6.0 - 0.2 * (k as f64 * dt) - 0.05 * (k as f64 * dt).powi(2);
            let s = kin
                .inverse(excavator::Pose::new(x, -1.61, -0.8))
                .expect("reachable");
            (x, s)
        };
        let mut rec = Recording::default();
        for k in 0..300u64 {
            let mut st = PlantState::default();
            st.header.tick = k;
            st.time_s = k as f64 * dt;
            st.s = at(k).1;
            rec.states.push(st);
            if (20..280).contains(&k) {
                let mut sp = Setpoint::default();
                sp.header.tick = k;
                sp.phase = PHASE_TRACKING;
                let (x, _) = at(k);
                let (a, b) = (at(k - 1).1, at(k + 1).1);
                sp.v = std::array::from_fn(|c| (b[c] - a[c]) / (2.0 * dt));
                sp.tcp = [x, -1.6, -0.8];
                rec.setpoints.push(sp);
            }
        }
        assert!(
            Summary::of_recording(&rec, "r").height.is_none(),
            "no truth"
        );
        let s = Summary::of_measured(&rec, "r", &machine);
        assert!(s.measured);
        let h = s.height.expect("height error");
        assert_eq!(h.samples, 260);
        assert!((h.max_abs_cm - 1.0).abs() < 1e-6, "{h:?}");
        for (c, cs) in s.cylinders.iter().enumerate() {
            let (rmse, _) = cs.speed.expect("speed tracking");
            assert!(rmse < 0.5, "cylinder {c}: {rmse} %");
        }
        let text = s.to_string();
        assert!(text.contains("from the measured lengths"), "{text}");
        assert_eq!(s.to_json()["tracking_from"], "measured lengths");
        // A plant standing still does not track.
        for st in &mut rec.states {
            st.s = at(0).1;
        }
        let still = Summary::of_measured(&rec, "r", &machine);
        assert!(still.cylinders.iter().all(|c| c.speed.unwrap().0 > 50.0));
    }

    /// A plant the envelope stopped for ticks 100..110 of 0..300: speed tracking leaves those
    /// and the settling after them out (and counts them), the height error keeps them.
    #[test]
    fn speed_tracking_leaves_out_what_a_zeroed_command_shaped() {
        let mut rec = Recording::default();
        for k in 0..300u64 {
            let mut st = PlantState::default();
            st.header.tick = k;
            st.time_s = k as f64 * 0.01;
            rec.states.push(st);
            let mut sp = Setpoint::default();
            sp.header.tick = k;
            sp.phase = PHASE_TRACKING;
            sp.v = [0.1; N_CYLINDERS];
            sp.tcp = [5.0, -1.6, 0.0];
            rec.setpoints.push(sp);
            let stopped = (100..=110 + OVERRIDE_SETTLE_TICKS).contains(&k);
            let mut tr = PlantTruth::default();
            tr.header.tick = k;
            tr.v = [if stopped { 0.0 } else { 0.1 }; N_CYLINDERS];
            tr.tcp = [5.0, if stopped { -1.55 } else { -1.6 }, 0.0];
            rec.truths.push(tr);
            let mut cmd = shm_types::Command::default();
            cmd.header.tick = k;
            if (100..=110).contains(&k) {
                cmd.envelope = shm_types::ENVELOPE_STROKE;
            }
            rec.commands[1].push(cmd);
        }
        let s = Summary::of_recording(&rec, "synthetic");
        assert_eq!(s.speed_left_out, 11 + OVERRIDE_SETTLE_TICKS as usize);
        for cs in &s.cylinders {
            assert!(cs.speed.expect("speed tracking").0 < 1e-9, "{cs:?}");
        }
        assert!((s.height.expect("height").max_abs_cm - 5.0).abs() < 1e-6);
        assert!(s.to_string().contains("leaves out 61 ticks"), "{s}");
        // A clip (not a zeroing) is the controller's own command: nothing is left out.
        for m in &mut rec.commands[1] {
            if m.envelope != 0 {
                m.envelope = shm_types::ENVELOPE_SLEW;
            }
        }
        let clipped = Summary::of_recording(&rec, "synthetic");
        assert_eq!(clipped.speed_left_out, 0);
        assert!(clipped.cylinders[0].speed.unwrap().0 > 10.0);
    }

    /// Tracked setpoints at ticks 100..160, stored out of order: `tick - t0` with t0 = the
    /// first one stored underflowed (a panic with overflow checks, times near 1.8e17 s
    /// without).
    #[test]
    fn setpoints_out_of_tick_order_give_times_from_the_first_tick() {
        let mut rec = Recording::default();
        for k in 0..200u64 {
            let mut st = PlantState::default();
            st.header.tick = k;
            st.time_s = k as f64 * 0.01;
            rec.states.push(st);
        }
        let mut ticks: Vec<u64> = (100..160).collect();
        ticks.swap(0, 30);
        ticks.reverse();
        for k in ticks {
            let mut sp = Setpoint::default();
            sp.header.tick = k;
            sp.phase = PHASE_TRACKING;
            sp.tcp = [5.0, -1.6, 0.0];
            rec.setpoints.push(sp);
            let mut tr = PlantTruth::default();
            tr.header.tick = k;
            // 1 cm above the line for the first 10 ticks, on it after.
            tr.tcp = [5.0, if k < 110 { -1.59 } else { -1.6 }, 0.0];
            rec.truths.push(tr);
        }
        let s = Summary::of_recording(&rec, "synthetic");
        let h = s.height.expect("height error");
        assert_eq!(h.samples, 60);
        assert!((h.max_abs_cm - 1.0).abs() < 1e-9, "{h:?}");
        // Always within 2 cm, so it has settled from the first tracked tick on.
        assert_eq!(h.convergence_time_s, Some(0.0), "{h:?}");
        let (first, last) = s.height_thirds.expect("thirds");
        assert!(first > 0.5 && last == 0.0, "{first} {last}");
    }
}
