//! `xcav conformance [STACK] [--profile no-motion|full] [-- PLANT COMMAND…]`: the hardware
//! conformance kit.
//!
//! It runs a stack against the plant, once per clock mode: the embedded leveling stack, or the
//! user's (`STACK`: their period, machine file and plant process). In the `full` profile the
//! bucket's controller is replaced by a probe that withholds its commands for a while (the plant
//! must go safe and flag it), sends bad ones and, in lockstep, leaves the run near the end (the
//! plant must drop it from its barrier). In the `no-motion` profile, for a machine on its tracks,
//! every commander is replaced by a probe that sends only 0 and tiny commands, and the points
//! that need anything else are reported as skipped. The recording of each run is checked against
//! the plant's duties in CONTRACT.md; a last run in each mode sends SIGTERM to the plant, which
//! must stop cleanly. It prints a checklist (or `--json`, a report) and exits non-zero naming
//! every point that failed.

mod checks;
mod probe;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use shm_types::{Status, N_CYLINDERS, STATE_READY, STATUS};
use xcav_recorder::Recording;
use xcav_runtime::{Domain, Runtime, ServiceQos};
use xcav_stack::{Clock, Role, Stack};

pub use probe::{run as run_probe, ProbeArgs, NO_MOTION_MAX_PERCENT};

use crate::embedded::EmbeddedStack;
use checks::{Check, Outcome, Plan};

/// What the kit may command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Profile {
    /// For a machine on its tracks: only 0 and tiny commands (at most
    /// `NO_MOTION_MAX_PERCENT`), never NaN, out-of-range or withheld ones.
    NoMotion,
    /// For a bench or HIL plant: the stack's controllers move the machine, and the probe
    /// withholds commands, sends NaN, 250 % and future ones, and leaves a lockstep run.
    Full,
}

impl Profile {
    fn name(self) -> &'static str {
        match self {
            Profile::NoMotion => "no-motion",
            Profile::Full => "full",
        }
    }
}

/// `--clock`: the clock modes the kit checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockModes {
    /// Lockstep, then realtime.
    Both,
    /// Lockstep only.
    Lockstep,
    /// Realtime only.
    Realtime,
}

/// `xcav conformance`.
#[derive(Debug, clap::Args)]
pub struct ConformanceArgs {
    /// Ticks per run.
    #[arg(long, default_value_t = 600)]
    pub ticks: u64,
    /// Clock modes to check.
    #[arg(long, value_enum, default_value_t = ClockModes::Both)]
    pub clock: ClockModes,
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
    /// The stack to run instead of the embedded leveling stack: its period, machine file,
    /// timeouts and `role = "plant"` process (whose command is used unless one follows `--`).
    pub stack: Option<PathBuf>,
    /// Control period [ms], overriding `run.period_ms`.
    #[arg(long)]
    pub period_ms: Option<f64>,
    /// What the kit may command: `no-motion` for a machine on its tracks, `full` for a bench
    /// or HIL plant.
    #[arg(long, value_enum, default_value_t = Profile::Full)]
    pub profile: Profile,
    /// Print the report as one JSON object instead of the checklist.
    #[arg(long)]
    pub json: bool,
    /// The plant's command line (`{xcav}` is this executable), after `--`; default: the
    /// STACK's plant process.
    #[arg(last = true)]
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
    if let Some(p) = a.period_ms {
        if !(p.is_finite() && p > 0.0) {
            bail!("--period-ms {p}: a positive number of milliseconds is needed");
        }
    }
    let kit = Kit::new(&a)?;
    let dir = match &a.keep {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("xcav-conformance-{}", std::process::id())),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let modes: Vec<bool> = match a.clock {
        ClockModes::Lockstep => vec![true],
        ClockModes::Realtime => vec![false],
        ClockModes::Both => vec![true, false],
    };
    let mut all: Vec<(String, Check)> = Vec::new();
    for lockstep in modes {
        let mode = if lockstep { "lockstep" } else { "realtime" };
        for c in checked_run(&a, &kit, &dir, lockstep)? {
            all.push((mode.to_string(), c));
        }
        all.push((mode.to_string(), sigterm(&a, &kit, &dir, lockstep)?));
    }
    if a.keep.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let failed: Vec<String> = all
        .iter()
        .filter(|(_, c)| matches!(c.outcome, Outcome::Failed(_)))
        .map(|(mode, c)| format!("{mode} point {} ({})", c.point, c.what))
        .collect();
    if a.json {
        println!("{}", report_json(&a, &kit, &all));
    } else {
        print_checklist(&a, &kit, &all);
    }
    if failed.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!("xcav conformance: failed: {}", failed.join("; "));
        Ok(ExitCode::FAILURE)
    }
}

