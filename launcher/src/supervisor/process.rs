//! The stack's child processes: spawned with the contract's inputs in a process group of
//! their own, reaped with their CPU time, stopped (recorders last).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use shm_types::Status;
use xcav_runtime::Domain;
use xcav_stack::{Clock, ProcessSpec, Role, Stack};

use super::decide::{decide, Decision, Event, Member, Phase};
use crate::process_tree;

pub(super) struct Running {
    pub(super) spec: ProcessSpec,
    pub(super) child: Child,
    pub(super) started: Instant,
    pub(super) exit: Option<std::process::ExitStatus>,
    /// User + system CPU time and wall time from spawn to exit, from the OS.
    pub(super) usage: Option<(Duration, Duration)>,
    /// The process's `STATE_READY` report: its wait strategy and what the OS granted it.
    pub(super) ready: Option<Status>,
}

impl Running {
    /// The process as the supervise loop's decisions see it.
    pub(super) fn member(&self) -> Member<'_> {
        Member {
            name: &self.spec.name,
            role: self.spec.role,
            critical: self.spec.critical,
        }
    }

    /// Reaps the child if it exited (`block`: waits for it), recording its exit status and the
    /// CPU time the OS accounted to it (`wait4`; std's `try_wait` does not report usage).
    pub(super) fn reap(
        &mut self,
        block: bool,
    ) -> std::io::Result<Option<std::process::ExitStatus>> {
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

/// The placeholders of a `[[process]]` command, replaced by the xcav executable, its directory
/// (where the other binaries of the build are, `xcav-bridge` among them), the resolved stack
/// file, the domain and the recording path (CONTRACT.md, "Inputs").
const PLACEHOLDERS: [&str; 5] = ["{xcav}", "{bin}", "{stack}", "{domain}", "{record}"];

pub(super) fn spawn(
    spec: &ProcessSpec,
    stack: &Stack,
    stack_file: &Path,
    domain: &Domain,
) -> Result<Child> {
    let me = std::env::current_exe().context("locating the xcav executable")?;
    let record = stack
        .record
        .path
        .clone()
        .unwrap_or_else(|| PathBuf::from("run.mcap"));
    let bin = me.parent().unwrap_or(Path::new("/"));
    let values = [
        me.display().to_string(),
        bin.display().to_string(),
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
pub(super) fn stop_all(procs: &mut [Running], warden: &process_tree::Warden) {
    let is_recorder = |p: &Running| p.spec.role == Role::Recorder;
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

/// Reaps exited children and decides on each exit ([`decide`]). Returns true when the plant
/// has finished the run; a critical process that exits otherwise is an error naming it.
pub(super) fn check_children(procs: &mut [Running], phase: Phase) -> Result<bool> {
    let mut plant_done = false;
    for p in procs.iter_mut() {
        if p.exit.is_some() {
            continue;
        }
        if let Some(st) = p
            .reap(false)
            .with_context(|| format!("waiting for `{}`", p.spec.name))?
        {
            let status = st.to_string();
            let event = Event::Exited {
                who: p.member(),
                success: st.success(),
                status: &status,
            };
            match decide(phase, &event) {
                Decision::Finished => plant_done = true,
                Decision::Fail(why) => bail!("{why}"),
                Decision::Warn(why) => tracing::warn!("{why}"),
            }
        }
    }
    Ok(plant_done)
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
