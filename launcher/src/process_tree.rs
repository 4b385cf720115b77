//! Every process a stack's command started stops with the stack, however deep it sits.
//!
//! Hardware plants are started through wrappers: start scripts, `bash -c`, `sudo`, environment
//! set-up scripts. The launcher's own child is then the wrapper, and what signals and
//! `PR_SET_PDEATHSIG` reach is the wrapper alone: the plant under it, orphaned, kept its
//! machine powered with no stack. So:
//!
//! - each command runs in a process group of its own, led by the launcher's child, and every
//!   stop signal goes to the whole group;
//! - the launcher is a child subreaper: a descendant that leaves its group and is orphaned
//!   becomes the launcher's child, which stops it with the rest ([`stop_orphans`]);
//! - a warden ([`Warden`], the hidden `xcav warden`) outlives a launcher killed by SIGKILL:
//!   it learns each group as it is spawned and, when its pipe from the launcher closes without
//!   a dismissal, stops every group (SIGTERM, then SIGKILL after the grace period) and removes
//!   the domain's files the dead processes left.
//!
//! A process is ready when its READY status comes from the launcher's child itself or from a
//! member of its group (`/proc/<pid>/stat`), or — for a plant in a container or behind `sudo`
//! with a terminal, whose pid the launcher cannot see — when it names the role only that
//! process has.

use anyhow::{Context, Result};
use std::io::{BufRead, Write};
use std::os::unix::process::CommandExt;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

/// How long a stopped group may take to exit before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(5);

/// Runs `cmd` in a new process group led by the spawned process.
pub fn own_group(cmd: &mut Command) {
    cmd.process_group(0);
}

/// Sends `sig` to every process of the group led by `leader`.
pub fn signal_group(leader: u32, sig: libc::c_int) {
    // SAFETY: kill(2) on a process group id; no memory is involved.
    unsafe { libc::kill(-(leader as libc::pid_t), sig) };
}

/// Whether any process of the group led by `leader` is still alive (zombies count until
/// reaped).
pub fn group_alive(leader: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(-(leader as libc::pid_t), 0) == 0 }
}

/// Field `n` after the command name in `/proc/<pid>/stat` (0: state, 1: ppid, 2: pgrp).
fn stat_field(pid: u32, n: usize) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // `pid (comm) state ppid pgrp …`; comm may contain spaces and parentheses.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(n)?.parse().ok()
}

/// The process group of `pid` (`None`: no such process here).
pub fn group_of(pid: u32) -> Option<u32> {
    stat_field(pid, 2)
}

/// Makes this process a child subreaper: orphaned descendants become its children.
pub fn become_subreaper() {
    // SAFETY: prctl with an integer argument.
    unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1) };
}

/// Children of this process that are not in `known` (orphans reparented to the subreaper).
fn orphans(known: &[u32]) -> Vec<u32> {
    let me = std::process::id();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| !known.contains(pid))
        .filter(|&pid| stat_field(pid, 1) == Some(me))
        .collect()
}