/// What the kit runs: the base stack (the user's or the embedded one), where it came from, and
/// the plant command.
struct Kit {
    base: Stack,
    source: String,
    plant: Vec<String>,
    /// The embedded leveling stack: the recorder and probe entries the kit adds come from it.
    leveling: Stack,
}

impl Kit {
    fn new(a: &ConformanceArgs) -> Result<Self> {
        let leveling = EmbeddedStack::Leveling.load()?;
        let (mut base, source) = match &a.stack {
            Some(path) => {
                let stack =
                    Stack::load(path).with_context(|| format!("stack {}", path.display()))?;
                (stack, path.display().to_string())
            }
            None => (leveling.clone(), EmbeddedStack::Leveling.name()),
        };
        if let Some(p) = a.period_ms {
            base.run.period_ms = p;
        }
        let plant = if !a.plant.is_empty() {
            a.plant.clone()
        } else if a.stack.is_some() {
            // `Stack::load` checked there is exactly one.
            plant_process(&mut base)?.command.clone()
        } else {
            bail!(
                "no plant to check: give its command after `--` (`xcav conformance -- \
                 /path/to/plant --its args`), or a STACK with a role = \"plant\" process"
            );
        };
        let kit = Self {
            base,
            source,
            plant,
            leveling,
        };
        // Every change the kit makes, checked as the launcher will check it: a bad
        // --period-ms or a stack the kit cannot use fails here, before anything starts.
        let (stack, plan) = stack_for(a, &kit, true, a.ticks, Path::new("/dev/null"))?;
        let label = format!("{} as the kit runs it", kit.source);
        stack.validate(&label)?;
        // The withheld window and the commands resuming after it, before the probe leaves.
        if let (Some((w, end)), Some(x)) = (plan.withhold, plan.exit_at) {
            let needed = end + plan.stale_ticks + 3;
            if needed >= x {
                bail!(
                    "--ticks {}: too few for this stack's plant.stale_ticks ({}) at {} ms: the \
                     withheld window and the probe's exit need about {} ticks",
                    a.ticks,
                    plan.stale_ticks,
                    stack.run.period_ms,
                    (needed - w) * 12 / 5 + 1
                );
            }
        }
        // What the processes will load, as the launcher checks it (a model trained at another
        // period than --period-ms, say), once instead of in every run.
        crate::supervisor::preflight_machine(&stack, Path::new(&label))?;
        if stack.controller.is_some() {
            for c in 0..N_CYLINDERS {
                xcav_controller::load_model(&stack, Path::new(&label), c)?;
            }
        }
        Ok(kit)
    }
}

fn plant_process(stack: &mut Stack) -> Result<&mut xcav_stack::ProcessSpec> {
    stack
        .processes
        .iter_mut()
        .find(|p| p.role == Role::Plant)
        .context("the stack has no role = \"plant\" process")
}

/// True when `p` is cylinder `c`'s controller (its role).
fn commands_cylinder(p: &xcav_stack::ProcessSpec, c: usize) -> bool {
    Role::controller(c) == Some(p.role)
}

/// True when `p` is the recorder (its role).
fn is_recorder(p: &xcav_stack::ProcessSpec) -> bool {
    p.role == Role::Recorder
}

