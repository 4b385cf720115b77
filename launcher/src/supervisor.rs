//! Starting, supervising and stopping a stack.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use shm_types::{
    command_service, cylinder_name, Header, PlantState, RunControl, Status, TickDone, N_CYLINDERS,
    PLANT_STATE, RUN_CONTROL, RUN_START, STATE_DONE, STATE_READY, STATUS, TICK_DONE,
};
use xcav_runtime::{Domain, Runtime, ServiceQos};
use xcav_stack::{Clock, ProcessSpec, Role, Stack};

use crate::embedded::EmbeddedStack;
use crate::process_tree;
use crate::watchdog::{self, Hang, Watchdog};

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
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    pub clock: Option<String>,
    /// Seed, overriding `run.seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Control period [ms], overriding `run.period_ms`.
    #[arg(long)]
    pub period_ms: Option<f64>,
    /// Wait strategy for every process, overriding each `[[process]]`'s `wait` (with the
    /// strategy's default parameters).
    #[arg(long, value_parser = ["block", "spin", "spin-yield", "deadline", "after"])]
    pub wait: Option<String>,
    /// Ask for no realtime settings (drops every `[[process]]`'s `realtime`).
    #[arg(long)]
    pub no_realtime: bool,
    /// Do not print the summary.
    #[arg(long)]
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
    if let Some(c) = &o.clock {
        stack.run.clock = if c == "lockstep" {
            Clock::Lockstep
        } else {
            Clock::Realtime
        };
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
    if let Some(w) = &o.wait {
        // The strategy's defaults, through the same parser as the stack file.
        let mut table = toml::Table::new();
        table.insert("strategy".into(), toml::Value::String(w.clone()));
        let wait: xcav_stack::WaitStrategy = toml::Value::Table(table)
            .try_into()
            .with_context(|| format!("--wait {w}"))?;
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
    excavator::MachineConfig::load(&stack.plant.machine)
        .with_context(|| format!("{}: field `plant.machine`", file.display()))?;
    if stack.controller.is_some() {
        for c in 0..shm_types::N_CYLINDERS {
            xcav_controller::load_model(stack, file, c)?;
        }
    }
    Ok(())
}

struct Running {
    spec: ProcessSpec,
    child: Child,
    started: Instant,
    exit: Option<std::process::ExitStatus>,
    /// User + system CPU time and wall time from spawn to exit, from the OS.
    usage: Option<(Duration, Duration)>,
    /// The process's `STATE_READY` report: its wait strategy and what the OS granted it.
    ready: Option<Status>,
}

impl Running {
    /// Reaps the child if it exited (`block`: waits for it), recording its exit status and the
    /// CPU time the OS accounted to it (`wait4`; std's `try_wait` does not report usage).
    fn reap(&mut self, block: bool) -> std::io::Result<Option<std::process::ExitStatus>> {
        if self.exit.is_some() {
            return Ok(self.exit);
        }
        let mut status = 0;
        // SAFETY: an all-zero rusage is valid; the pid is our own unreaped child.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        let flags = if block { 0 } else { libc::WNOHANG };
        // SAFETY: valid out-pointers; wait4 only reaps this child.
        let pid = unsafe {
            libc::wait4(
                self.child.id() as libc::pid_t,
                &mut status,
                flags,
                &mut usage,
            )
        };
        if pid < 0 {
            return Err(std::io::Error::last_os_error());
        }
        if pid == 0 {
            return Ok(None);
        }
        let tv = |t: libc::timeval| {
            Duration::from_secs(t.tv_sec as u64) + Duration::from_micros(t.tv_usec as u64)
        };
        self.usage = Some((
            tv(usage.ru_utime) + tv(usage.ru_stime),
            self.started.elapsed(),
        ));
        let st = std::os::unix::process::ExitStatusExt::from_raw(status);
        self.exit = Some(st);
        Ok(Some(st))
    }
}

/// The placeholders of a `[[process]]` command, replaced by the xcav executable, the resolved
/// stack file, the domain and the recording path (CONTRACT.md, "Inputs").
const PLACEHOLDERS: [&str; 4] = ["{xcav}", "{stack}", "{domain}", "{record}"];

fn spawn(spec: &ProcessSpec, stack: &Stack, stack_file: &Path, domain: &Domain) -> Result<Child> {
    let me = std::env::current_exe().context("locating the xcav executable")?;
    let record = stack
        .record
        .path
        .clone()
        .unwrap_or_else(|| PathBuf::from("run.mcap"));
    let values = [
        me.display().to_string(),
        stack_file.display().to_string(),
        domain.name().to_string(),
        record.display().to_string(),
    ];
    let expand = |s: &str| {
        PLACEHOLDERS
            .iter()
            .zip(&values)
            .fold(s.to_string(), |s, (p, v)| s.replace(p, v))
    };
    let argv: Vec<String> = spec.command.iter().map(|s| expand(s)).collect();
    let lockstep = stack.run.clock == Clock::Lockstep && spec.lockstep && spec.role != Role::Plant;
    let mut cmd = Command::new(&argv[0]);
    cmd.args(&argv[1..])
        .env(shm_types::ENV_DOMAIN, domain.name())
        .env(shm_types::ENV_STACK, stack_file)
        .env(
            shm_types::ENV_LOCKSTEP,
            if lockstep { "true" } else { "false" },
        )
        .env(shm_types::ENV_PROCESS, &spec.name)
        .envs(&spec.env)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // Children never outlive the launcher, even when it is killed with SIGKILL (the direct
    // child by its parent-death signal, the rest of its group by the warden).
    xcav_runtime::die_with_parent(&mut cmd);
    process_tree::own_group(&mut cmd);
    let mut child = cmd
        .spawn()
        .with_context(|| format!("process `{}`: cannot start `{}`", spec.name, argv.join(" ")))?;
    for stream in [
        child
            .stdout
            .take()
            .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
        child
            .stderr
            .take()
            .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
    ]
    .into_iter()
    .flatten()
    {
        let name = spec.name.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stream).lines().map_while(Result::ok) {
                eprintln!("[{name}] {line}");
            }
        });
    }
    Ok(child)
}

