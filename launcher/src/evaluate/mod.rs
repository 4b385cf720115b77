//! `xcav evaluate`: the paper's experiment on the simulator, in one command.
//!
//! For every machine of the evaluation file (`configs/evaluate.toml`: machine file, tolerance
//! draw, mode) and every noise seed, the base stack's leveling task runs in lockstep, over the
//! whole plan, with the shipped golden-sample models:
//!
//! 1. fixed weights and learning, feed-forward only (the paper's validation setting: speed
//!    tracking, model accuracy, convergence from the first RLS update);
//! 2. fixed weights and learning with the stack's position feedback (the height error);
//! 3. the weights adapted in the feed-forward learning run, frozen, on the held-out runs.
//!
//! Model accuracy is scored twice: on features smoothed from the sensors with each model's own
//! pipeline (what a real machine allows), and on the simulator's true features. `report.md` in
//! the output folder holds every table; the figures are PNGs beside it.

mod config;
mod figures;
mod numbers;
mod score;
mod tables;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use excavator::{Kinematics, Trajectory};
use lomonet::Lmn;
use shm_types::{cylinder_name, N_CYLINDERS};
use xcav_stack::{Clock, Stack};

pub use config::EvaluateConfig;
use score::{
    convergence, dead_band_sweep, DeadBandSweep, FirstStroke, Fit, Scored, Scoring, Traces,
};

use crate::embedded::EmbeddedStack;
use crate::report::Summary;
use crate::supervisor::{launch, load, LaunchOptions};

/// `xcav evaluate`.
#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// Evaluation file; default: the embedded `configs/evaluate.toml`.
    pub config: Option<PathBuf>,
    /// Evaluate only these machines (repeatable; default: all).
    #[arg(long = "machine")]
    pub machines: Vec<String>,
    /// Use only these noise seeds (repeatable; default: the file's).
    #[arg(long = "seed")]
    pub seeds: Vec<u64>,
    /// Where the recordings, adapted models, `report.md` and figures go.
    #[arg(long, default_value = "runs/evaluate")]
    pub out_dir: PathBuf,
    /// Skip the figures.
    #[arg(long)]
    pub no_figures: bool,
    /// Evaluate nothing: print the `report.md` of this `report.json` (docs/results.md is the
    /// rendering of docs/reports/evaluate.json).
    #[arg(long, value_name = "REPORT_JSON", conflicts_with_all = ["config", "machines", "seeds", "no_figures"])]
    pub render: Option<PathBuf>,
}

/// One run's measurements.
pub struct RunResult {
    /// Run summary (speed tracking, height error).
    pub summary: Summary,
    /// Tracking-phase traces.
    pub traces: Traces,
    /// Convergence per cylinder [s from the first update] (learning runs).
    pub convergence: [Option<f64>; N_CYLINDERS],
    /// The first tracking stroke alone.
    pub first_stroke: FirstStroke,
}

/// Everything measured on one machine with one seed.
pub struct Evaluation {
    /// Machine name.
    pub machine: String,
    /// The machine (file, tolerance draw, mode), for the plant's true inverse.
    pub spec: config::MachineSpec,
    /// Noise seed.
    pub seed: u64,
    /// Feed-forward only, golden weights.
    pub fixed: RunResult,
    /// Feed-forward only, learning.
    pub learning: RunResult,
    /// Feedback, golden weights.
    pub fixed_fb: RunResult,
    /// Feedback, learning.
    pub learning_fb: RunResult,
    /// Model accuracy: each set of weights on each run's data.
    pub accuracy: ByScoring<Accuracy>,
    /// Held-out runs (frozen adapted weights), in the file's order.
    pub held_out: Vec<RunResult>,
    /// The models (golden, adapted) for the figures.
    pub models: [[Lmn; N_CYLINDERS]; 2],
    /// The feed-forward learning run's recording, for the boom-inverse figure.
    pub learning_run: Scored,
    /// Bad-data runs, in the file's order.
    pub bad_data: Vec<BadDataResult>,
    /// Wrong-sign and falling commands of each adapted inverse through the dead band
    /// ([`score::dead_band_sweep`]).
    pub dead_band: [DeadBandSweep; N_CYLINDERS],
}

/// One bad-data scenario: the learning run with the fault and the clean scoring run.
pub struct BadDataResult {
    /// The learning run with the fault (feed-forward).
    pub learning: RunResult,
    /// The published weights, frozen, on the clean run.
    pub clean: RunResult,
    /// Model accuracy of the golden, the cleanly adapted and the published weights on the
    /// clean run.
    pub accuracy: ByScoring<BadDataFits>,
}

/// One set of weights scored on one run: a fit per cylinder.
pub type Fits = [Fit; N_CYLINDERS];

