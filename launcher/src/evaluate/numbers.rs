//! What `xcav evaluate` measured, as `report.json` holds it: every number the tables print and
//! the setup they describe, so that `report.md` is a pure rendering of the JSON
//! ([`super::tables::report`]). `xcav evaluate --render report.json` prints it again;
//! docs/results.md is checked against docs/reports/evaluate.json that way (tests/readme.rs).
//!
//! Non-finite values (a fit without samples) are written as `null` and read back as NaN.

use anyhow::Result;
use serde::{Deserialize, Serialize};
use shm_types::{cylinder_name, N_CYLINDERS};

use super::config::{EvaluateConfig, MachineSpec};
use super::score::{DeadBandSweep, FirstStroke, CONVERGENCE_FACTOR};
use super::{Accuracy, BadDataFits, ByScoring, Evaluation, RunResult};

/// The whole report: the setup and one entry per machine and seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    /// The cylinders, in the order of every per-cylinder array.
    pub cylinders: [String; N_CYLINDERS],
    /// What was evaluated, and how.
    pub setup: Setup,
    /// Per machine and seed, in the order they ran.
    pub evaluations: Vec<Measured>,
}

/// What the tables describe besides the numbers: the evaluation file, the machines, the runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Setup {
    /// The evaluation file's name (`embedded` for the built-in one).
    pub evaluation_file: String,
    /// The base stack's file name.
    pub stack_file: String,
    /// The noise seeds.
    pub seeds: Vec<u64>,
    /// The stack's control period [s].
    pub period_s: f64,
    /// Each cylinder's evaluation smoother, described (the accuracy tables' caption).
    pub smoothers: String,
    /// The position feedback of the feedback runs, described.
    pub feedback: String,
    /// Ticks after a command the envelope zeroed that speed tracking leaves out.
    pub override_settle_ticks: usize,
    /// Convergence: every later stroke's RMSE within this factor of the last stroke's in its
    /// direction.
    pub convergence_factor: f64,
    /// The machines, in the tables' order.
    pub machines: Vec<MachineRow>,
    /// The held-out runs, in the file's order.
    pub held_out: Vec<Described>,
    /// The bad-data scenarios, in the file's order.
    pub bad_data: Vec<Described>,
}

/// One machine of the Machines table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MachineRow {
    /// Its name in the evaluation file.
    pub name: String,
    /// The machine description's file name.
    pub file: String,
    /// The simulator's tolerance draw.
    pub tolerance_seed: u64,
    /// Normal or power mode.
    pub mode: String,
    /// The valves' dead bands [% of full deflection] boom, arm, bucket.
    pub dead_band_percent: [f64; N_CYLINDERS],
    /// The payload [kg].
    pub payload_kg: f64,
    /// What the machine is.
    pub about: String,
    /// Kept out of every tuning decision.
    pub held_out: bool,
}

/// A named run of the evaluation file, with its description.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Described {
    /// Name.
    pub name: String,
    /// What it is.
    pub about: String,
}

/// Everything measured on one machine with one seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Measured {
    /// Machine name.
    pub machine: String,
    /// Noise seed.
    pub seed: u64,
    /// Wrong-sign and falling commands of each adapted inverse through the dead band.
    pub dead_band: [DeadBandSweep; N_CYLINDERS],
    /// Model accuracy: each set of weights on each run's data.
    pub accuracy: ByScoring<Accuracy>,
    /// Feed-forward only, golden weights.
    pub fixed: RunNumbers,
    /// Feed-forward only, learning.
    pub learning: RunNumbers,
    /// Feedback, golden weights.
    pub fixed_feedback: RunNumbers,
    /// Feedback, learning.
    pub learning_feedback: RunNumbers,
    /// Held-out runs (frozen adapted weights), in the file's order.
    pub held_out: Vec<RunNumbers>,
    /// Bad-data scenarios, in the file's order.
    pub bad_data: Vec<BadDataNumbers>,
}

/// One bad-data scenario's numbers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BadDataNumbers {
    /// The learning run with the fault (feed-forward).
    pub learning: RunNumbers,
    /// The published weights, frozen, on the clean run.
    pub clean: RunNumbers,
    /// The golden, the cleanly adapted and the published weights on the clean run.
    pub accuracy: ByScoring<BadDataFits>,
}

