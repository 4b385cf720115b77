//! What `xcav evaluate` measures in one recording: model accuracy on smoothed and on true
//! features, speed tracking traces, convergence and the weights the learner ended with.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::{bail, Context, Result};
use excavator::metrics;
use excavator::FeaturePipeline;
use lomonet::Lmn;
use shm_types::{cylinder_name, N_CYLINDERS, PHASE_TRACKING};
use xcav_recorder::Recording;

use crate::inverse::{for_each_sample, signals, Features};

/// RMSE [% of full deflection] and R² of a model predicting the recorded commands.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fit {
    /// RMSE [%].
    #[serde(with = "super::numbers::finite")]
    pub rmse: f64,
    /// R².
    #[serde(with = "super::numbers::finite")]
    pub r2: f64,
    /// Samples scored.
    pub samples: usize,
}

/// Which features a model is scored on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scoring {
    /// The sensors through the model's own pipeline smoother (centred): what a real machine
    /// allows.
    Smoothed,
    /// The simulator's true speed, acceleration and Δp_sys.
    Truth,
}

/// A recording opened once and scored many ways.
pub struct Scored {
    file: String,
    rec: Recording,
    tracking: BTreeSet<usize>,
    /// Time of each plant tick since the first state [s].
    times: BTreeMap<u64, f64>,
}

/// Per-cylinder tracking-phase traces: time since the first state [s], v_R and the true v.
#[derive(Debug, Clone, Default)]
pub struct Traces {
    /// Time [s] (from the first plant state).
    pub t: Vec<f64>,
    /// Reference speed [m/s] per cylinder.
    pub v_ref: [Vec<f64>; N_CYLINDERS],
    /// True speed [m/s] per cylinder.
    pub v: [Vec<f64>; N_CYLINDERS],
    /// Height error z_TCP − z_ref [m].
    pub e_z: Vec<f64>,
    /// Whether the sample judges the controller: false where the safety envelope had zeroed a
    /// command that shaped it (`report::overridden_ticks`); speed tracking leaves those out.
    pub judged: Vec<bool>,
}

impl Traces {
    /// (v_R, v) of cylinder `c` over the samples of `range` that speed tracking judges.
    fn judged_speeds(&self, c: usize, range: std::ops::Range<usize>) -> (Vec<f64>, Vec<f64>) {
        range
            .filter(|&i| self.judged[i])
            .map(|i| (self.v_ref[c][i], self.v[c][i]))
            .unzip()
    }
}

impl Scored {
    /// Opens `path`.
    pub fn open(path: &Path) -> Result<Self> {
        let rec = Recording::open(path)?;
        let file = path.display().to_string();
        let Some(first) = rec.states.first() else {
            bail!("{file}: no plant states");
        };
        let tick0 = first.header.tick;
        let tracking = rec
            .setpoints
            .iter()
            .filter(|sp| sp.phase == PHASE_TRACKING)
            .filter_map(|sp| sp.header.tick.checked_sub(tick0))
            .map(|k| k as usize)
            .collect();
        let t0 = first.time_s;
        let times = rec
            .states
            .iter()
            .map(|s| (s.header.tick, s.time_s - t0))
            .collect();
        Ok(Scored {
            file,
            rec,
            tracking,
            times,
        })
    }

    /// The recording's file name, for messages.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The recording.
    pub fn recording(&self) -> &Recording {
        &self.rec
    }

    /// How well `model` (cylinder `c`) predicts the commands of the tracking phase.
    /// [`Scored::fit`] of every cylinder's model.
    pub fn fits(
        &self,
        models: &[Lmn; N_CYLINDERS],
        scoring: Scoring,
    ) -> Result<[Fit; N_CYLINDERS]> {
        Ok([
            self.fit(0, &models[0], scoring)?,
            self.fit(1, &models[1], scoring)?,
            self.fit(2, &models[2], scoring)?,
        ])
    }

    pub fn fit(&self, c: usize, model: &Lmn, scoring: Scoring) -> Result<Fit> {
        let p = FeaturePipeline::from_metadata(model.metadata())
            .with_context(|| format!("the {} model", cylinder_name(c)))?;
        let features = match scoring {
            Scoring::Smoothed => Features::Smoothed([p.half_window; N_CYLINDERS]),
            Scoring::Truth => Features::Truth,
        };
        let (sig, _) = signals(&self.rec, &self.file, features)?;
        let names = model.feature_names().to_vec();
        let mut data = lomonet::Dataset::new(names.clone(), model.output_name().to_string());
        for_each_sample(&sig, c, &names, p.delay_ticks, p.min_speed, |k, x, u| {
            if self.tracking.contains(&k) {
                data.push(x, u)?;
            }
            Ok::<(), lomonet::LmnError>(())
        })?;
        if data.len() < 50 {
            bail!(
                "{}: only {} tracking samples of the {} cylinder to score",
                self.file,
                data.len(),
                cylinder_name(c)
            );
        }
        let pred = model.predict_batch(&data);
        Ok(Fit {
            rmse: metrics::rmse(&data.y, &pred),
            r2: metrics::r2(&data.y, &pred),
            samples: data.len(),
        })
    }

