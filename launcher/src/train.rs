//! `xcav train`: recordings → the three golden-sample cylinder models (paper Table 1).
//!
//! Inverse-model samples are built offline with the zero-phase filters of `excavator` (no lag):
//! features (speed, acceleration, Δp_sys) at tick k, target the command of tick k − d, where the
//! dead time d is found per cylinder by maximising the correlation between command and speed.
//! d is stored in the model (`metadata.delay_ticks`) so the online learner aligns the same way.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use excavator::estimation::{zero_phase_derivatives, zero_phase_lowpass};
use indicatif::{ProgressBar, ProgressStyle};
use lomonet::{Dataset, TrainConfig};
use shm_types::{cylinder_name, N_CYLINDERS};
use xcav_recorder::Recording;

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
}

/// Paper Table 1: inputs, number of local models and smoothness per cylinder.
pub fn table1(cylinder: usize) -> (Vec<&'static str>, usize, f64) {
    match cylinder {
        0 => (vec!["speed", "acceleration", "dp_sys"], 110, 1.5),
        1 => (vec!["speed", "acceleration"], 90, 1.2),
        _ => (vec!["speed", "dp_sys"], 51, 1.2),
    }
}

/// Per-recording signals on a common tick grid.
struct Signals {
    v: [Vec<f64>; N_CYLINDERS],
    a: [Vec<f64>; N_CYLINDERS],
    dp: Vec<f64>,
    u: [Vec<Option<f64>>; N_CYLINDERS],
}

fn signals(rec: &Recording, file: &str) -> Result<(Signals, f64)> {
    let n = rec.states.len();
    if n < 200 {
        bail!("{file}: only {n} plant states; a training run needs at least 200");
    }
    if rec
        .states
        .windows(2)
        .any(|w| w[1].header.tick != w[0].header.tick + 1)
    {
        bail!("{file}: topic `xcav/plant/state` has gaps; record in lockstep mode for training");
    }
    let dt = (rec.states[n - 1].time_s - rec.states[0].time_s) / (n - 1) as f64;
    if !(dt.is_finite() && dt > 0.0) {
        bail!("{file}: topic `xcav/plant/state`: field `time_s` does not increase");
    }
    let tick0 = rec.states[0].header.tick;
    let mut v: [Vec<f64>; N_CYLINDERS] = Default::default();
    let mut a: [Vec<f64>; N_CYLINDERS] = Default::default();
    let mut u: [Vec<Option<f64>>; N_CYLINDERS] = Default::default();
    for c in 0..N_CYLINDERS {
        let s: Vec<f64> = rec.states.iter().map(|st| st.s[c]).collect();
        let (vc, ac) = zero_phase_derivatives(&s, dt, 4.0);
        v[c] = vc;
        a[c] = ac;
        u[c] = vec![None; n];
        for cmd in &rec.commands[c] {
            if let Some(i) = cmd
                .header
                .tick
                .checked_sub(tick0)
                .map(|i| i as usize)
                .filter(|i| *i < n)
            {
                u[c][i] = Some(cmd.u);
            }
        }
    }
    let dp_raw: Vec<f64> = rec.states.iter().map(|st| st.dp_sys).collect();
    let dp = zero_phase_lowpass(&dp_raw, dt, 4.0);
    Ok((Signals { v, a, dp, u }, dt))
}

/// Dead time in ticks: the shift that best correlates command and speed.
fn delay_ticks(sig: &[Signals], c: usize, min_speed: f64) -> usize {
    let mut best = (0, f64::MIN);
    for d in 0..=30 {
        let (mut suv, mut suu, mut svv) = (0.0, 0.0, 0.0);
        for s in sig {
            for k in d..s.dp.len() {
                let v = s.v[c][k];
                if let Some(u) = s.u[c][k - d].filter(|_| v.abs() >= min_speed) {
                    suv += u * v;
                    suu += u * u;
                    svv += v * v;
                }
            }
        }
        let r = suv / (suu * svv).sqrt().max(1e-300);
        if r > best.1 {
            best = (d, r);
        }
    }
    best.0
}

/// Trains and writes the three models.
pub fn run(a: TrainArgs) -> Result<()> {
    let mut sigs = Vec::new();
    let mut dt = 0.0;
    for p in &a.recordings {
        let file = p.display().to_string();
        let rec = Recording::open(p)?;
        let (s, d) = signals(&rec, &file)?;
        sigs.push(s);
        dt = d;
    }
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    for c in 0..N_CYLINDERS {
        let (inputs, models, smoothness) = table1(c);
        let max_models = ((models as f64 * a.size_factor).round() as usize).max(1);
        let d = delay_ticks(&sigs, c, a.min_speed);
        let names: Vec<String> = inputs.iter().map(|s| s.to_string()).collect();
        let mut train = Dataset::new(names.clone(), "u".into());
        let mut val = Dataset::new(names.clone(), "u".into());
        let mut x = [0.0; 3];
        for s in &sigs {
            for k in d..s.dp.len() {
                let Some(u) = s.u[c][k - d] else { continue };
                if s.v[c][k].abs() < a.min_speed {
                    continue;
                }
                for (xi, name) in x.iter_mut().zip(&inputs) {
                    *xi = match *name {
                        "speed" => s.v[c][k],
                        "acceleration" => s.a[c][k],
                        _ => s.dp[k],
                    };
                }
                // Every 7th block of 5 s goes to validation: held-out data from every segment.
                let target = if (k / 500) % 7 == 6 {
                    &mut val
                } else {
                    &mut train
                };
                target.push(&x[..inputs.len()], u)?;
            }
        }
        let name = cylinder_name(c);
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
        let mut model = lomonet::train(&train, Some(&val), &cfg, &mut |p| {
            bar.set_position(p.n_models as u64);
            bar.set_message(format!(
                "train {:.4}{}",
                p.train_loss,
                p.validation_loss
                    .map_or(String::new(), |v| format!("  val {v:.4}"))
            ));
        })
        .with_context(|| format!("training the `{name}` model"))?;
        bar.finish();
        model.set_metadata("cylinder", name);
        model.set_metadata("delay_ticks", d.to_string());
        model.set_metadata("period_ms", format!("{}", (dt * 1000.0).round()));
        model.set_metadata("min_speed", format!("{}", a.min_speed));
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
    }
    Ok(())
}