/// One run's numbers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunNumbers {
    /// Speed tracking per cylinder over the tracking phase (`None` without one).
    pub speed: [Option<Tracking>; N_CYLINDERS],
    /// Convergence per cylinder [s from the first update] (learning runs; `None`: never).
    pub convergence_s: [Option<f64>; N_CYLINDERS],
    /// Height error over the tracking phase (`None` without one).
    pub height: Option<Height>,
    /// The first tracking stroke alone.
    pub first_stroke: FirstStroke,
    /// Tracking-phase ticks speed tracking left out (a command the envelope zeroed shaped them).
    pub speed_left_out_ticks: usize,
}

/// Speed tracking of one cylinder.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Tracking {
    /// RMSE(v_R − v) [% of max |v_R|].
    #[serde(with = "finite")]
    pub rmse_percent: f64,
    /// R².
    #[serde(with = "finite")]
    pub r2: f64,
}

/// The height error z_TCP − z_ref.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Height {
    /// RMSE [cm].
    #[serde(with = "finite")]
    pub rmse_cm: f64,
    /// max |error| [cm].
    #[serde(with = "finite")]
    pub max_abs_cm: f64,
    /// Fraction of ticks within ±2 cm.
    #[serde(with = "finite")]
    pub within_2cm: f64,
}

impl Report {
    /// The report of `evals`, run from evaluation file `cfg` (named `cfg_name`) on `machines`
    /// with `seeds`.
    pub fn of(
        cfg: &EvaluateConfig,
        cfg_name: &str,
        machines: &[&MachineSpec],
        seeds: &[u64],
        evals: &[Evaluation],
    ) -> Result<Self> {
        Ok(Report {
            cylinders: std::array::from_fn(|c| cylinder_name(c).to_string()),
            setup: Setup::of(cfg, cfg_name, machines, seeds)?,
            evaluations: evals.iter().map(Measured::of).collect(),
        })
    }
}

impl Setup {
    fn of(
        cfg: &EvaluateConfig,
        cfg_name: &str,
        machines: &[&MachineSpec],
        seeds: &[u64],
    ) -> Result<Self> {
        let stack = xcav_stack::Stack::load(&cfg.stack)?;
        let period_s = stack.period_s();
        let file_name = |p: &std::path::Path| {
            p.file_name().map_or_else(
                || p.display().to_string(),
                |f| f.to_string_lossy().into_owned(),
            )
        };
        let described = |name: &str, about: &str| Described {
            name: name.to_string(),
            about: about.to_string(),
        };
        Ok(Setup {
            evaluation_file: cfg_name.to_string(),
            stack_file: file_name(&cfg.stack),
            seeds: seeds.to_vec(),
            period_s,
            smoothers: super::tables::smoother_caption(period_s)?,
            feedback: feedback(cfg, stack.controller.as_ref()),
            override_settle_ticks: crate::report::OVERRIDE_SETTLE_TICKS as usize,
            convergence_factor: CONVERGENCE_FACTOR,
            machines: machines
                .iter()
                .map(|m| {
                    let p = m.params()?;
                    Ok(MachineRow {
                        name: m.name.clone(),
                        file: file_name(&m.file),
                        tolerance_seed: m.tolerance_seed,
                        mode: m.mode.as_str().to_string(),
                        dead_band_percent: p.sections.map(|s| 100.0 * s.deadband),
                        payload_kg: p.payload_kg,
                        about: m.about.clone(),
                        held_out: m.held_out,
                    })
                })
                .collect::<Result<_>>()?,
            held_out: cfg
                .held_out
                .iter()
                .map(|h| described(&h.name, &h.about))
                .collect(),
            bad_data: cfg
                .bad_data
                .iter()
                .map(|b| described(&b.name, &b.about))
                .collect(),
        })
    }
}

/// The feedback runs' position loop, described.
fn feedback(cfg: &EvaluateConfig, ctrl: Option<&xcav_stack::ControllerSection>) -> String {
    ctrl.filter(|c| c.speed_feedback).map_or_else(
        || format!("{:.0} % per m", cfg.feedback_gain),
        |c| {
            let warp = if c.time_warp {
                format!(
                    "; the reference followed delayed by the pump's lag (the flow share \
                     √(Δp_sys / margin) measured, the lag given back at {} /s)",
                    c.time_warp_recovery_per_s
                )
            } else {
                String::new()
            };
            format!(
                "the position error as a speed correction through the inverse, its gain from \
                 each model's dead time at a {:.0}° phase margin; {:.0} % per m while \
                 standing{warp}",
                c.phase_margin_deg, cfg.feedback_gain
            )
        },
    )
}