/// Signals the process group the child leads: whatever its command started.
fn signal(child: &Child, sig: libc::c_int) {
    process_tree::signal_group(child.id(), sig);
}

/// Stops every process still running: SIGTERM, then SIGKILL after a grace period. Recorders stop
/// last so they capture the others' final messages.
fn stop_all(procs: &mut [Running], warden: &process_tree::Warden) {
    let is_recorder = |p: &Running| p.spec.command.iter().any(|c| c == "recorder");
    for pass in [false, true] {
        let deadline = Instant::now() + process_tree::STOP_GRACE;
        for p in procs
            .iter_mut()
            .filter(|p| is_recorder(p) == pass && p.exit.is_none())
        {
            signal(&p.child, libc::SIGTERM);
            // A stopped (SIGSTOP) process handles its SIGTERM only once it runs again.
            signal(&p.child, libc::SIGCONT);
        }
        for p in procs.iter_mut().filter(|p| is_recorder(p) == pass) {
            while p.exit.is_none() {
                match p.reap(false) {
                    Ok(Some(_)) => {}
                    Ok(None) if Instant::now() < deadline => {
                        std::thread::sleep(Duration::from_millis(10))
                    }
                    Ok(None) => {
                        tracing::warn!(process = %p.spec.name, "did not stop within the grace period; killing it");
                        signal(&p.child, libc::SIGKILL);
                        if let Err(e) = p.reap(true) {
                            tracing::warn!(process = %p.spec.name, "cannot reap it: {e}");
                            break;
                        }
                    }
                    Err(e) => {
                        tracing::warn!(process = %p.spec.name, "cannot reap it: {e}");
                        break;
                    }
                }
            }
        }
    }
    // What a wrapper left behind: members of a group whose leader exited, and descendants that
    // left their group, are the subreaper's children now.
    let known: Vec<u32> = procs
        .iter()
        .map(|p| p.child.id())
        .chain([warden.pid()])
        .collect();
    let orphans = process_tree::stop_orphans(&known);
    if orphans > 0 {
        tracing::warn!(
            orphans,
            "stopped processes the stack's commands left behind after their own process exited"
        );
    }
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
            match crate::report::Summary::of(rec) {
                Ok(s) => println!("{s}"),
                Err(e) => eprintln!("xcav: cannot summarise {}: {e:#}", rec.display()),
            }
        }
        println!("{table}");
    }
    Ok(code)
}

