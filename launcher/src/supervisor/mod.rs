//! Starting, supervising and stopping a stack: the launch sequence (this file), the command
//! line ([`args`]), the stack as the overrides leave it ([`resolve`]), the child processes
//! ([`process`]: spawn, reap, stop), readiness and supervision ([`supervise`], its decisions in
//! [`decide`], READY matched to a process in [`ready`]) and the summary's process table ([`table`]).

mod args;
mod decide;
mod process;
mod ready;
mod resolve;
mod supervise;
mod table;

#[cfg(test)]
pub use args::{ClockArg, WaitArg};
pub use args::{CollectArgs, LaunchOptions, RunArgs};
pub(crate) use resolve::{load, preflight, preflight_machine};

use process::{spawn, stop_all, Running};
use supervise::{supervise, Outcome};
use table::ProcessTable;

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use shm_types::{RunControl, Status, RUN_CONTROL, STATUS};
use xcav_runtime::{Domain, Runtime, ServiceQos};
use xcav_stack::Stack;

use crate::embedded::EmbeddedStack;
use crate::process_tree;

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
    let run_dir = RunDir::create(process_tree::run_dir(&domain_name))?;
    let stack_file = run_dir.0.join("stack.toml");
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
    drop(run_dir);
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

/// The run's own directory (the resolved stack file the processes read), removed when the run
/// ends — also when it fails to start, which once left an empty directory per failed start.
struct RunDir(std::path::PathBuf);

impl RunDir {
    fn create(path: std::path::PathBuf) -> Result<Self> {
        std::fs::create_dir_all(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self(path))
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
