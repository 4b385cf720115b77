//! `xcav evaluate`: the paper's experiment on the simulator, in one command.
//!
//! Runs the leveling stack in lockstep four times — golden-sample (normal) and similar machine
//! (power mode), each without and with online learning — with the same seed and the shipped
//! models, and prints per-cylinder speed tracking (paper Tables 2 and 3: RMSE in % of max|v_R|,
//! R²) and the leveling height error. By default the position feedback is off, as in the
//! paper's validation ("the feedback part … is deactivated"), so the feed-forward is compared.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Result};
use excavator::Mode;
use shm_types::{cylinder_name, N_CYLINDERS};
use xcav_stack::{Clock, DEFAULT_STACK};

use crate::inverse::{for_each_sample, signals};
use crate::report::Summary;
use crate::supervisor::{launch, load, LaunchOptions};

/// `xcav evaluate`.
#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// Stack file; default: the embedded leveling stack.
    pub stack: Option<PathBuf>,
    /// Run length of each scenario [s].
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Position feedback gain [% per m] for all cylinders (0: feed-forward only, as the paper).
    #[arg(long, default_value_t = 0.0)]
    pub feedback_gain: f64,
    /// Seed of every scenario.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Where the four recordings go.
    #[arg(long, default_value = "runs/evaluate")]
    pub out_dir: PathBuf,
}

/// Runs the four scenarios and prints the table.
pub fn run(a: EvaluateArgs) -> Result<ExitCode> {
    std::fs::create_dir_all(&a.out_dir)?;
    let mut rows = Vec::new();
    for (mode, learning) in [
        (Mode::Normal, false),
        (Mode::Power, false),
        (Mode::Normal, true),
        (Mode::Power, true),
    ] {
        let name = format!(
            "{}-{}",
            mode.as_str(),
            if learning { "learning" } else { "fixed" }
        );
        let record = a.out_dir.join(format!("{name}.mcap"));
        let opts = LaunchOptions {
            duration: Some(a.duration),
            seed: Some(a.seed),
            record: Some(record.clone()),
            quiet: true,
            ..LaunchOptions::default()
        };
        let (mut stack, source) = load(
            a.stack.as_deref(),
            DEFAULT_STACK,
            "embedded leveling stack",
            &opts,
        )?;
        stack.run.clock = Clock::Lockstep;
        stack.plant.mode = mode;
        stack.learner.enabled = learning;
        // Every scenario starts from the golden-sample weights, not from a calibration.
        stack.learner.resume = false;
        stack.learner.checkpoint_dir = None;
        if let Some(c) = stack.controller.as_mut() {
            c.feedback_gain = [a.feedback_gain; N_CYLINDERS];
        }
        eprintln!("xcav evaluate: {name} …");
        if launch(stack.clone(), &source, &opts)? != ExitCode::SUCCESS {
            bail!("scenario {name} failed");
        }
        let accuracy = model_accuracy(&stack, &record, learning)?;
        rows.push((mode, learning, Summary::of(Path::new(&record))?, accuracy));
    }
    println!(
        "\nLeveling, {} s per scenario, seed {}, feedback gain {} %/m (speed tracking: RMSE % of max|v_R| / R²)\n",
        a.duration, a.seed, a.feedback_gain
    );
    let mut header = String::from("| mode | online learning |");
    for c in 0..N_CYLINDERS {
        header.push_str(&format!(" {} |", cylinder_name(c)));
    }
    header.push_str(" height RMSE | max |e| | within ±3 cm |");
    println!("{header}");
    println!("|{}", " --- |".repeat(N_CYLINDERS + 5));
    for (mode, learning, s, _) in &rows {
        let mut line = format!(
            "| {} | {} |",
            mode.as_str(),
            if *learning { "on" } else { "off" }
        );
        for cs in &s.cylinders {
            match cs.speed {
                Some((rmse, r2)) => line.push_str(&format!(" {rmse:.2} % / {r2:.3} |")),
                None => line.push_str(" – |"),
            }
        }
        match &s.height {
            Some(h) => line.push_str(&format!(
                " {:.2} cm | {:.2} cm | {:.1} % |",
                h.rmse_cm,
                h.max_abs_cm,
                100.0 * h.within_3cm
            )),
            None => line.push_str(" – | – | – |"),
        }
        println!("{line}");
    }
    println!(
        "\nModel accuracy (paper Tables 2/3): the inverse model predicts the recorded command u from the\n\
         measured speed, acceleration and Δp_sys (zero-phase estimates, tracking phase, |v| ≥ 4 mm/s);\n\
         RMSE in % of full deflection / R². Fixed runs: the golden-sample model; learning runs: the\n\
         weights the learner had at the end of the run.\n"
    );
    let mut header = String::from("| mode | weights |");
    for c in 0..N_CYLINDERS {
        header.push_str(&format!(" {} |", cylinder_name(c)));
    }
    println!("{header}");
    println!("|{}", " --- |".repeat(N_CYLINDERS + 2));
    for (mode, learning, _, acc) in &rows {
        let mut line = format!(
            "| {} | {} |",
            mode.as_str(),
            if *learning {
                "adapted"
            } else {
                "golden sample"
            }
        );
        for a in acc {
            match a {
                Some((rmse, r2)) => line.push_str(&format!(" {rmse:.2} % / {r2:.3} |")),
                None => line.push_str(" – |"),
            }
        }
        println!("{line}");
    }
    Ok(ExitCode::SUCCESS)
}

/// RMSE [%] and R² of each cylinder's model predicting the recorded commands of a run.
fn model_accuracy(
    stack: &xcav_stack::Stack,
    record: &Path,
    adapted: bool,
) -> Result<[Option<(f64, f64)>; N_CYLINDERS]> {
    let rec = xcav_recorder::Recording::open(record)?;
    let (sig, _) = signals(&rec, &record.display().to_string())?;
    let tracking: std::collections::BTreeSet<usize> = rec
        .setpoints
        .iter()
        .filter(|sp| sp.phase == shm_types::PHASE_TRACKING)
        .filter_map(|sp| sp.header.tick.checked_sub(rec.states[0].header.tick))
        .map(|k| k as usize)
        .collect();
    let mut out = [None; N_CYLINDERS];
    let Some(section) = &stack.controller else {
        return Ok(out);
    };
    for (c, slot) in out.iter_mut().enumerate() {
        let Some(path) = section.models.get(c) else {
            continue;
        };
        let mut model = lomonet::Lmn::load(path)?;
        if adapted {
            if let Some(w) = rec.weights[c]
                .last()
                .filter(|w| w.fingerprint == model.fingerprint())
            {
                model.set_weights(w.used())?;
            }
        }
        let delay: usize = model
            .metadata()
            .get("delay_ticks")
            .and_then(|d| d.parse().ok())
            .unwrap_or(0);
        let min_speed: f64 = model
            .metadata()
            .get("min_speed")
            .and_then(|d| d.parse().ok())
            .unwrap_or(0.004);
        let names = model.feature_names().to_vec();
        let mut data = lomonet::Dataset::new(names.clone(), model.output_name().to_string());
        for_each_sample(&sig, c, &names, delay, min_speed, |k, x, u| {
            if tracking.contains(&k) {
                data.push(x, u)?;
            }
            Ok::<(), lomonet::LmnError>(())
        })?;
        if data.len() < 10 {
            continue;
        }
        let pred = model.predict_batch(&data);
        *slot = Some((
            excavator::metrics::rmse(&data.y, &pred),
            excavator::metrics::r2(&data.y, &pred),
        ));
    }
    Ok(out)
}