/// A measurement made on smoothed features (what a real machine allows) and on the
/// simulator's true features.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ByScoring<T> {
    /// On features smoothed from the sensors with each model's own pipeline.
    pub smoothed: T,
    /// On the simulator's true features.
    pub truth: T,
}

impl<T> ByScoring<T> {
    /// Measures with each scoring.
    fn measure(mut f: impl FnMut(Scoring) -> Result<T>) -> Result<Self> {
        Ok(Self {
            smoothed: f(Scoring::Smoothed)?,
            truth: f(Scoring::Truth)?,
        })
    }
}

/// The models scored on one machine and seed's runs.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Accuracy {
    /// The golden weights on the fixed run.
    pub golden_fixed: Fits,
    /// The adapted weights on their own learning run (in-sample).
    pub adapted_in_sample: Fits,
    /// The golden and the frozen adapted weights on each held-out run, in the file's order.
    pub held_out: Vec<HeldOutFits>,
}

/// The golden and the frozen adapted weights on one held-out run.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct HeldOutFits {
    /// The golden weights.
    pub golden: Fits,
    /// The adapted weights, frozen.
    pub adapted: Fits,
}

impl Accuracy {
    /// The fits in the accuracy tables' row order (`tables::accuracy_rows`): golden on the
    /// fixed run, adapted in-sample, then golden and adapted on each held-out run.
    pub fn rows(&self) -> Vec<&Fits> {
        let mut rows = vec![&self.golden_fixed, &self.adapted_in_sample];
        for h in &self.held_out {
            rows.extend([&h.golden, &h.adapted]);
        }
        rows
    }
}

/// The weights scored on a bad-data scenario's clean run.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct BadDataFits {
    /// The golden weights.
    pub golden: Fits,
    /// The weights adapted on clean data (the learning run).
    pub clean: Fits,
    /// The weights the learner published after the fault.
    pub published: Fits,
}

/// Which weights of a bad-data scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadDataWeights {
    /// The golden weights.
    Golden,
    /// Adapted on clean data.
    Clean,
    /// Published after the fault.
    Published,
}

impl BadDataWeights {
    /// Each, in the tables' order.
    pub const ALL: [Self; 3] = [Self::Golden, Self::Clean, Self::Published];

    /// The name in the tables and the JSON report.
    pub fn label(self) -> &'static str {
        match self {
            Self::Golden => "golden sample",
            Self::Clean => "adapted on clean data",
            Self::Published => "published after the fault",
        }
    }
}

impl BadDataFits {
    /// The fits of weights `w`.
    pub fn get(&self, w: BadDataWeights) -> &Fits {
        match w {
            BadDataWeights::Golden => &self.golden,
            BadDataWeights::Clean => &self.clean,
            BadDataWeights::Published => &self.published,
        }
    }
}