/// Stops and reaps every orphan the subreaper inherited (children not in `known`): SIGTERM,
/// SIGKILL after [`STOP_GRACE`]. Returns how many there were. Every child not in `known` counts,
/// so `known` must name all the launcher's own children (the stack's processes and the warden;
/// `xcav conformance` and `xcav evaluate` start nothing else while a stack runs).
pub fn stop_orphans(known: &[u32]) -> usize {
    let found = orphans(known);
    for &pid in &found {
        // SAFETY: kill(2) on our own child.
        unsafe {
            libc::kill(pid as libc::pid_t, libc::SIGTERM);
            libc::kill(pid as libc::pid_t, libc::SIGCONT);
        }
    }
    let deadline = Instant::now() + STOP_GRACE;
    let mut left = found.clone();
    while !left.is_empty() {
        left.retain(|&pid| {
            // SAFETY: reaps only this child, without blocking.
            let r =
                unsafe { libc::waitpid(pid as libc::pid_t, std::ptr::null_mut(), libc::WNOHANG) };
            r == 0
        });
        if left.is_empty() {
            break;
        }
        if Instant::now() > deadline {
            for &pid in &left {
                // SAFETY: kill(2) and a blocking reap of our own child.
                unsafe {
                    libc::kill(pid as libc::pid_t, libc::SIGKILL);
                    libc::waitpid(pid as libc::pid_t, std::ptr::null_mut(), 0);
                }
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    found.len()
}

/// Stops the groups led by `leaders`: SIGTERM (and SIGCONT, so a stopped one handles it), then
/// SIGKILL for what is left after `grace`. Waits until every group is gone or killed.
pub fn stop_groups(leaders: &[u32], grace: Duration) {
    for &l in leaders {
        signal_group(l, libc::SIGTERM);
        signal_group(l, libc::SIGCONT);
    }
    let deadline = Instant::now() + grace;
    while leaders.iter().any(|&l| group_alive(l)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    for &l in leaders.iter().filter(|&&l| group_alive(l)) {
        signal_group(l, libc::SIGKILL);
    }
}

/// The launcher's side of the warden: a process that stops the stack's groups if the launcher
/// dies without dismissing it.
pub struct Warden {
    child: Child,
    pipe: ChildStdin,
}

/// The line that tells the warden the launcher stopped everything itself.
const DISMISS: &str = "dismiss";

impl Warden {
    /// Starts `xcav warden --domain DOMAIN` (this executable).
    pub fn start(domain: &str) -> Result<Self> {
        let me = std::env::current_exe().context("locating the xcav executable")?;
        let mut cmd = Command::new(me);
        cmd.args(["warden", "--domain", domain])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        // Its own group: a Ctrl-C meant for the launcher must not take the warden with it.
        own_group(&mut cmd);
        let mut child = cmd.spawn().context("starting the warden (`xcav warden`)")?;
        let pipe = child.stdin.take().context("the warden's pipe")?;
        Ok(Warden { child, pipe })
    }

    /// The warden's pid (a child of the launcher that is none of the stack's).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Tells the warden about a new group (its leader's pid).
    pub fn watch(&mut self, leader: u32) -> Result<()> {
        writeln!(self.pipe, "{leader}").context("telling the warden about a process")
    }

    /// The launcher stopped every group itself: the warden exits without acting.
    pub fn dismiss(mut self) {
        let _ = writeln!(self.pipe, "{DISMISS}");
        drop(self.pipe);
        let _ = self.child.wait();
    }
}

/// `xcav warden`'s arguments.
#[derive(Debug, clap::Args)]
pub struct WardenArgs {
    /// The stack's domain, whose leftover files it removes after stopping the groups.
    #[arg(long)]
    pub domain: String,
}

/// The launcher's directory for a run in `domain` (the resolved stack file its processes read);
/// removed by the launcher when the run ends and by the warden when the launcher died.
pub fn run_dir(domain: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("xcav-{domain}"))
}

/// The warden: reads group leaders from stdin until it is dismissed; on end of input without a
/// dismissal (the launcher died), stops every group and cleans up the domain.
pub fn run_warden(a: WardenArgs) -> Result<()> {
    let mut leaders = Vec::new();
    for line in std::io::stdin().lock().lines() {
        let line = line.context("reading the launcher's pipe")?;
        if line == DISMISS {
            return Ok(());
        }
        leaders.push(
            line.parse::<u32>()
                .with_context(|| format!("the launcher sent `{line}`, not a pid"))?,
        );
    }
    eprintln!(
        "xcav warden: the launcher of domain `{}` died; stopping its {} process groups",
        a.domain,
        leaders.len()
    );
    stop_groups(&leaders, STOP_GRACE);
    let _ = std::fs::remove_dir_all(run_dir(&a.domain));
    let domain = xcav_runtime::Domain::new(&a.domain)?;
    let _ = domain.remove_stale_resources();
    let files = domain.remove_leftover_files();
    domain.remove_management_segment();
    eprintln!(
        "xcav warden: stopped; removed {} files of domain `{}`",
        files.len(),
        a.domain
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_contract_states_the_grace_period() {
        let contract = include_str!("../../shm-types/CONTRACT.md").replace('\n', " ");
        let grace = STOP_GRACE.as_secs();
        for phrase in [
            format!("SIGKILL after {grace} s"),
            format!("exits with 0 within {grace} s"),
        ] {
            assert!(
                contract.contains(&phrase),
                "CONTRACT.md does not say `{phrase}`"
            );
        }
    }

    #[test]
    fn group_of_reads_the_own_process_group() {
        // SAFETY: getpgrp has no preconditions.
        let own = unsafe { libc::getpgrp() } as u32;
        assert_eq!(group_of(std::process::id()), Some(own));
        assert_eq!(group_of(u32::MAX), None);
    }

    #[test]
    fn a_stopped_group_takes_its_forked_members_with_it() {
        // A wrapper that forks: the shell and its `sleep` share the group.
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "sleep 30 & sleep 30; true"]);
        own_group(&mut cmd);
        let mut child = cmd.spawn().unwrap();
        let leader = child.id();
        // Reaped as soon as it exits, as the launcher does (a zombie still counts as alive).
        let reaper = std::thread::spawn(move || child.wait());
        std::thread::sleep(Duration::from_millis(200));
        assert!(group_alive(leader));
        stop_groups(&[leader], STOP_GRACE);
        reaper.join().unwrap().unwrap();
        // The orphaned `sleep`s were reparented (to init or a subreaper) and killed too.
        let deadline = Instant::now() + Duration::from_secs(2);
        while group_alive(leader) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(!group_alive(leader), "a member of the group survived");
    }
}
