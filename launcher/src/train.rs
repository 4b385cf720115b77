//! `xcav train`: recordings → the three golden-sample cylinder models (paper Table 1).
//!
//! Inverse-model samples are built offline with the centred smoother of the feature pipeline
//! (`excavator::features`, no lag): features (speed, acceleration, Δp_sys) at tick k, target the
//! command of tick k − d, where the dead time d is found per cylinder by maximising the
//! correlation between command and speed. The pipeline (d, windows, gate) is stored in the
//! model's metadata, so the learner, the controller and the evaluation use the same one.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use lomonet::{Dataset, Lmn, TrainConfig};
use shm_types::{cylinder_name, N_CYLINDERS};
use xcav_recorder::Recording;

use crate::inverse::{delay_ticks, for_each_sample, signals, Features, Signals};
use excavator::FeaturePipeline;

/// `xcav train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// MCAP recordings of golden-sample runs (`xcav collect`).
    #[arg(required = true)]
    pub recordings: Vec<PathBuf>,
    /// Where the models go.
    #[arg(long, default_value = "models/golden")]
    pub out_dir: PathBuf,
    /// Scale every Table 1 model size by this factor (e.g. 0.2 for a quick pipeline test).
    #[arg(long, default_value_t = 1.0)]
    pub size_factor: f64,
    /// Splits in a row without a new best validation error before training stops (the best
    /// network of the history is returned either way).
    #[arg(long, default_value_t = 1000)]
    pub patience: usize,
    /// Samples with |v| below this [m/s] are left out: the cylinder stands still (dead band), so
    /// the command is ambiguous. Gating on the feature, not on u, keeps the fit unbiased.
    #[arg(long, default_value_t = 0.004)]
    pub min_speed: f64,
    /// Cylinders whose model is one network per direction of motion, joined with a crisp cut
    /// at speed 0 (the inverse jumps across the dead band there); the others get one network
    /// over both directions, as in the paper.
    #[arg(long, value_enum, value_delimiter = ',', default_values = ["boom", "arm", "bucket"])]
    pub direction_split: Vec<xcav_controller::Cylinder>,
    /// Recordings of the same machine kept out of training (another excitation run, e.g.
    /// `xcav collect --seed N`): each model is scored on them too (RMSE, R²), with the dead
    /// time and inputs found on the training recordings.
    #[arg(long, num_args = 1..)]
    pub held_out: Vec<PathBuf>,
}

/// Cylinder `c`'s samples of `sigs` with the inputs `names` paired at dead time `d` [ticks]:
/// the held-out data of a model trained with them.
fn held_out_samples(
    sigs: &[Signals],
    c: usize,
    names: &[String],
    d: usize,
    min_speed: f64,
) -> Result<Dataset> {
    let mut out = Dataset::new(names.to_vec(), "u".into());
    for sig in sigs {
        for_each_sample(sig, c, names, d, min_speed, |_, x, u| out.push(x, u))?;
    }
    Ok(out)
}

/// Paper Table 1: inputs, number of local models and smoothness per cylinder.
pub fn table1(cylinder: usize) -> (Vec<&'static str>, usize, f64) {
    match cylinder {
        0 => (vec!["speed", "acceleration", "dp_sys"], 110, 1.5),
        1 => (vec!["speed", "acceleration"], 90, 1.2),
        _ => (vec!["speed", "dp_sys"], 51, 1.2),
    }
}

/// The smoother half-windows of excitation data: every cylinder's training window is the
/// same (see the pipeline's docs).
pub fn training_windows() -> [usize; N_CYLINDERS] {
    [0, 1, 2].map(|c| FeaturePipeline::for_training(c, 0, 0.004).train_half_window)
}

/// Cylinder `c`'s training and validation samples of the recordings' signals, and the dead
/// time they are paired with [ticks].
#[cfg(test)]
pub fn samples(sigs: &[Signals], c: usize, min_speed: f64) -> Result<(Dataset, Dataset, usize)> {
    let names: Vec<String> = table1(c).0.iter().map(|s| s.to_string()).collect();
    samples_of(sigs, c, &names, min_speed)
}

/// The inputs that vary, and those that do not with their value.
pub type UsableInputs = (Vec<String>, Vec<(String, f64)>);

