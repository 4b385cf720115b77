//! Starting, supervising and stopping a stack: the launch sequence (this file), the child
//! processes ([`process`]: spawn, reap, stop), readiness and supervision ([`supervise`]) and the
//! summary's process table ([`table`]).

mod process;
mod supervise;
mod table;

use process::{spawn, stop_all, Running};
use supervise::{supervise, Outcome};
use table::ProcessTable;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use shm_types::{RunControl, Status, RUN_CONTROL, STATUS};
use xcav_runtime::{Domain, Runtime, ServiceQos};
use xcav_stack::{Clock, ProcessSpec, Stack};

use crate::embedded::EmbeddedStack;
use crate::process_tree;

/// `xcav run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Stack file; default: the embedded leveling stack (it writes to `./runs/`).
    pub stack: Option<PathBuf>,
    #[command(flatten)]
    pub common: LaunchOptions,
}

/// `xcav collect`.
#[derive(Debug, clap::Args)]
pub struct CollectArgs {
    /// Stack file; default: the embedded golden-sample collection stack.
    pub stack: Option<PathBuf>,
    #[command(flatten)]
    pub common: LaunchOptions,
}

/// Options shared by `run` and `collect`.
#[derive(Debug, Default, clap::Args)]
pub struct LaunchOptions {
    /// iceoryx2 domain (default: one of its own per launcher).
    #[arg(long)]
    pub domain: Option<String>,
    /// Record to this MCAP file instead of the stack's `[record] path`.
    #[arg(long, alias = "out")]
    pub record: Option<PathBuf>,
    /// Replace a finished recording at the recording path (default: it is kept as
    /// `<stem>.<n>.<ext>`, the next free number).
    #[arg(long)]
    pub replace: bool,
    /// Run length [s], overriding `run.duration_s`.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Clock mode, overriding `run.clock`.
    #[arg(long, value_enum)]
    pub clock: Option<ClockArg>,
    /// Seed, overriding `run.seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Control period [ms], overriding `run.period_ms`.
    #[arg(long)]
    pub period_ms: Option<f64>,
    /// Wait strategy for every process, overriding each `[[process]]`'s `wait` (with the
    /// strategy's default parameters).
    #[arg(long, value_enum)]
    pub wait: Option<WaitArg>,
    /// Ask for no realtime settings (drops every `[[process]]`'s `realtime`).
    #[arg(long)]
    pub no_realtime: bool,
    /// No summary at the end: the global `-q` (set by `main`).
    #[arg(skip)]
    pub quiet: bool,
    /// Serve the stack's topics live to Foxglove over WebSocket (a process of its own, off the
    /// control path): `--foxglove` at 127.0.0.1:8765, `--foxglove=HOST:PORT` elsewhere (the
    /// address needs the `=`, so `--foxglove STACK` still reads STACK as the stack).
    #[arg(
        long,
        value_name = "HOST:PORT",
        num_args = 0..=1,
        require_equals = true,
        default_missing_value = "127.0.0.1:8765"
    )]
    pub foxglove: Option<String>,
}

/// `--clock`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    /// Absolute CLOCK_MONOTONIC deadlines.
    Realtime,
    /// Tick k+1 once every participant acknowledged tick k.
    Lockstep,
}

impl ClockArg {
    /// The stack's clock mode.
    pub fn clock(self) -> Clock {
        match self {
            ClockArg::Realtime => Clock::Realtime,
            ClockArg::Lockstep => Clock::Lockstep,
        }
    }
}

/// `--wait`: a strategy with its default parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WaitArg {
    /// Sleep on the event listener.
    Block,
    /// Busy-poll, then sleep on the listener.
    Spin,
    /// Poll with `sched_yield` between polls, then the listener.
    SpinYield,
    /// Sleep until just before the next message is due, then poll.
    Deadline,
    /// Sleep until just after the next message is due, then take it.
    After,
}

impl WaitArg {
    /// The strategy with its default parameters (as a stack file naming only it).
    pub fn strategy(self) -> xcav_stack::WaitStrategy {
        use shm_types::{WAIT_AFTER, WAIT_BLOCK, WAIT_DEADLINE, WAIT_SPIN, WAIT_SPIN_YIELD};
        let code = match self {
            WaitArg::Block => WAIT_BLOCK,
            WaitArg::Spin => WAIT_SPIN,
            WaitArg::SpinYield => WAIT_SPIN_YIELD,
            WaitArg::Deadline => WAIT_DEADLINE,
            WaitArg::After => WAIT_AFTER,
        };
        xcav_stack::WaitStrategy::with_defaults(code).expect("every WAIT_* code has a strategy")
    }
}

/// Runs a stack.
pub fn run(a: RunArgs) -> Result<ExitCode> {
    let (stack, source) = load(a.stack.as_deref(), EmbeddedStack::Leveling, &a.common)?;
    launch(stack, &source, &a.common)
}