    /// The models the controllers ended the run with: `models` with the learner's last weights
    /// (an error when a cylinder has none or they belong to another partition).
    pub fn adapted(&self, models: &[Lmn; N_CYLINDERS]) -> Result<[Lmn; N_CYLINDERS]> {
        let mut out = models.clone();
        for (c, m) in out.iter_mut().enumerate() {
            let name = cylinder_name(c);
            let w = self.rec.weights[c].last().with_context(|| {
                format!("{}: the learner published no {name} weights", self.file)
            })?;
            if w.fingerprint != m.fingerprint() {
                bail!(
                    "{}: the {name} weights belong to partition {:016x}, the model is {:016x}",
                    self.file,
                    w.fingerprint,
                    m.fingerprint()
                );
            }
            m.set_weights(w.used())?;
        }
        Ok(out)
    }

    /// Time [s from the first state] of the first weights that carry an RLS update, per cylinder.
    pub fn first_update_s(&self) -> [Option<f64>; N_CYLINDERS] {
        std::array::from_fn(|c| {
            self.rec.weights[c]
                .iter()
                .find(|w| w.updates > 0)
                .and_then(|w| self.times.get(&w.header.tick).copied())
        })
    }

    /// Tracking-phase traces (setpoint k against truth k).
    pub fn traces(&self) -> Traces {
        let truths: BTreeMap<u64, _> = self.rec.truths.iter().map(|t| (t.header.tick, t)).collect();
        let overridden = crate::report::overridden_ticks(&self.rec);
        let mut tr = Traces::default();
        for sp in self
            .rec
            .setpoints
            .iter()
            .filter(|sp| sp.phase == PHASE_TRACKING)
        {
            let (Some(truth), Some(&t)) =
                (truths.get(&sp.header.tick), self.times.get(&sp.header.tick))
            else {
                continue;
            };
            tr.t.push(t);
            for c in 0..N_CYLINDERS {
                tr.v_ref[c].push(sp.v[c]);
                tr.v[c].push(truth.v[c]);
            }
            tr.e_z.push(truth.tcp[1] - sp.tcp[1]);
            tr.judged.push(!overridden.contains(&sp.header.tick));
        }
        tr
    }
}

/// Convergence of a learning run per cylinder: seconds from the first RLS update until the
/// start of the stroke from which on every one-way stroke's speed-tracking RMSE stays within
/// [`CONVERGENCE_FACTOR`] × that of the last stroke in its direction
/// ([`metrics::stroke_convergence_time`]).
pub fn convergence(scored: &Scored, traces: &Traces) -> [Option<f64>; N_CYLINDERS] {
    let first = scored.first_update_s();
    let ranges = strokes(traces);
    std::array::from_fn(|c| {
        let per_stroke: Vec<metrics::Stroke> = ranges
            .iter()
            .map(|r| {
                let (v_ref, v) = traces.judged_speeds(c, r.clone());
                metrics::Stroke {
                    start: traces.t[r.start],
                    end: traces.t[r.end - 1],
                    rms: (!v.is_empty()).then(|| metrics::rmse(&v_ref, &v)),
                }
            })
            .collect();
        metrics::stroke_convergence_time(&per_stroke, CONVERGENCE_FACTOR, first[c]?)
    })
}

/// "Converged": a stroke within this factor of the last stroke in its direction.
pub const CONVERGENCE_FACTOR: f64 = 1.5;

impl Scored {
    /// (true speed at k, command of k − `delay`) over the tracking phase, for cylinder `c`.
    pub fn speed_command_pairs(&self, c: usize, delay: usize) -> Vec<(f64, f64)> {
        let Some(first) = self.rec.states.first() else {
            return Vec::new();
        };
        let tick0 = first.header.tick;
        let u: BTreeMap<u64, f64> = self.rec.commands[c]
            .iter()
            .map(|m| (m.header.tick, m.u))
            .collect();
        self.rec
            .truths
            .iter()
            .filter(|t| {
                t.header
                    .tick
                    .checked_sub(tick0)
                    .is_some_and(|k| self.tracking.contains(&(k as usize)))
            })
            .filter_map(|t| {
                let j = t.header.tick.checked_sub(delay as u64)?;
                u.get(&j).map(|&u| (t.v[c], u))
            })
            .collect()
    }
}