impl RunNumbers {
    /// Of a run's result.
    pub fn of(r: &RunResult) -> Self {
        RunNumbers {
            speed: std::array::from_fn(|c| {
                r.summary.cylinders[c]
                    .speed
                    .map(|(rmse_percent, r2)| Tracking { rmse_percent, r2 })
            }),
            convergence_s: r.convergence,
            height: r.summary.height.map(|h| Height {
                rmse_cm: h.rmse_cm,
                max_abs_cm: h.max_abs_cm,
                within_2cm: h.within_2cm,
            }),
            first_stroke: r.first_stroke,
            speed_left_out_ticks: r.summary.speed_left_out,
        }
    }

    /// Speed-tracking RMSE of cylinder `c` [%].
    pub fn speed_rmse(&self, c: usize) -> Option<f64> {
        self.speed[c].map(|t| t.rmse_percent)
    }
}

impl Measured {
    /// Of one machine and seed's evaluation.
    pub fn of(e: &Evaluation) -> Self {
        Measured {
            machine: e.machine.clone(),
            seed: e.seed,
            dead_band: e.dead_band,
            accuracy: e.accuracy.clone(),
            fixed: RunNumbers::of(&e.fixed),
            learning: RunNumbers::of(&e.learning),
            fixed_feedback: RunNumbers::of(&e.fixed_fb),
            learning_feedback: RunNumbers::of(&e.learning_fb),
            held_out: e.held_out.iter().map(RunNumbers::of).collect(),
            bad_data: e
                .bad_data
                .iter()
                .map(|b| BadDataNumbers {
                    learning: RunNumbers::of(&b.learning),
                    clean: RunNumbers::of(&b.clean),
                    accuracy: b.accuracy.clone(),
                })
                .collect(),
        }
    }
}

/// `f64` as a JSON number, or `null` when not finite (read back as NaN): JSON has no NaN.
pub mod finite {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes `x`, `null` when not finite.
    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else {
            s.serialize_none()
        }
    }

    /// Reads a number, `null` as NaN.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    /// The same for per-cylinder arrays.
    pub mod array {
        use serde::{Deserialize, Deserializer, Serialize, Serializer};
        use shm_types::N_CYLINDERS;

        /// Writes each value, `null` when not finite.
        pub fn serialize<S: Serializer>(x: &[f64; N_CYLINDERS], s: S) -> Result<S::Ok, S::Error> {
            x.map(|v| v.is_finite().then_some(v)).serialize(s)
        }

        /// Reads each value, `null` as NaN.
        pub fn deserialize<'de, D: Deserializer<'de>>(
            d: D,
        ) -> Result<[f64; N_CYLINDERS], D::Error> {
            Ok(<[Option<f64>; N_CYLINDERS]>::deserialize(d)?.map(|v| v.unwrap_or(f64::NAN)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Serialize, Deserialize)]
    struct T {
        #[serde(with = "finite")]
        x: f64,
        #[serde(with = "finite::array")]
        a: [f64; N_CYLINDERS],
    }

    #[test]
    fn non_finite_values_round_trip_as_null() {
        let t = T {
            x: f64::NAN,
            a: [1.25, f64::INFINITY, -0.1],
        };
        let json = serde_json::to_string(&t).unwrap();
        assert_eq!(json, r#"{"x":null,"a":[1.25,null,-0.1]}"#);
        let back: T = serde_json::from_str(&json).unwrap();
        assert!(back.x.is_nan() && back.a[1].is_nan());
        assert_eq!((back.a[0], back.a[2]), (1.25, -0.1));
    }

    #[test]
    fn every_float_reads_back_bit_for_bit() {
        // The rendering from report.json must equal the one from memory.
        for x in [
            0.1 + 0.2,
            1.0 / 3.0,
            2.36e-7,
            123_456.789_012_345,
            f64::MIN_POSITIVE,
        ] {
            let t = T {
                x,
                a: [x; N_CYLINDERS],
            };
            let back: T = serde_json::from_str(&serde_json::to_string(&t).unwrap()).unwrap();
            assert_eq!(back.x.to_bits(), x.to_bits());
        }
    }
}