/// Runs a collection stack.
pub fn collect(a: CollectArgs) -> Result<ExitCode> {
    let (stack, source) = load(a.stack.as_deref(), EmbeddedStack::Collect, &a.common)?;
    if stack.exciter.is_none() {
        bail!("{source}: the collection stack has no [exciter] section");
    }
    launch(stack, &source, &a.common)
}

/// Reads a stack file (or the embedded one) and applies the command-line overrides; returns the
/// stack and the name to use for it in messages.
pub(crate) fn load(
    path: Option<&Path>,
    embedded: EmbeddedStack,
    o: &LaunchOptions,
) -> Result<(Stack, String)> {
    let (mut stack, source) = match path {
        Some(p) => (Stack::load(p)?, p.display().to_string()),
        None => (embedded.load()?, embedded.name()),
    };
    if let Some(d) = o.duration {
        stack.run.duration_s = d;
    }
    if let Some(c) = o.clock {
        stack.run.clock = c.clock();
    }
    if let Some(s) = o.seed {
        stack.run.seed = s;
    }
    if let Some(p) = o.period_ms {
        stack.run.period_ms = p;
    }
    if let Some(r) = &o.record {
        stack.record.path = Some(r.clone());
    }
    if let Some(w) = o.wait {
        let wait = w.strategy();
        for p in &mut stack.processes {
            p.wait = wait;
        }
    }
    if o.no_realtime {
        for p in &mut stack.processes {
            p.realtime = Default::default();
        }
    }
    if let Some(addr) = &o.foxglove {
        let spec: ProcessSpec = toml::from_str(&format!(
            "name = \"foxglove\"\ncritical = false\nlockstep = false\n\
             command = [\"{{xcav}}\", \"foxglove-bridge\", \"--listen\", {addr:?}]\n"
        ))
        .with_context(|| format!("--foxglove {addr}"))?;
        stack.processes.push(spec);
    }
    // Re-check the overridden values through the same validation as a file.
    let text = stack.to_toml()?;
    Ok((Stack::from_toml(&text, &source, Path::new("."))?, source))
}

/// Checks everything the processes will load, before any of them starts (also `xcav check`).
pub(crate) fn preflight(stack: &Stack, file: &Path) -> Result<()> {
    preflight_machine(stack, file)?;
    if stack.controller.is_some() {
        for c in 0..shm_types::N_CYLINDERS {
            xcav_controller::load_model(stack, file, c)?;
        }
    }
    for w in stack.cpu_contention() {
        tracing::warn!("{}: {w}", file.display());
    }
    Ok(())
}

/// Checks the machine description the stack names (and the excitation against it) and, for a
/// simulated plant, the simulator's parameters with it.
pub(crate) fn preflight_machine(stack: &Stack, file: &Path) -> Result<()> {
    let name = file.display().to_string();
    let machine = stack.machine().with_context(|| name.clone())?;
    // The excitation against the machine it drives (its amplitudes within the command limit).
    stack.check_exciter(&machine, &name)?;
    if stack.plant.kind == xcav_stack::PlantKind::Simulator {
        stack.simulated_machine().with_context(|| name.clone())?;
    }
    Ok(())
}