/// The one-way tracking strokes of a run's traces, in plan order: runs of samples split at the
/// pauses (a gap of more than [`STROKE_GAP_S`] in the tracking phase's time). Never empty
/// ranges.
pub fn strokes(traces: &Traces) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, w) in traces.t.windows(2).enumerate() {
        if w[1] - w[0] > STROKE_GAP_S {
            out.push(start..i + 1);
            start = i + 1;
        }
    }
    if start < traces.t.len() {
        out.push(start..traces.t.len());
    }
    out
}

/// The first tracking stroke of a run's traces (empty without samples).
pub fn first_stroke(traces: &Traces) -> std::ops::Range<usize> {
    strokes(traces).into_iter().next().unwrap_or(0..0)
}

/// A gap in the tracking phase's time longer than this ends a stroke [s].
pub const STROKE_GAP_S: f64 = 0.05;

/// What the first stroke alone scores: speed tracking per cylinder [% of max |v_R|] and the
/// largest |height error| [cm] (NaN without samples).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FirstStroke {
    /// RMSE(v_R − v) in % of max |v_R| of the stroke, per cylinder.
    #[serde(with = "super::numbers::finite::array")]
    pub tracking: [f64; N_CYLINDERS],
    /// max |z_TCP − z_ref| [cm].
    #[serde(with = "super::numbers::finite")]
    pub height_max_cm: f64,
}

impl FirstStroke {
    /// Of `traces`.
    pub fn of(traces: &Traces) -> Self {
        let r = first_stroke(traces);
        FirstStroke {
            tracking: std::array::from_fn(|c| {
                let (v_ref, v) = traces.judged_speeds(c, r.clone());
                metrics::rmse_percent(&v_ref, &v)
            }),
            height_max_cm: if r.is_empty() {
                f64::NAN
            } else {
                100.0 * traces.e_z[r].iter().fold(0.0f64, |m, e| m.max(e.abs()))
            },
        }
    }
}

/// Commands of the controller's inverse (the network bridged through the dead band's gap,
/// `xcav_controller::inverse`) that have the wrong sign, and that fall while v rises, on its
/// sweep across ±2× the gap at a = 0 and Δp_sys 25 and 5 bar.
pub fn dead_band_sweep(model: &Lmn) -> Result<DeadBandSweep> {
    use xcav_controller::inverse::{falls, wrong_signs, DeadBandGap};
    let p = FeaturePipeline::from_metadata(model.metadata())?;
    let names = model.feature_names();
    let Some(gap) = DeadBandGap::of(model, p.min_speed) else {
        bail!("the model has no speed input");
    };
    let mut out = DeadBandSweep::default();
    for dp in [25.0, 5.0] {
        let x: Vec<f64> = names
            .iter()
            .map(|n| if n == "dp_sys" { dp } else { 0.0 })
            .collect();
        let sweep = gap.sweep(model, &x);
        out.wrong_sign += wrong_signs(&sweep);
        out.falling += falls(&sweep);
    }
    Ok(out)
}

/// What [`dead_band_sweep`] counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DeadBandSweep {
    /// Commands with the wrong sign (or non-finite, or not 0 at v = 0).
    pub wrong_sign: usize,
    /// Commands that fall by more than `MONOTONE_SLACK` from the point before.
    pub falling: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Traces sampled every 10 ms over `strokes` of `len` samples with 1 s pauses between.
    fn traces(strokes: usize, len: usize) -> Traces {
        let mut tr = Traces::default();
        for s in 0..strokes {
            for i in 0..len {
                tr.t.push(11.0 * s as f64 + 0.01 * i as f64);
                tr.judged.push(true);
            }
        }
        tr
    }

    #[test]
    fn strokes_split_at_the_pauses() {
        let tr = traces(3, 100);
        assert_eq!(strokes(&tr), vec![0..100, 100..200, 200..300]);
        assert_eq!(first_stroke(&tr), 0..100);
        // A missing tick or two within a stroke does not split it.
        let mut gappy = traces(1, 100);
        gappy.t.remove(50);
        gappy.judged.remove(50);
        assert_eq!(strokes(&gappy), vec![0..99]);
        assert!(strokes(&Traces::default()).is_empty());
        assert_eq!(first_stroke(&Traces::default()), 0..0);
    }
}