fn print_checklist(a: &ConformanceArgs, kit: &Kit, all: &[(String, Check)]) {
    println!(
        "xcav conformance: {} (profile {}, stack {}, period {} ms)",
        kit.plant.join(" "),
        a.profile.name(),
        kit.source,
        kit.base.run.period_ms
    );
    for (mode, c) in all {
        match &c.outcome {
            Outcome::Passed => println!("  ✓ {mode:<8} {}. {}", c.point, c.what),
            Outcome::Failed(why) => println!("  ✗ {mode:<8} {}. {}: {why}", c.point, c.what),
            Outcome::Skipped(why) => {
                println!("  - {mode:<8} {}. {}: skipped: {why}", c.point, c.what)
            }
        }
    }
    let count = |name| all.iter().filter(|(_, c)| c.outcome.name() == name).count();
    let (passed, failed, skipped) = (count("passed"), count("failed"), count("skipped"));
    let skipped = if skipped > 0 {
        format!(", {skipped} skipped (profile {})", a.profile.name())
    } else {
        String::new()
    };
    if failed == 0 {
        println!("all {passed} checks passed{skipped}");
    } else {
        println!("{failed} of {} checks failed{skipped}", passed + failed);
    }
}

fn report_json(a: &ConformanceArgs, kit: &Kit, all: &[(String, Check)]) -> serde_json::Value {
    let checks: Vec<serde_json::Value> = all
        .iter()
        .map(|(mode, c)| {
            let reason = match &c.outcome {
                Outcome::Passed => None,
                Outcome::Failed(why) => Some(why.clone()),
                Outcome::Skipped(why) => Some(why.to_string()),
            };
            serde_json::json!({
                "clock": mode, "point": c.point, "what": c.what,
                "outcome": c.outcome.name(), "reason": reason,
            })
        })
        .collect();
    let count = |name| all.iter().filter(|(_, c)| c.outcome.name() == name).count();
    serde_json::json!({
        "profile": a.profile.name(),
        "stack": kit.source,
        "period_ms": kit.base.run.period_ms,
        "plant": kit.plant,
        "no_motion_max_percent": (a.profile == Profile::NoMotion).then_some(NO_MOTION_MAX_PERCENT),
        "passed": count("passed"),
        "failed": count("failed"),
        "skipped": count("skipped"),
        "checks": checks,
    })
}

/// The kit's stack for one run: the base stack with the plant command, the recorder, and the
/// profile's probes in place.
fn stack_for(
    a: &ConformanceArgs,
    kit: &Kit,
    lockstep: bool,
    ticks: u64,
    record: &Path,
) -> Result<(Stack, Plan)> {
    let mut stack = kit.base.clone();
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
    plant_process(&mut stack)?.command = kit.plant.clone();
    let no_motion = a.profile == Profile::NoMotion;
    let w = ticks / 3;
    // Long enough to go safe, stop and be seen standing still (checks::stands_still).
    let stale = stack.plant.stale_ticks;
    let silent = (3 * stale + 20)
        .max(stale + 3 + checks::stop_ticks(stack.period_s()) + checks::STILL_TICKS);
    let exit_at = (lockstep && !no_motion).then_some(ticks * 3 / 4);
    let bad_from = ticks / 10;
    // The probe drives its cylinder up to the withheld window (up to `DRIVE_S`), after its bad
    // commands.
    let drive_ticks = (probe::DRIVE_S / stack.period_s()).ceil() as u64;
    let drive_from = (w.saturating_sub(drive_ticks))
        .max(bad_from + 3 * probe::BAD_TICKS + 1)
        .min(w);
    let probe_command = |c: usize| {
        let mut cmd: Vec<String> = vec![
            "{xcav}".into(),
            "conformance-probe".into(),
            "--cylinder".into(),
            shm_types::cylinder_name(c).into(),
        ];
        if no_motion {
            cmd.push("--no-motion".into());
        }
        let (from, n) = if c == PROBE_CYLINDER && !no_motion {
            (w, silent)
        } else {
            (0, 0)
        };
        cmd.extend([
            "--withhold-from".into(),
            from.to_string(),
            "--withhold-ticks".into(),
            n.to_string(),
        ]);
        if n > 0 {
            cmd.extend([
                "--drive-from".into(),
                drive_from.to_string(),
                "--drive-ticks".into(),
                (w - drive_from).to_string(),
            ]);
        }
        if c == PROBE_CYLINDER {
            cmd.extend(["--bad-from".into(), bad_from.to_string()]);
            if let Some(x) = exit_at {
                cmd.extend(["--exit-at".into(), x.to_string()]);
            }
        }
        cmd
    };
    if no_motion {
        // Nothing but the plant, the recorder and a probe per cylinder: no planner, controller,
        // exciter or learner could command a motion.
        stack
            .processes
            .retain(|p| p.role == Role::Plant || is_recorder(p));
        // Their settings are for processes that no longer run (and the controllers' models
        // would pin the period the kit may run at).
        stack.planner = None;
        stack.controller = None;
        stack.exciter = None;
        for c in 0..N_CYLINDERS {
            let role = Role::controller(c).context("a cylinder index")?;
            let mut probe = kit_process(kit, role)?;
            probe.name = format!("probe-{}", shm_types::cylinder_name(c));
            probe.command = probe_command(c);
            probe.critical = false;
            stack.processes.push(probe);
        }
    } else {
        let probe = stack
            .processes
            .iter_mut()
            .find(|p| commands_cylinder(p, PROBE_CYLINDER))
            .with_context(|| {
                format!(
                    "{}: the full profile replaces the {} controller (the [[process]] with \
                     role = \"{}\") by its probe, and the stack has none; use a leveling \
                     stack, or --profile no-motion",
                    kit.source,
                    shm_types::cylinder_name(PROBE_CYLINDER),
                    Role::controller(PROBE_CYLINDER).map_or("?", Role::name)
                )
            })?;
        probe.command = probe_command(PROBE_CYLINDER);
        probe.critical = false;
    }
    if !stack.processes.iter().any(is_recorder) {
        stack.processes.push(kit_process(kit, Role::Recorder)?);
    }
    let plan = Plan {
        ticks,
        period_s: stack.period_s(),
        lockstep,
        stale_ticks: stack.plant.stale_ticks,
        probe: PROBE_CYLINDER,
        withhold: (!no_motion).then_some((w, w + silent)),
        drive_from,
        exit_at,
        bad_from,
        bad_values: !no_motion,
    };
    Ok((stack, plan))
}