/// Cylinder `c`'s Table 1 inputs that vary in the recordings' usable samples, and those that do
/// not, with their value: a reading that is constant (a machine without that sensor, a pump
/// whose margin never moves) says nothing the model could learn, and cannot be partitioned.
pub fn usable_inputs(sigs: &[Signals], c: usize, min_speed: f64) -> Result<UsableInputs> {
    let names: Vec<String> = table1(c).0.iter().map(|s| s.to_string()).collect();
    let d = delay_ticks(sigs, c, min_speed);
    let mut range = vec![(f64::INFINITY, f64::NEG_INFINITY); names.len()];
    for sig in sigs {
        for_each_sample(sig, c, &names, d, min_speed, |_, x, _| {
            for (r, v) in range.iter_mut().zip(x) {
                *r = (r.0.min(*v), r.1.max(*v));
            }
            Ok::<_, anyhow::Error>(())
        })?;
    }
    let (mut varying, mut constant) = (Vec::new(), Vec::new());
    for (name, (lo, hi)) in names.into_iter().zip(range) {
        // Speed is what the inverse is of: it is always an input.
        if name != "speed" && lo.is_finite() && hi - lo <= 1e-9 * lo.abs().max(1.0) {
            constant.push((name, lo));
        } else {
            varying.push(name);
        }
    }
    Ok((varying, constant))
}

/// Cylinder `c`'s training and validation samples with the inputs `names`, and the dead time
/// they are paired with [ticks].
pub fn samples_of(
    sigs: &[Signals],
    c: usize,
    names: &[String],
    min_speed: f64,
) -> Result<(Dataset, Dataset, usize)> {
    let names: Vec<String> = names.to_vec();
    let d = delay_ticks(sigs, c, min_speed);
    let mut train = Dataset::new(names.clone(), "u".into());
    let mut val = Dataset::new(names.clone(), "u".into());
    for sig in sigs {
        for_each_sample(sig, c, &names, d, min_speed, |k, x, u| {
            // Every 7th block of 5 s goes to validation: held-out data from every segment.
            let target = if (k / 500) % 7 == 6 {
                &mut val
            } else {
                &mut train
            };
            target.push(x, u)
        })?;
    }
    Ok((train, val, d))
}