/// Runs `stack` (read from `source`, named in errors) until it ends.
pub(crate) fn launch(stack: Stack, source: &str, o: &LaunchOptions) -> Result<ExitCode> {
    let domain_name = o
        .domain
        .clone()
        .unwrap_or_else(|| format!("run{}", std::process::id()));
    let domain = Domain::new(&domain_name)?;
    let cleanup = domain
        .remove_stale_resources()
        .context("cleaning up the domain before the run")?;
    if cleanup.removed > 0 {
        tracing::info!(
            removed = cleanup.removed,
            "removed stale resources of dead nodes"
        );
    }
    let files = domain.remove_leftover_files();
    if !files.is_empty() {
        tracing::info!(
            files = files.len(),
            "removed files of domain `{}` that dead nodes left",
            domain.name()
        );
    }
    if cleanup.failed > 0 {
        // Their services may refuse the stack's settings below, which then names them.
        tracing::warn!(
            failed = cleanup.failed,
            "could not remove the stale resources of some dead nodes of domain `{}`",
            domain.name()
        );
    }
    let run_dir = std::env::temp_dir().join(format!("xcav-{domain_name}"));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let stack_file = run_dir.join("stack.toml");
    std::fs::write(&stack_file, stack.to_toml()?)
        .with_context(|| format!("writing {}", stack_file.display()))?;
    preflight(&stack, Path::new(source))?;
    if let Some(rec) = &stack.record.path {
        prepare_recording(rec, o.replace)?;
    }

    let rt = Runtime::new(&domain, "launcher")?;
    // Every service exists, with the contract's settings, before anything is spawned: any
    // start order works, and a foreign client that created one otherwise is named here.
    let services = rt
        .create_contract_services()
        .context("creating the stack's services")?;
    let mut statuses = rt.subscriber::<Status>(STATUS, ServiceQos::LIFECYCLE, 128)?;
    let mut control = rt.publisher::<RunControl>(RUN_CONTROL, ServiceQos::SINGLE)?;

    process_tree::become_subreaper();
    let mut warden = process_tree::Warden::start(domain.name())?;
    let mut procs: Vec<Running> = Vec::new();
    for spec in &stack.processes {
        let spawned = spawn(spec, &stack, &stack_file, &domain).and_then(|child| {
            warden.watch(child.id())?;
            Ok(child)
        });
        match spawned {
            Ok(child) => procs.push(Running {
                spec: spec.clone(),
                child,
                started: Instant::now(),
                exit: None,
                usage: None,
                ready: None,
            }),
            Err(e) => {
                stop_all(&mut procs, &warden);
                warden.dismiss();
                return Err(e);
            }
        }
    }
    let outcome = supervise(&stack, &rt, &mut statuses, &mut control, &mut procs);
    // The launcher's ports and node go before the domain's leftovers are cleaned up below.
    drop((statuses, control));
    stop_all(&mut procs, &warden);
    warden.dismiss();
    drop(services);
    let mut failed: Vec<String> = Vec::new();
    let mut exits = Vec::with_capacity(procs.len());
    for p in &procs {
        let shown = match p.exit {
            Some(st) => match (
                st.code(),
                std::os::unix::process::ExitStatusExt::signal(&st),
            ) {
                (Some(code), _) => code.to_string(),
                (None, Some(sig)) => format!("signal {sig}"),
                _ => st.to_string(),
            },
            None => "unknown".into(),
        };
        exits.push(format!("{}={shown}", p.spec.name));
        if let Some(st) = p.exit {
            if !st.success() && p.spec.critical {
                failed.push(format!("{} ({st})", p.spec.name));
            }
        }
    }
    eprintln!("xcav: exit statuses: {}", exits.join(" "));
    // Our own node goes first; then, if nothing else of the domain lives, its iceoryx2
    // management segment (iceoryx2 leaves one per domain in /dev/shm).
    drop(rt);
    domain.remove_management_segment();
    let table = ProcessTable::of(&procs);
    let _ = std::fs::remove_dir_all(&run_dir);
    if let Some(rec) = &stack.record.path {
        recover_after_run(rec);
    }
    let code = match outcome {
        Ok(Outcome::Finished) if failed.is_empty() => ExitCode::SUCCESS,
        Ok(Outcome::Finished) => {
            eprintln!("xcav: processes failed: {}", failed.join(", "));
            ExitCode::FAILURE
        }
        Ok(Outcome::Interrupted) => {
            eprintln!("xcav: stopped by signal");
            ExitCode::from(130)
        }
        Err(e) => {
            eprintln!("xcav: {}", crate::error_chain(&e));
            ExitCode::FAILURE
        }
    };
    if !o.quiet {
        if let Some(rec) = stack.record.path.as_deref().filter(|p| p.exists()) {
            // The machine's kinematics give the tracking figures of a plant without a true
            // state (an external one); a recording with one is summarised from it.
            let summary = match stack.machine() {
                Ok(m) => crate::report::Summary::of_with_machine(rec, &m),
                Err(_) => crate::report::Summary::of(rec),
            };
            match summary {
                Ok(s) => println!("{s}"),
                Err(e) => eprintln!("xcav: cannot summarise {}: {e:#}", rec.display()),
            }
        }
        println!("{table}");
    }
    Ok(code)
}

/// Before a run: its recording is not one a live run writes (refused, by its lock), its folder
/// exists, and with `--replace` a finished recording there is removed.
fn prepare_recording(rec: &Path, replace: bool) -> Result<()> {
    if xcav_recorder::in_use(rec)? {
        return Err(xcav_recorder::PartError::InUse {
            path: rec.into(),
            part: xcav_recorder::part_path(rec),
        }
        .into());
    }
    if let Some(dir) = rec.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    if replace && rec.exists() {
        std::fs::remove_file(rec).with_context(|| format!("replacing {}", rec.display()))?;
        tracing::info!(
            "removed the finished recording {} (--replace)",
            rec.display()
        );
    }
    Ok(())
}

/// After a run: a `.part` its recorder did not finish (killed) is recovered under the
/// recording's name, so the run's recording is readable at once.
fn recover_after_run(rec: &Path) {
    let part = xcav_recorder::part_path(rec);
    if !part.exists() || xcav_recorder::in_use(rec).unwrap_or(true) {
        return;
    }
    match xcav_recorder::recover(rec) {
        Ok(r) => eprintln!("xcav: the recorder did not finish {}: {r}", part.display()),
        Err(e) => eprintln!("xcav: cannot recover {}: {e}", part.display()),
    }
}
