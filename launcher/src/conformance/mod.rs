//! `xcav conformance -- PLANT COMMAND…`: the hardware conformance kit.
//!
//! It runs the unchanged default stack against the plant command, once per clock mode, with one
//! change: the bucket's controller is replaced by a probe that withholds its commands for a
//! while (the plant must go safe and flag it) and, in lockstep, leaves the run near the end (the
//! plant must drop it from its barrier). The recording of each run is checked against the
//! plant's duties in CONTRACT.md; a last run in each mode sends SIGTERM to the plant, which must
//! stop cleanly. It prints a checklist and exits non-zero naming every point that failed.

mod checks;
mod probe;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use shm_types::{Status, STATE_READY, STATUS};
use xcav_recorder::Recording;
use xcav_runtime::{Domain, Runtime, ServiceQos};
use xcav_stack::{Clock, Role, Stack};

pub use probe::{run as run_probe, ProbeArgs};

use crate::embedded::EmbeddedStack;
use checks::{Check, Plan};

/// `xcav conformance`.
#[derive(Debug, clap::Args)]
pub struct ConformanceArgs {
    /// Ticks per run.
    #[arg(long, default_value_t = 600)]
    pub ticks: u64,
    /// Clock modes to check.
    #[arg(long, default_value = "both", value_parser = ["both", "lockstep", "realtime"])]
    pub clock: String,
    /// Lockstep: how long the plant waits for the probe after it left before dropping it [s]
    /// (`run.barrier_timeout_s`; default: the stack's).
    #[arg(long)]
    pub barrier_timeout: Option<f64>,
    /// How long the launcher waits for every process, the plant included, to report ready [s]
    /// (`run.ready_timeout_s`; default: the stack's).
    #[arg(long)]
    pub ready_timeout: Option<f64>,
    /// Keep the stacks, recordings and logs in this folder (default: a temporary one, removed).
    #[arg(long)]
    pub keep: Option<PathBuf>,
    /// The plant's command line (`{xcav}` is this executable), after `--`.
    #[arg(last = true, required = true)]
    pub plant: Vec<String>,
}

/// The probe stands in for this cylinder's controller.
const PROBE_CYLINDER: usize = 2;

/// Runs the kit.
pub fn run(a: ConformanceArgs) -> Result<ExitCode> {
    if a.ticks < 200 {
        bail!(
            "--ticks {}: at least 200 ticks are needed for every check",
            a.ticks
        );
    }
    for (flag, v) in [
        ("--barrier-timeout", a.barrier_timeout),
        ("--ready-timeout", a.ready_timeout),
    ] {
        if let Some(v) = v.filter(|v| !(v.is_finite() && *v > 0.0 && *v < 1e6)) {
            bail!("{flag} {v}: a positive number of seconds is needed");
        }
    }
    let dir = match &a.keep {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("xcav-conformance-{}", std::process::id())),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let modes: Vec<bool> = match a.clock.as_str() {
        "lockstep" => vec![true],
        "realtime" => vec![false],
        _ => vec![true, false],
    };
    let mut all: Vec<(String, Check)> = Vec::new();
    for lockstep in modes {
        let mode = if lockstep { "lockstep" } else { "realtime" };
        for c in checked_run(&a, &dir, lockstep)? {
            all.push((mode.to_string(), c));
        }
        all.push((mode.to_string(), sigterm(&a, &dir, lockstep)?));
    }

    println!("xcav conformance: {}", a.plant.join(" "));
    let mut failed = Vec::new();
    for (mode, c) in &all {
        match &c.result {
            Ok(()) => println!("  ✓ {mode:<8} {}. {}", c.point, c.what),
            Err(why) => {
                println!("  ✗ {mode:<8} {}. {}: {why}", c.point, c.what);
                failed.push(format!("{mode} point {} ({})", c.point, c.what));
            }
        }
    }
    if a.keep.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    if failed.is_empty() {
        println!("all {} checks passed", all.len());
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!("xcav conformance: failed: {}", failed.join("; "));
        Ok(ExitCode::FAILURE)
    }
}