/// The embedded leveling stack's `[[process]]` with `role` (the kit's recorder and probes).
fn kit_process(kit: &Kit, role: Role) -> Result<xcav_stack::ProcessSpec> {
    kit.leveling
        .processes
        .iter()
        .find(|p| p.role == role)
        .cloned()
        .with_context(|| format!("the embedded leveling stack has no {} process", role.name()))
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
            // The kit's folder holds its latest runs (the summary goes to /dev/null).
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
fn checked_run(a: &ConformanceArgs, kit: &Kit, dir: &Path, lockstep: bool) -> Result<Vec<Check>> {
    let mode = if lockstep { "lockstep" } else { "realtime" };
    let record = dir.join(format!("{mode}.mcap"));
    let (stack, plan) = stack_for(a, kit, lockstep, a.ticks, &record)?;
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
        what: "the stack runs on the plant to its end",
        outcome: ran.into(),
    }];
    match Recording::open(&record) {
        Ok(rec) => out.extend(checks::run_checks(&rec, &plan)),
        Err(e) => out.push(Check {
            point: 1,
            what: "a recording of the run",
            outcome: Outcome::Failed(format!("{e}")),
        }),
    }
    Ok(out)
}

/// A run in which the plant gets SIGTERM a second after it is ready: it must exit 0 within
/// 5 s (in lockstep, from wherever it waits for the barrier).
fn sigterm(a: &ConformanceArgs, kit: &Kit, dir: &Path, lockstep: bool) -> Result<Check> {
    let what = "stops cleanly (exit 0 within 5 s) on SIGTERM";
    let mode = if lockstep { "lockstep" } else { "realtime" };
    let record = dir.join(format!("sigterm-{mode}.mcap"));
    // Long enough that the run is still going when the signal comes (lockstep runs fast).
    let ticks = if lockstep { 1_000_000 } else { 6000 };
    let (mut stack, _) = stack_for(a, kit, lockstep, ticks, &record)?;
    stack.record.path = None;
    stack.processes.retain(|p| !is_recorder(p));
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
        outcome: result.into(),
    })
}
