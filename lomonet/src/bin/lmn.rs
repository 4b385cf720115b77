//! `lmn`: train a local model network from CSV and predict with it.
//!
//! ```text
//! lmn fit --csv train.csv --x speed,accel --z speed,accel --y u --max-models 90 --smoothness 1.2 --out model.json
//! lmn predict --model model.json --csv test.csv > pred.csv
//! ```

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use lomonet::{train, Dataset, Lmn, LocalLoss, TrainConfig};
use std::io::Write;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "lmn",
    version,
    about = "LoLiMoT local model networks: fit and predict from CSV"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum Loss {
    Se,
    Rse,
    Drse,
}

#[derive(Subcommand)]
enum Cmd {
    /// Train a network and write it as JSON.
    Fit {
        /// Training CSV with a header line.
        #[arg(long)]
        csv: PathBuf,
        /// Local-model (x) input columns, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        x: Vec<String>,
        /// Validity (z) input columns, comma-separated (default: same as --x).
        #[arg(long, value_delimiter = ',')]
        z: Vec<String>,
        /// Output column.
        #[arg(long)]
        y: String,
        /// Maximum number of local models.
        #[arg(long, default_value_t = 30)]
        max_models: usize,
        /// LMN-Tool smoothness (k_sigma = smoothness / 2.5).
        #[arg(long, default_value_t = 1.0)]
        smoothness: f64,
        /// Give k_sigma directly instead of smoothness.
        #[arg(long)]
        sigma_factor: Option<f64>,
        /// Local loss used to pick the worst leaf.
        #[arg(long, value_enum, default_value = "rse")]
        local_loss: Loss,
        /// Ridge on the local slopes (scaled units, per effective sample).
        #[arg(long, default_value_t = 1e-8)]
        ridge: f64,
        /// Stop when the training NRMSE reaches this.
        #[arg(long, default_value_t = 0.0)]
        min_error: f64,
        /// Optional validation CSV (enables validation stopping, returns the best network).
        #[arg(long)]
        validation: Option<PathBuf>,
        /// Metadata entries `key=value` to store in the model (repeatable).
        #[arg(long = "meta")]
        meta: Vec<String>,
        /// Output model file (written atomically).
        #[arg(long)]
        out: PathBuf,
        /// Do not print progress to stderr.
        #[arg(long)]
        quiet: bool,
    },
    /// Predict with a model; CSV with header `prediction` on stdout.
    Predict {
        /// Model JSON file.
        #[arg(long)]
        model: PathBuf,
        /// Input CSV with the model's input columns (by name).
        #[arg(long)]
        csv: PathBuf,
    },
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` gives the cause chain on one line, never a backtrace.
            eprintln!("lmn: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Fit {
            csv,
            x,
            z,
            y,
            max_models,
            smoothness,
            sigma_factor,
            local_loss,
            ridge,
            min_error,
            validation,
            meta,
            out,
            quiet,
        } => {
            let z = if z.is_empty() { x.clone() } else { z };
            let mut cols: Vec<&str> = Vec::new();
            for c in x.iter().chain(&z) {
                if !cols.contains(&c.as_str()) {
                    cols.push(c);
                }
            }
            let data = Dataset::from_csv_path(&csv, &cols, Some(&y))?;
            let val = validation
                .as_ref()
                .map(|p| Dataset::from_csv_path(p, &cols, Some(&y)))
                .transpose()?;
            let cfg = TrainConfig {
                x_inputs: x,
                z_inputs: z,
                max_models,
                smoothness,
                sigma_factor,
                local_loss: match local_loss {
                    Loss::Se => LocalLoss::Se,
                    Loss::Rse => LocalLoss::Rse,
                    Loss::Drse => LocalLoss::Drse,
                },
                ridge,
                min_error,
                ..Default::default()
            };
            // A bar on a terminal; nothing extra when stderr is redirected or with --quiet.
            let bar = if quiet {
                ProgressBar::hidden()
            } else {
                ProgressBar::new(max_models as u64)
            };
            bar.set_style(
                ProgressStyle::with_template("{bar:40} {pos:>3}/{len} LLMs  {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let trained = train(&data, val.as_ref(), &cfg, &mut |p| {
                bar.set_position(p.n_models as u64);
                let v = p
                    .validation_loss
                    .map(|v| format!(", validation NRMSE {v:.5}"))
                    .unwrap_or_default();
                bar.set_message(format!("training NRMSE {:.5}{v}", p.train_loss));
            });
            bar.finish_and_clear();
            let mut model = trained.with_context(|| format!("training on {}", csv.display()))?;
            for kv in meta {
                let Some((k, v)) = kv.split_once('=') else {
                    bail!("--meta `{kv}`: expected key=value");
                };
                model.set_metadata(k, v);
            }
            model.save(&out)?;
            let s = model.train_summary();
            eprintln!(
                "wrote {} ({} local models; training RMSE {:.6}, R² {:.6}; {})",
                out.display(),
                model.n_models(),
                s.train_rmse,
                s.train_r2,
                s.stop_reason
            );
        }
        Cmd::Predict { model, csv } => {
            let m = Lmn::load(&model)?;
            let header = std::fs::read_to_string(&csv)
                .with_context(|| format!("reading {}", csv.display()))?;
            let has_y = header
                .lines()
                .find(|l| !l.trim().is_empty())
                .map(|h| {
                    h.split(',')
                        .any(|c| c.trim().trim_matches('"') == m.output_name())
                })
                .unwrap_or(false);
            let cols: Vec<&str> = m.feature_names().iter().map(|s| s.as_str()).collect();
            let data = Dataset::from_csv_path(&csv, &cols, has_y.then_some(m.output_name()))?;
            let pred = m.predict_batch(&data);
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            writeln!(out, "prediction")?;
            for p in &pred {
                writeln!(out, "{p}")?;
            }
            out.flush()?;
            if has_y {
                eprintln!(
                    "RMSE {:.6}  R² {:.6}  (n = {})",
                    lomonet::metrics::rmse(&data.y, &pred),
                    lomonet::metrics::r2(&data.y, &pred),
                    pred.len()
                );
            }
        }
    }
    Ok(())
}