/// Trains and writes the three models.
pub fn run(a: TrainArgs) -> Result<()> {
    let mut sigs = Vec::new();
    let mut dt = 0.0;
    for p in &a.recordings {
        let file = p.display().to_string();
        let rec = Recording::open(p)?;
        let (s, d) = signals(&rec, &file, Features::Smoothed(training_windows()))?;
        sigs.push(s);
        dt = d;
    }
    let mut held = Vec::new();
    for p in &a.held_out {
        let file = p.display().to_string();
        let rec = Recording::open(p)?;
        let (s, d) = signals(&rec, &file, Features::Smoothed(training_windows()))?;
        if (d - dt).abs() > 1e-9 {
            bail!(
                "{file}: recorded at {} ms, the training recordings at {} ms",
                d * 1e3,
                dt * 1e3
            );
        }
        held.push(s);
    }
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    for c in 0..N_CYLINDERS {
        let (_, models, smoothness) = table1(c);
        let max_models = ((models as f64 * a.size_factor).round() as usize).max(1);
        let name = cylinder_name(c);
        let (names, constant) = usable_inputs(&sigs, c, a.min_speed)?;
        for (input, value) in &constant {
            println!(
                "{name}: `{input}` is constant in the data ({value:.3}): left out of the model's inputs"
            );
        }
        let (train, val, d) = samples_of(&sigs, c, &names, a.min_speed)?;
        if train.len() < 1000 {
            bail!(
                "cylinder `{name}`: only {} usable samples (|v| ≥ {} m/s); collect longer",
                train.len(),
                a.min_speed
            );
        }
        let cfg = TrainConfig {
            x_inputs: names.clone(),
            z_inputs: names.clone(),
            max_models,
            smoothness,
            max_validation_deterioration: a.patience,
            units: BTreeMap::from([
                ("speed".to_string(), "m/s".to_string()),
                ("acceleration".to_string(), "m/s^2".to_string()),
                ("dp_sys".to_string(), "bar".to_string()),
                ("u".to_string(), "%".to_string()),
            ]),
            ..TrainConfig::default()
        };
        let bar = ProgressBar::new(max_models as u64);
        bar.set_style(
            ProgressStyle::with_template("{prefix:>7} [{bar:30}] {pos}/{len} LLMs  {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(name);
        let fit = |train: &Dataset, val: &Dataset, max_models: usize, done: u64| {
            let cfg = TrainConfig {
                max_models,
                ..cfg.clone()
            };
            lomonet::train(train, Some(val), &cfg, &mut |p| {
                bar.set_position(done + p.n_models as u64);
                bar.set_message(format!(
                    "train {:.4}{}",
                    p.train_loss,
                    p.validation_loss
                        .map_or(String::new(), |v| format!("  val {v:.4}"))
                ));
            })
            .with_context(|| format!("training the `{name}` model"))
        };
        let mut model = if a.direction_split.iter().any(|s| s.index() == c) {
            // One network per direction; the local-model budget is shared by sample count.
            let speed = names
                .iter()
                .position(|n| n == "speed")
                .with_context(|| format!("`{name}`: a direction split needs the speed input"))?;
            let side = |d: &Dataset, up: bool| {
                let mut out = Dataset::new(names.clone(), "u".into());
                for k in 0..d.len() {
                    if (d.row(k)[speed] > 0.0) == up {
                        out.push(d.row(k), d.y[k])?;
                    }
                }
                Ok::<_, lomonet::LmnError>(out)
            };
            let (tn, tp) = (side(&train, false)?, side(&train, true)?);
            let (vn, vp) = (side(&val, false)?, side(&val, true)?);
            let m_neg = ((max_models as f64 * tn.len() as f64 / train.len() as f64).round()
                as usize)
                .clamp(1, max_models.saturating_sub(1).max(1));
            let neg = fit(&tn, &vn, m_neg, 0)?;
            let pos = fit(&tp, &vp, max_models - m_neg, neg.n_models() as u64)?;
            Lmn::join_at(&neg, &pos, "speed", 0.0)
                .with_context(|| format!("joining the `{name}` model at speed 0"))?
        } else {
            fit(&train, &val, max_models, 0)?
        };
        bar.finish();
        model.set_metadata("cylinder", name);
        model.set_metadata("period_ms", format!("{}", (dt * 1000.0).round()));
        FeaturePipeline::for_training(c, d, a.min_speed).stamp(&mut model);
        let pred = model.predict_batch(&val);
        let rmse = excavator::metrics::rmse(&val.y, &pred);
        let r2 = excavator::metrics::r2(&val.y, &pred);
        let path = a.out_dir.join(format!("{name}.json"));
        model
            .save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        println!(
            "{name}: {} LLMs, dead time {d} ticks, {} train / {} validation samples, validation RMSE {rmse:.2} %, R² {r2:.3} → {}",
            model.n_models(),
            train.len(),
            val.len(),
            path.display()
        );
        if !held.is_empty() {
            let data = held_out_samples(&held, c, &names, d, a.min_speed)?;
            if data.is_empty() {
                bail!(
                    "cylinder `{name}`: no usable samples (|v| ≥ {} m/s) in the held-out recordings",
                    a.min_speed
                );
            }
            let pred = model.predict_batch(&data);
            println!(
                "{name}: held out: {} samples, RMSE {:.2} %, R² {:.3}",
                data.len(),
                excavator::metrics::rmse(&data.y, &pred),
                excavator::metrics::r2(&data.y, &pred)
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inverse::{signals, Features};
    use shm_types::{Command, PlantState, PlantTruth};

    /// The boom moving back and forth at Δp_sys `dp(k)`, commanded k / 10 %.
    fn recording(dp: impl Fn(usize) -> f64) -> Recording {
        let mut rec = Recording::default();
        for k in 0..400 {
            let mut st = PlantState::default();
            st.header.tick = k as u64;
            st.time_s = k as f64 * 0.01;
            st.dp_sys = dp(k);
            rec.states.push(st);
            let mut tr = PlantTruth::default();
            tr.header.tick = k as u64;
            tr.v = [0.05 * (k as f64 / 20.0).sin(), 0.0, 0.0];
            tr.a = [0.1 * (k as f64 / 20.0).cos(), 0.0, 0.0];
            tr.dp_sys = st.dp_sys;
            rec.truths.push(tr);
            let mut cmd = Command::default();
            cmd.header.tick = k as u64;
            cmd.u = k as f64 / 10.0;
            rec.commands[0].push(cmd);
        }
        rec
    }

    /// Found bringing up the Rust example plant (its pump margin is a constant 25 bar): the
    /// boom's Δp_sys input could not be partitioned and training failed; a constant input is
    /// left out, named with its value, and the others stay.
    #[test]
    fn a_constant_input_is_left_out_and_named() {
        let (sig, _) = signals(&recording(|_| 25.0), "r", Features::Truth).unwrap();
        let (varying, constant) = usable_inputs(&[sig], 0, 0.004).unwrap();
        assert_eq!(varying, ["speed", "acceleration"]);
        assert_eq!(constant, [("dp_sys".to_string(), 25.0)]);
        let (sig, _) =
            signals(&recording(|k| 20.0 + k as f64 / 50.0), "r", Features::Truth).unwrap();
        let (varying, constant) = usable_inputs(std::slice::from_ref(&sig), 0, 0.004).unwrap();
        assert_eq!(varying, ["speed", "acceleration", "dp_sys"]);
        assert!(constant.is_empty());
        // The samples carry exactly the inputs asked for.
        let (train, _, _) = samples_of(&[sig], 0, &varying[..2], 0.004).unwrap();
        assert_eq!(train.row(0).len(), 2);
    }
}
