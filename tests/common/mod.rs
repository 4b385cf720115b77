//! Shared helpers of the end-to-end tests: unique domains, stack files in temp dirs, child
//! processes that are always cleaned up.
#![allow(dead_code)]

pub mod table_report;

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The processes of the default stack (`configs/leveling.toml`), by name (= role).
pub const DEFAULT_PROCESSES: [&str; 7] = [
    "plant",
    "planner",
    "ctrl-boom",
    "ctrl-arm",
    "ctrl-bucket",
    "learner",
    "recorder",
];

/// The xcav binary under test.
pub fn xcav() -> &'static str {
    env!("CARGO_BIN_EXE_xcav")
}

/// Repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A domain no other test (or test run) uses.
pub fn domain(tag: &str) -> String {
    format!("e2e{}_{tag}", std::process::id())
}

/// A temporary directory removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("xcav-e2e-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("temp dir");
        Self(p)
    }
    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        // `XCAV_E2E_KEEP=1` keeps a test's files (recordings, stacks) to look at afterwards.
        if std::env::var_os("XCAV_E2E_KEEP").is_some() {
            eprintln!("kept {}", self.0.display());
            return;
        }
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Every test that runs a stack on the realtime clock holds this lock (a file lock, so that
/// it holds across test processes too: nextest, two test runs at once). The harness runs two
/// tests at once on this two-core machine; two realtime stacks at once (a dozen SCHED_FIFO
/// processes, three of them polling until their state is due) starve each other and every
/// SCHED_OTHER process of the test — the launcher, bridges, tools — and the tests that count
/// on-time commands fail by chance (measured in CI: 95 of 800 commands late across the bridges;
/// the arm on time in 178 of 189 ticks). A lockstep test beside a realtime one is preempted by
/// it, as the realtime processes are configured to. A test whose stack needs the realtime
/// clock but not its scheduling (supervision, signals, tools, viewers, examples) runs a
/// [`time_shared_stack`] instead and takes no turn: the turns are for what scheduling changes
/// (deadlines, latency, staleness, the deployments), and their chain bounds the suite's time.
fn realtime_lock_path() -> PathBuf {
    std::env::temp_dir().join("xcav-e2e-realtime.lock")
}

thread_local! {
    /// Whether this test's thread holds the realtime lock (checked by [`leveling_stack`]).
    static HOLDS_REALTIME: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// This test's turn to run realtime stacks, until dropped (closing the file unlocks it).
pub struct RealtimeTurn(#[allow(dead_code)] std::fs::File);

/// Waits for this test's turn to run realtime stacks (see [`realtime_lock_path`]); take it just
/// before the first realtime stack starts, not before work that needs no clock.
pub fn realtime_turn() -> RealtimeTurn {
    use std::os::fd::AsRawFd;
    let path = realtime_lock_path();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    // SAFETY: flock on a descriptor this function owns; it blocks until the lock is free.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) };
    assert_eq!(rc, 0, "flock {}", path.display());
    HOLDS_REALTIME.set(true);
    RealtimeTurn(file)
}

impl Drop for RealtimeTurn {
    fn drop(&mut self) {
        HOLDS_REALTIME.set(false);
    }
}

/// The default leveling stack rewritten for a test: absolute paths, the given clock and
/// duration, recording into `dir`. A realtime stack needs the test's [`realtime_turn`].
pub fn leveling_stack(dir: &TempDir, clock: &str, duration_s: f64) -> PathBuf {
    assert!(
        clock != "realtime" || HOLDS_REALTIME.get(),
        "a test running a realtime stack takes `common::realtime_turn()` first"
    );
    write_leveling_stack(dir, clock, duration_s)
}

/// The default leveling stack on the realtime clock with every process time-shared (its
/// `realtime` settings removed): like a lockstep stack, it yields to a realtime test's
/// processes, so it needs no [`realtime_turn`].
pub fn time_shared_stack(dir: &TempDir, duration_s: f64) -> PathBuf {
    let path = write_leveling_stack(dir, "realtime", duration_s);
    let text = std::fs::read_to_string(&path).expect("stack");
    let shared: String = text
        .lines()
        .filter(|l| !l.starts_with("realtime = "))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(
        shared.len() < text.len(),
        "the default stack has realtime settings"
    );
    std::fs::write(&path, shared).expect("write stack");
    path
}

fn write_leveling_stack(dir: &TempDir, clock: &str, duration_s: f64) -> PathBuf {
    let text =
        std::fs::read_to_string(root().join("configs/leveling.toml")).expect("default stack");
    let configs = root().join("configs");
    // The duration line, whatever the default's value.
    let text: String = text
        .lines()
        .map(|l| {
            if l.starts_with("duration_s = ") {
                format!("duration_s = {duration_s}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    assert!(text.contains(&format!("duration_s = {duration_s}\n")));
    let text = text
        .replace("clock = \"realtime\"", &format!("clock = \"{clock}\""))
        .replace("\"machines/", &format!("\"{}/machines/", configs.display()))
        .replace("\"../models/", &format!("\"{}/models/", root().display()))
        .replace(
            "\"../runs/leveling.mcap\"",
            &format!("{:?}", dir.path("run.mcap").display().to_string()),
        )
        .replace(
            "\"../runs/weights\"",
            &format!("{:?}", dir.path("weights").display().to_string()),
        );
    assert!(
        !text.contains("\"../"),
        "every relative path of the default stack is redirected"
    );
    let path = dir.path("stack.toml");
    std::fs::write(&path, text).expect("write stack");
    path
}

/// A running launcher that is killed (with its whole process group) if the test fails.
pub struct Launcher {
    pub child: Option<Child>,
}

impl Launcher {
    pub fn start(args: &[&str]) -> Self {
        Self::start_in(&root(), &[], args)
    }

    /// Starts `xcav` in directory `dir` with extra environment variables.
    pub fn start_in(
        dir: &std::path::Path,
        env: &[(&str, &std::path::Path)],
        args: &[&str],
    ) -> Self {
        let child = Command::new(xcav())
            .args(args)
            .current_dir(dir)
            .envs(env.iter().map(|(k, v)| (*k, *v)))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start xcav");
        Self { child: Some(child) }
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(|c| c.id()).unwrap_or(0)
    }

    /// Waits for the launcher with a generous timeout (it is killed if it hangs).
    pub fn finish(mut self, timeout: Duration) -> Output {
        let mut child = self.child.take().expect("running");
        let start = Instant::now();
        loop {
            if let Ok(Some(_)) = child.try_wait() {
                return child.wait_with_output().expect("output");
            }
            if start.elapsed() > timeout {
                let _ = child.kill();
                let out = child.wait_with_output().expect("output");
                panic!(
                    "xcav did not finish within {timeout:?}\nstdout:\n{}\nstderr:\n{}",
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Launcher {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Runs `xcav` to completion.
pub fn run_xcav(args: &[&str], timeout: Duration) -> Output {
    Launcher::start(args).finish(timeout)
}

/// Live processes (zombies excluded) whose `/proc/<pid>` directory satisfies `matches`.
pub fn live_processes(matches: impl Fn(&std::path::Path) -> bool) -> Vec<u32> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return found;
    };
    for e in entries.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if matches(&e.path()) {
            // Zombies already exited; only count live processes.
            let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
            if !stat.contains(") Z ") {
                found.push(pid);
            }
        }
    }
    found
}

/// Processes (other than us) whose environment names `domain`.
pub fn processes_in_domain(domain: &str) -> Vec<u32> {
    let needle = format!("XCAV_DOMAIN={domain}");
    live_processes(|dir| {
        std::fs::read(dir.join("environ"))
            .is_ok_and(|env| env.split(|b| *b == 0).any(|kv| kv == needle.as_bytes()))
    })
}

/// The pid of the stack process named `name` (its `[[process]]` name: the launcher gives each
/// child `XCAV_PROCESS=<name>`) in `domain`.
pub fn process_pid(domain: &str, name: &str) -> Option<u32> {
    let needle = format!("XCAV_PROCESS={name}");
    processes_in_domain(domain).into_iter().find(|pid| {
        std::fs::read(format!("/proc/{pid}/environ"))
            .is_ok_and(|env| env.split(|b| *b == 0).any(|kv| kv == needle.as_bytes()))
    })
}

/// Waits (up to 30 s) for the stack process named `name` to start; returns its pid.
pub fn wait_for_process(domain: &str, name: &str) -> u32 {
    let start = Instant::now();
    loop {
        if let Some(p) = process_pid(domain, name) {
            return p;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "process `{name}` never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits (up to 30 s) until the stack in `domain` runs: the plant publishes its state and the
/// six processes that read it (planner, three controllers, learner, recorder) subscribe to
/// it. Returns `xcav topics --json`'s lines from that moment. A process that is up is not yet
/// a stack that ticks: on a loaded machine the gap is seconds.
pub fn wait_until_running(domain: &str) -> Vec<serde_json::Value> {
    let started = Instant::now();
    loop {
        let out = run_xcav(
            &["topics", "--domain", domain, "--json"],
            Duration::from_secs(30),
        );
        let topics: Vec<serde_json::Value> = if out.status.success() {
            String::from_utf8_lossy(&out.stdout)
                .lines()
                .filter_map(|l| serde_json::from_str(l).ok())
                .collect()
        } else {
            Vec::new()
        };
        let running = topics.iter().any(|t| {
            t["topic"] == shm_types::PLANT_STATE
                && t["publishers"] == 1
                && t["subscribers"].as_u64().is_some_and(|n| n >= 6)
        });
        if running {
            return topics;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the stack in {domain} never ran: the plant's state has no publisher or fewer \
             than its six subscribers"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Waits until no process of `domain` is left (children exit asynchronously after the launcher).
pub fn assert_no_processes_left(domain: &str) {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(10) {
        if processes_in_domain(domain).is_empty() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!(
        "processes left behind in domain {domain}: {:?}",
        processes_in_domain(domain)
    );
}

/// Polls `done` every 20 ms until it holds; fails naming `what` after `timeout`.
pub fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Every file under `dir` (any depth) whose name starts with `prefix`.
fn files_with_prefix(dir: &std::path::Path, prefix: &str, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        if e.path().is_dir() {
            files_with_prefix(&e.path(), prefix, out);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(e.path());
        }
    }
}

/// A guard that removes what iceoryx2 keeps of domain `name` when the test ends: for a domain
/// whose processes the test starts itself (no launcher's cleanup). Bind it before the
/// processes, so that it drops after them.
pub fn removed_on_drop(name: &str) -> xcav_runtime::RemovedOnDrop {
    xcav_runtime::RemovedOnDrop(xcav_runtime::Domain::new(name).expect("domain"))
}

/// The iceoryx2 files of domain `name`, found by its prefix (a test's domains have unique names
/// that no other domain extends, so the prefix is exact here and independent of the cleanup
/// under test).
pub fn domain_files(name: &str) -> Vec<PathBuf> {
    let d = xcav_runtime::Domain::new(name).expect("domain");
    let root = d.config().global.root_path().to_string();
    let prefix = format!("xcav_{name}_");
    let mut out = Vec::new();
    files_with_prefix(std::path::Path::new("/dev/shm"), &prefix, &mut out);
    files_with_prefix(std::path::Path::new(&root), &prefix, &mut out);
    out.sort();
    out
}

pub fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A child process killed (SIGKILL) and reaped when dropped, unless stopped first.
pub struct Spawned {
    pub child: Option<Child>,
    pub what: String,
}

impl Spawned {
    /// Starts `program` with `args` and extra environment, output captured.
    pub fn start(program: &std::path::Path, args: &[&str], env: &[(&str, &str)]) -> Self {
        let child = Command::new(program)
            .args(args)
            .current_dir(root())
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("start {}: {e}", program.display()));
        Self {
            child: Some(child),
            what: program.display().to_string(),
        }
    }

    /// Sends SIGTERM and waits (up to `timeout`, then SIGKILL) for the output.
    pub fn stop(mut self, timeout: Duration) -> Output {
        let mut child = self.child.take().expect("running");
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let start = Instant::now();
        while child.try_wait().ok().flatten().is_none() {
            if start.elapsed() > timeout {
                let _ = child.kill();
                let out = child.wait_with_output().expect("output");
                panic!(
                    "{} did not stop within {timeout:?} of SIGTERM\nstderr:\n{}",
                    self.what,
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        child.wait_with_output().expect("output")
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The average publish rate `xcav hz` measures on `topic` in `domain` over one second [Hz].
pub fn hz_rate(topic: &str, domain: &str) -> f64 {
    let out = run_xcav(
        &["hz", topic, "--domain", domain, "--duration", "1"],
        Duration::from_secs(30),
    );
    assert!(out.status.success(), "{}", text(&out));
    let report = String::from_utf8_lossy(&out.stdout).into_owned();
    report
        .split("average rate ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|r| r.parse().ok())
        .unwrap_or_else(|| panic!("no rate in {report}"))
}