enum Outcome {
    Finished,
    Interrupted,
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

/// Every cylinder has a process publishing its commands once all are ready, unless the stack
/// names it in `plant.uncommanded`: otherwise the plant would hold it in the safe state all run
/// while the run reported success.
fn check_commanders(stack: &Stack, domain: &Domain) -> Result<()> {
    let topics = xcav_runtime::introspect::topics(domain)?;
    for c in 0..N_CYLINDERS {
        let service = command_service(c);
        let publishers = topics
            .iter()
            .find(|t| t.name == service)
            .and_then(|t| t.publishers)
            .unwrap_or(0);
        let on_purpose = stack
            .plant
            .uncommanded
            .iter()
            .any(|u| u == cylinder_name(c));
        if publishers == 0 && !on_purpose {
            bail!(
                "no process publishes `{service}`: the {} would stay in the safe state for the \
                 whole run (name it in `plant.uncommanded` if that is intended)",
                cylinder_name(c)
            );
        }
    }
    Ok(())
}

fn supervise(
    stack: &Stack,
    rt: &Runtime,
    statuses: &mut xcav_runtime::Subscriber<Status>,
    control: &mut xcav_runtime::Publisher<RunControl>,
    procs: &mut [Running],
) -> Result<Outcome> {
    // 1. Readiness: every process reports STATE_READY (matched by pid or process group, so any
    //    executable and any wrapper works; see `ready_match`).
    let deadline = Instant::now() + Duration::from_secs_f64(stack.run.ready_timeout_s);
    let mut unmatched: Vec<String> = Vec::new();
    while procs.iter().any(|p| p.ready.is_none()) {
        if rt.shutdown().requested() {
            return Ok(Outcome::Interrupted);
        }
        check_children(procs, true)?;
        if Instant::now() > deadline {
            let waiting: Vec<&str> = procs
                .iter()
                .filter(|p| p.ready.is_none())
                .map(|p| p.spec.name.as_str())
                .collect();
            let strays = if unmatched.is_empty() {
                String::new()
            } else {
                format!(
                    "; READY came from {}, which is none of the stack's processes nor in their \
                     process groups (a plant started through a wrapper that starts a new \
                     session or runs elsewhere must report role `plant`)",
                    unmatched.join(", ")
                )
            };
            bail!(
                "processes not ready after {} s (`run.ready_timeout_s`): {}{strays}",
                stack.run.ready_timeout_s,
                waiting.join(", ")
            );
        }
        while let Some(st) = statuses.recv_timeout(Duration::from_millis(20))? {
            if st.state == STATE_READY {
                match ready_match(procs, &st) {
                    Some(i) => procs[i].ready = Some(st),
                    None => {
                        let stray = format!(
                            "pid {} (role `{}`, process group {})",
                            st.pid,
                            st.role.as_str(),
                            process_tree::group_of(st.pid)
                                .map_or("unknown".to_string(), |g| g.to_string())
                        );
                        if !unmatched.contains(&stray) {
                            tracing::warn!("a READY matched no process of the stack: {stray}");
                            unmatched.push(stray);
                        }
                    }
                }
            }
        }
    }
    check_commanders(stack, rt.domain())?;
    control.publish(RunControl {
        header: Header::default(),
        command: RUN_START,
        participants: stack.lockstep_participants() as u32,
    })?;
    tracing::info!(
        processes = procs.len(),
        domain = rt.domain().name(),
        "stack running"
    );
    // 2. Supervision until the plant finishes, a critical process dies or hangs, or a signal
    //    arrives.
    let mut states = rt.polled_subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 64)?;
    let mut acks = rt.polled_subscriber::<TickDone>(TICK_DONE, ServiceQos::SHARED, 256)?;
    // In lockstep the plant drops a silent participant after the barrier timeout and runs on
    // (the contract); the watchdog looks only after that.
    let lockstep_grace = if stack.run.clock == Clock::Lockstep {
        stack.run.barrier_timeout_s
    } else {
        0.0
    };
    let mut watchdog = Watchdog::new(Duration::from_secs_f64(
        stack.run.hang_timeout_s + lockstep_grace,
    ));
    // Participants are named by their role (`TickDone::participant`, `Status::role`).
    let role_of = |p: &Running| p.ready.map(|r| r.role.as_str().to_string());
    let mut reported: Vec<String> = Vec::new();
    loop {
        if rt.shutdown().requested() {
            return Ok(Outcome::Interrupted);
        }
        if check_children(procs, false)? {
            return Ok(Outcome::Finished);
        }
        for p in procs.iter().filter(|p| p.exit.is_some()) {
            if let Some(role) = role_of(p) {
                watchdog.forget(&role);
            }
        }
        let now = Instant::now();
        while let Some(st) = statuses.try_recv()? {
            let is_plant = procs
                .iter()
                .any(|p| p.spec.role == Role::Plant && p.ready.is_some_and(|r| r.pid == st.pid));
            if is_plant && st.state == STATE_DONE {
                watchdog.finish();
            }
        }
        while let Some(st) = states.try_recv()? {
            watchdog.state(st.header.tick, now);
        }
        while let Some(a) = acks.try_recv()? {
            watchdog.ack(a.participant.as_str(), a.header.tick, now);
        }
        for hang in watchdog.check(now) {
            let (name, what) = match &hang {
                Hang::Participant {
                    name,
                    last_tick,
                    plant_tick,
                    silent,
                } => (
                    name.clone(),
                    format!(
                        "no tick acknowledged for {:.1} s (last: tick {last_tick}; the plant is at \
                         tick {plant_tick})",
                        silent.as_secs_f64()
                    ),
                ),
                Hang::Plant { last_tick, silent } => {
                    let name = procs
                        .iter()
                        .find(|p| p.spec.role == Role::Plant)
                        .map_or("plant".to_string(), |p| p.spec.name.clone());
                    (
                        name,
                        format!(
                            "no state published for {:.1} s (last: tick {last_tick}) although \
                             every participant acknowledged it",
                            silent.as_secs_f64()
                        ),
                    )
                }
            };
            if reported.contains(&name) {
                continue;
            }
            reported.push(name.clone());
            let p = procs
                .iter()
                .find(|p| p.spec.name == name || role_of(p).as_deref() == Some(name.as_str()));
            let os = p
                .and_then(|p| watchdog::os_state(p.child.id()))
                .map_or(String::new(), |s| format!("; {s}"));
            let pid = p.map_or(String::new(), |p| format!(" (pid {})", p.child.id()));
            // The process's name in the stack file (its role may differ).
            let name = p.map_or(name, |p| p.spec.name.clone());
            if p.is_none_or(|p| p.spec.critical) {
                bail!("process `{name}`{pid} stopped responding: {what}{os}");
            }
            tracing::warn!(
                "non-critical process `{name}`{pid} stopped responding: {what}{os}; the stack continues"
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The process (not yet ready) a READY status belongs to: the launcher's child itself, else
/// the one whose process group the reporter is in (a wrapper that forked), else — for a
/// reporter the launcher cannot see (a container, `sudo` with a terminal, a remote shell) — the
/// only unready plant, when the status says role `plant` (a domain has one plant).
fn ready_match(procs: &[Running], st: &Status) -> Option<usize> {
    let unready = |p: &&Running| p.ready.is_none();
    let index = |pred: &dyn Fn(&Running) -> bool| {
        procs
            .iter()
            .enumerate()
            .filter(|(_, p)| unready(p))
            .find(|(_, p)| pred(p))
            .map(|(i, _)| i)
    };
    if let Some(i) = index(&|p| p.child.id() == st.pid) {
        return Some(i);
    }
    if let Some(group) = process_tree::group_of(st.pid) {
        if let Some(i) = index(&|p| p.child.id() == group) {
            return Some(i);
        }
    }
    let plants: Vec<usize> = procs
        .iter()
        .enumerate()
        .filter(|(_, p)| p.ready.is_none() && p.spec.role == Role::Plant)
        .map(|(i, _)| i)
        .collect();
    match plants.as_slice() {
        [only] if st.role.as_str() == "plant" => Some(*only),
        _ => None,
    }
}

/// Reaps exited children. Returns true when the plant has finished successfully. A critical
/// process that exits otherwise is an error naming it.
fn check_children(procs: &mut [Running], starting: bool) -> Result<bool> {
    let mut plant_done = false;
    for p in procs.iter_mut() {
        if p.exit.is_some() {
            continue;
        }
        if let Some(st) = p
            .reap(false)
            .with_context(|| format!("waiting for `{}`", p.spec.name))?
        {
            let is_plant = p.spec.role == Role::Plant;
            if is_plant && st.success() && !starting {
                plant_done = true;
            } else if p.spec.critical {
                bail!(
                    "critical process `{}` exited ({st}){}",
                    p.spec.name,
                    if starting { " during start-up" } else { "" }
                );
            } else {
                tracing::warn!(process = %p.spec.name, %st, "non-critical process exited; the stack continues");
            }
        }
    }
    Ok(plant_done)
}

/// What each process was granted and the CPU it used, for the run summary.
struct ProcessTable {
    rows: Vec<ProcessRow>,
    /// Sum of the processes' CPU time over the longest process lifetime [% of one core].
    total_percent: f64,
}

struct ProcessRow {
    name: String,
    wait: &'static str,
    granted: String,
    refused: String,
    cpu_percent: Option<f64>,
}

/// The settings named by `bits`, with their values: policy, priority and CPUs as in `st`.
fn rt_bits(bits: u32, policy: u32, priority: u32, cpus: &[usize]) -> String {
    let mut parts = Vec::new();
    if bits & shm_types::RT_SCHED != 0 {
        let policy = xcav_stack::SchedPolicy::from_code(policy).name();
        parts.push(format!("{policy} {priority}"));
    }
    if bits & shm_types::RT_AFFINITY != 0 {
        let cpus: Vec<String> = cpus.iter().map(|c| c.to_string()).collect();
        parts.push(format!("cpus {}", cpus.join(",")));
    }
    if bits & shm_types::RT_MLOCKALL != 0 {
        parts.push("mlockall".into());
    }
    if bits & shm_types::RT_PREFAULT != 0 {
        parts.push("prefault".into());
    }
    if parts.is_empty() {
        "-".into()
    } else {
        parts.join(", ")
    }
}

impl ProcessTable {
    fn of(procs: &[Running]) -> Self {
        let mut cpu_total = Duration::ZERO;
        let mut wall = Duration::ZERO;
        let rows = procs
            .iter()
            .map(|p| {
                if let Some((cpu, w)) = p.usage {
                    cpu_total += cpu;
                    wall = wall.max(w);
                }
                // Granted: what the OS reports now; refused: what the stack asked for.
                let asked = &p.spec.realtime;
                let (wait, granted, refused) = match &p.ready {
                    Some(st) => {
                        let cpus: Vec<usize> =
                            (0..64).filter(|c| st.cpu_mask & (1u64 << c) != 0).collect();
                        (
                            xcav_stack::WaitStrategy::name_of_code(st.wait),
                            rt_bits(st.rt_granted, st.sched_policy, st.sched_priority, &cpus),
                            rt_bits(
                                st.rt_refused,
                                asked.policy.code(),
                                u32::from(asked.priority),
                                &asked.cpus,
                            ),
                        )
                    }
                    None => ("?", "?".into(), "?".into()),
                };
                ProcessRow {
                    name: p.spec.name.clone(),
                    wait,
                    granted,
                    refused,
                    cpu_percent: p
                        .usage
                        .map(|(cpu, w)| 100.0 * cpu.as_secs_f64() / w.as_secs_f64().max(1e-9)),
                }
            })
            .collect();
        Self {
            rows,
            total_percent: 100.0 * cpu_total.as_secs_f64() / wall.as_secs_f64().max(1e-9),
        }
    }
}

impl std::fmt::Display for ProcessTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "processes (CPU = user + system time from the OS over the process's lifetime, % of one core):"
        )?;
        writeln!(
            f,
            "  {:<12} {:<10} {:>6}  {:<40} refused",
            "process", "wait", "CPU %", "realtime granted"
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "  {:<12} {:<10} {:>6}  {:<40} {}",
                r.name,
                r.wait,
                r.cpu_percent.map_or("?".into(), |c| format!("{c:.1}")),
                r.granted,
                r.refused
            )?;
        }
        write!(f, "  whole stack: {:.1} % of one core", self.total_percent)
    }
}

#[cfg(test)]
mod tests {
    use super::PLACEHOLDERS;

    /// The contract's "Inputs" names every placeholder the launcher replaces.
    #[test]
    fn the_contract_names_every_placeholder() {
        let inputs = testkit::contract_section("### Inputs");
        for p in PLACEHOLDERS {
            assert!(
                inputs.contains(&format!("`{p}`")),
                "CONTRACT.md does not name {p}"
            );
        }
    }
}