/// The default stack with the plant and the probe in place.
fn stack_for(
    a: &ConformanceArgs,
    lockstep: bool,
    ticks: u64,
    record: &Path,
) -> Result<(Stack, Plan)> {
    let mut stack = EmbeddedStack::Leveling.load()?;
    stack.run.clock = if lockstep {
        Clock::Lockstep
    } else {
        Clock::Realtime
    };
    stack.run.duration_s = ticks as f64 * stack.period_s();
    stack.record.path = Some(record.to_path_buf());
    stack.learner.checkpoint_dir = None;
    stack.learner.resume = false;
    if let Some(t) = a.barrier_timeout {
        stack.run.barrier_timeout_s = t;
    }
    if let Some(t) = a.ready_timeout {
        stack.run.ready_timeout_s = t;
    }
    let w = ticks / 3;
    let silent = 3 * stack.plant.stale_ticks + 20;
    let exit_at = lockstep.then_some(ticks * 3 / 4);
    let bad_from = ticks / 6;
    let plant = stack
        .processes
        .iter_mut()
        .find(|p| p.role == Role::Plant)
        .context("the default stack has no plant")?;
    plant.command = a.plant.clone();
    let probe_name = format!("ctrl-{}", shm_types::cylinder_name(PROBE_CYLINDER));
    let probe = stack
        .processes
        .iter_mut()
        .find(|p| p.name == probe_name)
        .with_context(|| format!("the default stack has no process {probe_name}"))?;
    probe.command = vec![
        "{xcav}".into(),
        "conformance-probe".into(),
        "--cylinder".into(),
        shm_types::cylinder_name(PROBE_CYLINDER).into(),
        "--withhold-from".into(),
        w.to_string(),
        "--withhold-ticks".into(),
        silent.to_string(),
        "--bad-from".into(),
        bad_from.to_string(),
    ];
    if let Some(x) = exit_at {
        probe.command.extend(["--exit-at".into(), x.to_string()]);
    }
    probe.critical = false;
    let plan = Plan {
        ticks,
        lockstep,
        stale_ticks: stack.plant.stale_ticks,
        probe: PROBE_CYLINDER,
        withhold: (w, w + silent),
        exit_at,
        bad_from,
    };
    Ok((stack, plan))
}

/// Starts `xcav run` on `stack` in domain `domain`, logging to `log`.
fn start(stack: &Stack, dir: &Path, name: &str, domain: &str) -> Result<std::process::Child> {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, stack.to_toml()?)
        .with_context(|| format!("writing {}", file.display()))?;
    let log = std::fs::File::create(dir.join(format!("{name}.log")))?;
    Command::new(std::env::current_exe()?)
        .args([
            "run",
            &file.display().to_string(),
            "--domain",
            domain,
            "--quiet",
            // The kit's folder holds its latest runs.
            "--replace",
        ])
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .context("starting xcav run")
}