/// Runs the evaluation and prints the tables.
pub fn run(a: EvaluateArgs) -> Result<ExitCode> {
    if let Some(path) = &a.render {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let numbers: numbers::Report = serde_json::from_slice(&bytes)
            .with_context(|| format!("{}: not an `xcav evaluate` report.json", path.display()))?;
        print!("{}", tables::report(&numbers)?);
        return Ok(ExitCode::SUCCESS);
    }
    let (cfg, cfg_name) = EvaluateConfig::load(a.config.as_deref())?;
    let machines = cfg.machines(&a.machines)?;
    let seeds = if a.seeds.is_empty() {
        cfg.seeds.clone()
    } else {
        a.seeds.clone()
    };
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    // Absolute: the adapted model files are named in stack files that live elsewhere.
    let out_dir = std::path::absolute(&a.out_dir)
        .with_context(|| format!("resolving {}", a.out_dir.display()))?;
    let started = std::time::Instant::now();
    let mut evals = Vec::new();
    for m in &machines {
        for &seed in &seeds {
            evals.push(evaluate_one(&cfg, m, seed, &out_dir)?);
        }
    }
    let numbers = numbers::Report::of(&cfg, &cfg_name, &machines, &seeds, &evals)?;
    let report = tables::report(&numbers)?;
    println!("{report}");
    let path = out_dir.join("report.md");
    let write = |path: &std::path::Path, bytes: &[u8]| {
        atomic_write::write_atomically(path, bytes)
            .with_context(|| format!("writing {}", path.display()))
    };
    write(&path, report.as_bytes())?;
    let json = serde_json::to_string_pretty(&numbers).context("encoding report.json")?;
    write(&out_dir.join("report.json"), format!("{json}\n").as_bytes())?;
    if !a.no_figures {
        for f in figures::draw(&evals, &out_dir)? {
            eprintln!("xcav evaluate: wrote {}", f.display());
        }
    }
    eprintln!(
        "xcav evaluate: {} runs in {:.0} s; tables in {}",
        evals.len() * (4 + cfg.held_out.len() + 2 * cfg.bad_data.len()),
        started.elapsed().as_secs_f64(),
        path.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// How a scenario differs from the base stack.
struct Scenario<'a> {
    name: String,
    learning: bool,
    feedback: bool,
    seed: u64,
    task: Option<&'a excavator::TaskConfig>,
    models: Option<[PathBuf; N_CYLINDERS]>,
    /// Loads on the plant instead of the base stack's.
    loads: Option<Vec<excavator::LoadSegment>>,
}

fn evaluate_one(
    cfg: &EvaluateConfig,
    m: &config::MachineSpec,
    seed: u64,
    out: &Path,
) -> Result<Evaluation> {
    let dir = out.join(format!("{}-seed{seed}", m.name));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let base = |name: &str, learning, feedback| Scenario {
        name: name.to_string(),
        learning,
        feedback,
        seed,
        task: None,
        models: None,
        loads: None,
    };
    let (fixed_sc, fixed) = run_scenario(cfg, m, &dir, base("fixed", false, false))?;
    let (learn_sc, learning) = run_scenario(cfg, m, &dir, base("learning", true, false))?;
    let (_, fixed_fb) = run_scenario(cfg, m, &dir, base("fixed-feedback", false, true))?;
    let (_, learning_fb) = run_scenario(cfg, m, &dir, base("learning-feedback", true, true))?;

    let golden = golden_models(cfg)?;
    let adapted = learn_sc.adapted(&golden)?;
    // The adapted weights, frozen: model files the held-out runs' controllers load.
    let adapted_files = save_models(&adapted, &dir.join("adapted"))?;

    let mut held_out = Vec::new();
    let mut held_scored = Vec::new();
    for (i, h) in cfg.held_out.iter().enumerate() {
        let sc = Scenario {
            name: format!("held-out-{i}"),
            learning: false,
            feedback: false,
            seed: seed + h.seed_offset,
            task: h.task.as_ref(),
            models: Some(adapted_files.clone()),
            loads: None,
        };
        let (scored, res) = run_scenario(cfg, m, &dir, sc)?;
        held_out.push(res);
        held_scored.push(scored);
    }
    let accuracy = ByScoring::measure(|scoring| {
        Ok(Accuracy {
            golden_fixed: fixed_sc.fits(&golden, scoring)?,
            adapted_in_sample: learn_sc.fits(&adapted, scoring)?,
            held_out: held_scored
                .iter()
                .map(|sc| {
                    Ok(HeldOutFits {
                        golden: sc.fits(&golden, scoring)?,
                        adapted: sc.fits(&adapted, scoring)?,
                    })
                })
                .collect::<Result<_>>()?,
        })
    })?;
    let mut bad_data = Vec::new();
    for (i, b) in cfg.bad_data.iter().enumerate() {
        let faulty = Scenario {
            name: format!("bad-data-{i}"),
            learning: true,
            feedback: false,
            seed,
            task: b.task.as_ref(),
            models: None,
            loads: Some(b.load.clone()),
        };
        let (bad_sc, learning) = run_scenario(cfg, m, &dir, faulty)?;
        let published = bad_sc.adapted(&golden)?;
        let files = save_models(&published, &dir.join(format!("bad-data-{i}-published")))?;
        let clean = Scenario {
            name: format!("bad-data-{i}-clean"),
            learning: false,
            feedback: false,
            seed: seed + b.score_seed_offset,
            task: None,
            models: Some(files),
            loads: Some(b.lasting_loads()),
        };
        let (clean_sc, clean) = run_scenario(cfg, m, &dir, clean)?;
        let accuracy = ByScoring::measure(|scoring| {
            Ok(BadDataFits {
                golden: clean_sc.fits(&golden, scoring)?,
                clean: clean_sc.fits(&adapted, scoring)?,
                published: clean_sc.fits(&published, scoring)?,
            })
        })?;
        bad_data.push(BadDataResult {
            learning,
            clean,
            accuracy,
        });
    }
    let mut dead_band = [DeadBandSweep::default(); N_CYLINDERS];
    for (c, slot) in dead_band.iter_mut().enumerate() {
        *slot = dead_band_sweep(&adapted[c])
            .with_context(|| format!("the adapted {} model", cylinder_name(c)))?;
    }
    Ok(Evaluation {
        dead_band,
        machine: m.name.clone(),
        spec: m.clone(),
        seed,
        fixed,
        learning,
        fixed_fb,
        learning_fb,
        accuracy,
        held_out,
        models: [golden, adapted],
        learning_run: learn_sc,
        bad_data,
    })
}

/// Writes frozen weights as model files in `dir` for the controllers of a later run.
fn save_models(models: &[Lmn; N_CYLINDERS], dir: &Path) -> Result<[PathBuf; N_CYLINDERS]> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let files: [PathBuf; N_CYLINDERS] =
        std::array::from_fn(|c| dir.join(format!("{}.json", cylinder_name(c))));
    for (model, path) in models.iter().zip(&files) {
        model
            .save(path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(files)
}

/// The base stack's models.
fn golden_models(cfg: &EvaluateConfig) -> Result<[Lmn; N_CYLINDERS]> {
    let stack = Stack::load(&cfg.stack)?;
    let section = stack
        .controller
        .as_ref()
        .with_context(|| format!("{}: no [controller] section", cfg.stack.display()))?;
    let mut out = Vec::new();
    for c in 0..N_CYLINDERS {
        let p = section
            .models
            .get(c)
            .with_context(|| format!("{}: no {} model", cfg.stack.display(), cylinder_name(c)))?;
        out.push(Lmn::load(p).with_context(|| format!("loading {}", p.display()))?);
    }
    out.try_into()
        .map_err(|_| anyhow::anyhow!("three models expected"))
}

fn run_scenario(
    cfg: &EvaluateConfig,
    m: &config::MachineSpec,
    dir: &Path,
    sc: Scenario<'_>,
) -> Result<(Scored, RunResult)> {
    let record = dir.join(format!("{}.mcap", sc.name));
    let opts = LaunchOptions {
        seed: Some(sc.seed),
        record: Some(record.clone()),
        // The output folder holds the latest evaluation, not every earlier one.
        replace: true,
        quiet: true,
        ..LaunchOptions::default()
    };
    let source = cfg.stack.display().to_string();
    let (mut stack, _) = load(Some(&cfg.stack), EmbeddedStack::Leveling, &opts)?;
    stack.run.clock = Clock::Lockstep;
    stack.plant.kind = xcav_stack::PlantKind::Simulator;
    stack.plant.machine = m.file.clone();
    stack.plant.simulator = Some(xcav_stack::SimulatorSection {
        parameters: m.simulator.clone(),
        tolerance_seed: m.tolerance_seed,
        mode: m.mode,
        clock_rate: 1.0,
        sampling_jitter_us: 0.0,
    });
    stack.learner.enabled = sc.learning;
    // Every scenario starts from the given weights, not from a calibration.
    stack.learner.resume = false;
    stack.learner.checkpoint_dir = None;
    let planner = stack
        .planner
        .as_mut()
        .with_context(|| format!("{source}: no [planner] section"))?;
    if let Some(t) = sc.task {
        planner.task = t.clone();
    }
    if let Some(loads) = sc.loads {
        stack.plant.loads = loads;
    }
    let task = planner.task.clone();
    let Some(ctrl) = stack.controller.as_mut() else {
        bail!("{source}: no [controller] section");
    };
    ctrl.feedback_gain = [if sc.feedback { cfg.feedback_gain } else { 0.0 }; N_CYLINDERS];
    if let Some(models) = &sc.models {
        for (c, p) in models.iter().enumerate() {
            if let Some(slot) = ctrl.models.get_mut(c) {
                *slot = p.clone();
            }
        }
    }
    stack.run.duration_s = plan_duration(&stack, &task)? + 1.0;
    eprintln!(
        "xcav evaluate: {} seed {} {} ({:.0} s) …",
        m.name, sc.seed, sc.name, stack.run.duration_s
    );
    if launch(stack, &source, &opts)? != ExitCode::SUCCESS {
        bail!("scenario {} of machine {} failed", sc.name, m.name);
    }
    // Opened once: the summary, the traces and the model scores all read this one copy.
    let scored = Scored::open(&record)?;
    let summary = Summary::of_recording(scored.recording(), scored.file());
    let traces = scored.traces();
    let conv = if sc.learning {
        convergence(&scored, &traces)
    } else {
        [None; N_CYLINDERS]
    };
    Ok((
        scored,
        RunResult {
            first_stroke: FirstStroke::of(&traces),
            summary,
            traces,
            convergence: conv,
        },
    ))
}

/// Length of the whole plan from the plant's initial pose [s].
fn plan_duration(stack: &Stack, task: &excavator::TaskConfig) -> Result<f64> {
    let machine = stack.machine()?;
    let kin = Kinematics::new(&machine);
    let start = stack.plant.initial.unwrap_or_else(|| kin.mid_strokes());
    Ok(Trajectory::plan(task, &kin, start)
        .context("planning the evaluation task")?
        .duration())
}