fn wait(
    child: &mut std::process::Child,
    timeout: Duration,
) -> Result<Option<std::process::ExitStatus>> {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait()? {
            return Ok(Some(st));
        }
        if t0.elapsed() > timeout {
            // SIGTERM first, so the launcher stops its children.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            std::thread::sleep(Duration::from_secs(3));
            let _ = child.kill();
            let _ = child.wait();
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn domain_name(tag: &str) -> String {
    format!("conf{}_{tag}", std::process::id())
}

/// One run and the checks on its recording.
fn checked_run(a: &ConformanceArgs, dir: &Path, lockstep: bool) -> Result<Vec<Check>> {
    let mode = if lockstep { "lockstep" } else { "realtime" };
    let record = dir.join(format!("{mode}.mcap"));
    let (stack, plan) = stack_for(a, lockstep, a.ticks, &record)?;
    let timeout = Duration::from_secs_f64(stack.run.duration_s * 3.0 + 60.0);
    let mut child = start(&stack, dir, mode, &domain_name(mode))?;
    let status = wait(&mut child, timeout)?;
    let log_path = dir.join(format!("{mode}.log"));
    let log = std::fs::read_to_string(&log_path)
        .unwrap_or_else(|e| format!("(cannot read {}: {e})", log_path.display()));
    let tail: String = log.lines().rev().take(4).collect::<Vec<_>>().join(" | ");
    let ran = match status {
        None => Err(format!(
            "the run did not end within {} s",
            timeout.as_secs()
        )),
        Some(st) if !st.success() => Err(format!("the stack failed ({st}): {tail}")),
        Some(_) => Ok(()),
    };
    let mut out = vec![Check {
        point: 4,
        what: "the unchanged stack runs on the plant to its end",
        result: ran,
    }];
    match Recording::open(&record) {
        Ok(rec) => out.extend(checks::run_checks(&rec, &plan)),
        Err(e) => out.push(Check {
            point: 1,
            what: "a recording of the run",
            result: Err(format!("{e}")),
        }),
    }
    Ok(out)
}

/// A run in which the plant gets SIGTERM a second after it is ready: it must exit 0 within
/// 5 s (in lockstep, from wherever it waits for the barrier).
fn sigterm(a: &ConformanceArgs, dir: &Path, lockstep: bool) -> Result<Check> {
    let what = "stops cleanly (exit 0 within 5 s) on SIGTERM";
    let mode = if lockstep { "lockstep" } else { "realtime" };
    let record = dir.join(format!("sigterm-{mode}.mcap"));
    // Long enough that the run is still going when the signal comes (lockstep runs fast).
    let ticks = if lockstep { 1_000_000 } else { 6000 };
    let (mut stack, _) = stack_for(a, lockstep, ticks, &record)?;
    stack.record.path = None;
    stack.processes.retain(|p| p.name != "recorder");
    let name = domain_name(&format!("term_{mode}"));
    let domain = Domain::new(&name)?;
    // Subscribed before the stack exists, to see the plant's READY live.
    let rt = Runtime::new(&domain, "conformance")?;
    let mut statuses = rt.subscriber::<Status>(STATUS, ServiceQos::LIFECYCLE, 64)?;
    let log_name = format!("sigterm-{mode}");
    let mut child = start(&stack, dir, &log_name, &name)?;
    let t0 = Instant::now();
    let mut plant_pid = None;
    // The launcher gives up after the ready timeout; 10 s more for it to start everything.
    let ready_wait = Duration::from_secs_f64(stack.run.ready_timeout_s + 10.0);
    while plant_pid.is_none() && t0.elapsed() < ready_wait {
        if let Some(s) = statuses.recv_timeout(Duration::from_millis(100))? {
            if s.role.as_str() == "plant" && s.state == STATE_READY {
                plant_pid = Some(s.pid);
            }
        }
        if child.try_wait()?.is_some() {
            break;
        }
    }
    let result = match plant_pid {
        None => Err("the plant never reported READY".to_string()),
        Some(pid) => {
            std::thread::sleep(Duration::from_secs(1));
            unsafe { libc::kill(pid as i32, libc::SIGTERM) };
            let sent = Instant::now();
            let mut exited = false;
            while sent.elapsed() < Duration::from_secs(5) {
                // Gone (or a zombie the launcher has not reaped yet).
                let alive = std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .map(|s| !s.contains(") Z "))
                    .unwrap_or(false);
                if !alive {
                    exited = true;
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            if exited {
                Ok(())
            } else {
                Err(format!("pid {pid} still running 5 s after SIGTERM"))
            }
        }
    };
    let _ = wait(&mut child, Duration::from_secs(20))?;
    let log_path = dir.join(format!("{log_name}.log"));
    let log = std::fs::read_to_string(&log_path)
        .unwrap_or_else(|e| format!("(cannot read {}: {e})", log_path.display()));
    let result = result.and_then(|()| {
        // The launcher reports the plant's exit status.
        match log.lines().find(|l| l.contains("exit statuses:")) {
            Some(l) if l.contains(" plant=0") || l.contains(": plant=0") => Ok(()),
            Some(l) => Err(format!("the plant's exit: {}", l.trim())),
            None => Err("the launcher reported no exit statuses".into()),
        }
    });
    drop(statuses);
    drop(rt);
    domain.remove_management_segment();
    Ok(Check {
        point: 4,
        what,
        result,
    })
}
