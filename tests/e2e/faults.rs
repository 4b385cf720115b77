//! Faults during realtime runs: a hung process (SIGSTOP) is found and named while the plant
//! holds the safe state, SIGKILL of each process kind stops the stack naming it, and a stack
//! killed all at once leaves nothing a new stack in the same domain trips over. The recording
//! survives them: a killed recorder's file is recovered with everything up to at most 1 s
//! before the kill, a full disk leaves a finished file, and a second run cannot write a
//! recording a live run writes.

use std::time::{Duration, Instant};

use crate::common::*;
use shm_types::{FAULT_STALE_COMMANDS, N_CYLINDERS, TICK_NONE};
use xcav_recorder::Recording;

const LONG: Duration = Duration::from_secs(240);

/// CLOCK_MONOTONIC now [ns], the clock of the recorded stamps.
fn monotonic_ns() -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut t) };
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// The recorded plant states are ticks 0, 1, 2, … and the last was sampled at most 1 s before
/// `killed_ns` (the recorder's chunks reach the disk every 0.5 s).
fn assert_recorded_until(rec: &Recording, killed_ns: u64) {
    assert!(rec
        .states
        .iter()
        .enumerate()
        .all(|(i, s)| s.header.tick == i as u64));
    let last = rec
        .states
        .last()
        .expect("states recorded")
        .header
        .t_origin_ns;
    let lost_ms = killed_ns.saturating_sub(last) as f64 / 1e6;
    eprintln!(
        "recorded up to {lost_ms:.0} ms before the kill ({} states)",
        rec.states.len()
    );
    assert!(
        lost_ms < 1000.0,
        "the last {lost_ms:.0} ms before the kill are lost"
    );
}

/// How a fault test's stack is scheduled: with its processes' realtime settings (the test holds
/// its realtime turn and asserts timing) or time-shared (supervision alone is under test).
enum Scheduling {
    Realtime,
    TimeShared,
}

/// A leveling stack on the realtime clock, scheduled as `scheduling` says, of `duration_s` in
/// its own domain, started, with every process up; `signal` goes to process `name` `after`
/// the stack runs (the plant publishes and every reader subscribes:
/// `common::wait_until_running`).
fn realtime_run_with(
    tag: &str,
    scheduling: Scheduling,
    duration_s: f64,
    name: &str,
    after: Duration,
    signal: i32,
) -> (TempDir, String, Launcher) {
    let dir = TempDir::new(tag);
    let stack = match scheduling {
        Scheduling::Realtime => leveling_stack(&dir, "realtime", duration_s),
        Scheduling::TimeShared => time_shared_stack(&dir, duration_s),
    };
    let d = domain(tag);
    let run = Launcher::start(&["run", stack.to_str().expect("utf8"), "--domain", &d]);
    wait_for_process(&d, "learner");
    let pid = wait_for_process(&d, name);
    wait_until_running(&d);
    std::thread::sleep(after);
    // SAFETY: signalling a process this test started.
    unsafe { libc::kill(pid as i32, signal) };
    (dir, d, run)
}

#[test]
fn a_stopped_controller_is_named_while_the_plant_holds_its_cylinder_safe() {
    // Its own turn and realtime settings: it counts the other cylinders' on-time commands.
    let _turn = crate::common::realtime_turn();
    let (dir, d, run) = realtime_run_with(
        "sigstop_ctrl",
        Scheduling::Realtime,
        60.0,
        "ctrl-boom",
        Duration::from_secs(3),
        libc::SIGSTOP,
    );
    let stopped = Instant::now();
    let out = run.finish(LONG);
    let log = text(&out);
    assert!(
        !out.status.success(),
        "a hung critical process fails the run:\n{log}"
    );
    assert!(
        log.contains("process `ctrl-boom`") && log.contains("stopped responding"),
        "the launcher names the hung process:\n{log}"
    );
    assert!(
        log.contains("SIGSTOP"),
        "and says what the OS reports:\n{log}"
    );
    // Found within the hang timeout (2 s) plus shutdown, long before the 60 s run ends.
    assert!(
        stopped.elapsed() < Duration::from_secs(30),
        "{:?}",
        stopped.elapsed()
    );
    assert_no_processes_left(&d);

    let rec = Recording::open(&dir.path("run.mcap")).expect("the recording is finalised");
    // The boom's commands stop at the SIGSTOP; the one after the gap came when the launcher
    // resumed it to stop it.
    let boom = &rec.commands[0];
    let gap = boom
        .windows(2)
        .position(|w| w[1].header.tick > w[0].header.tick + 1)
        .expect("a gap in the boom's commands");
    let (last, resumed) = (boom[gap].header.tick, boom[gap + 1].header.tick);
    let stale = 5; // plant.stale_ticks of the default stack
    let safe = rec
        .states
        .iter()
        .find(|s| s.header.tick > last && s.faults & FAULT_STALE_COMMANDS != 0)
        .expect("the plant flags the stale boom command");
    // The command of tick j may serve until tick j + stale; the state after that reports it.
    assert!(
        safe.header.tick <= last + stale + 2,
        "safe state at tick {} after the last boom command at {last}",
        safe.header.tick
    );
    for s in rec
        .states
        .iter()
        .filter(|s| (safe.header.tick..=resumed).contains(&s.header.tick))
    {
        assert_eq!(s.cmd_tick_applied[0], TICK_NONE, "tick {}", s.header.tick);
        assert_ne!(s.faults & FAULT_STALE_COMMANDS, 0);
    }
    // The other cylinders are still commanded on time: the plant does not wait for the hung
    // one (a late command now and then is normal on a loaded machine).
    let window = rec
        .states
        .iter()
        .filter(|s| (safe.header.tick..=resumed).contains(&s.header.tick));
    let (n, on_time) = window.fold((0, 0), |(n, ok), s| {
        (
            n + 1,
            ok + usize::from(s.cmd_tick_applied[1] + 1 == s.header.tick),
        )
    });
    assert!(
        on_time * 100 >= n * 95,
        "arm on time in {on_time} of {n} ticks"
    );
    // Detected after the hang timeout (2 s = 200 ticks), not at once and not never.
    assert!(
        (150..400).contains(&(resumed - last)),
        "the boom was silent for {} ticks",
        resumed - last
    );
}

#[test]
fn a_stopped_learner_is_reported_and_the_run_goes_on() {
    // Stopped once it has acknowledged ticks (the watchdog watches only participants that
    // did; 1 s after start was too early on a loaded machine), 5 s before the end: beyond the
    // hang timeout (2 s).
    let (dir, d, run) = realtime_run_with(
        "sigstop_learner",
        Scheduling::TimeShared,
        8.0,
        "learner",
        Duration::from_secs(3),
        libc::SIGSTOP,
    );
    let out = run.finish(LONG);
    let log = text(&out);
    assert!(
        out.status.success(),
        "a non-critical hang must not stop the stack:\n{log}"
    );
    assert!(
        log.contains("non-critical process `learner`") && log.contains("stopped responding"),
        "{log}"
    );
    assert_no_processes_left(&d);

    // What the stack did: the learner's acknowledgements stop for longer than the hang
    // timeout, the plant runs every tick and every controller commands every one of them on
    // the weights it had, none newer.
    let rec = Recording::open(&dir.path("run.mcap")).expect("the recording is finalised");
    assert_eq!(rec.states.len(), 800, "the plant ran its whole run");
    let learner: Vec<u64> = rec
        .acks
        .iter()
        .filter(|a| a.participant.as_str() == "learner")
        .map(|a| a.header.tick)
        .collect();
    let hung_at = learner.windows(2).find(|w| w[1] > w[0] + 1).map_or(
        *learner.last().expect("the learner acknowledged ticks"),
        |w| w[0],
    );
    assert!(
        hung_at + 200 < 800,
        "the learner acknowledged up to tick {hung_at}: not stopped for the hang timeout"
    );
    for c in 0..N_CYLINDERS {
        let cmds = &rec.commands[c];
        assert_eq!(cmds.len(), 800, "cylinder {c}: a command every tick");
        // Weights published before the stop may still be applied a few ticks later.
        let settled: Vec<u64> = cmds
            .iter()
            .filter(|m| (hung_at + 20..hung_at + 200).contains(&m.header.tick))
            .map(|m| m.weights_version)
            .collect();
        assert!(
            settled.windows(2).all(|w| w[0] == w[1]),
            "cylinder {c}: weights changed while the learner was stopped"
        );
    }
}

#[test]
fn a_stopped_plant_is_named() {
    let (dir, d, run) = realtime_run_with(
        "sigstop_plant",
        Scheduling::TimeShared,
        60.0,
        "plant",
        Duration::from_secs(3),
        libc::SIGSTOP,
    );
    let stopped = Instant::now();
    let out = run.finish(LONG);
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("process `plant`") && log.contains("no state published"),
        "{log}"
    );
    // Found after the hang timeout (2 s) plus shutdown, not at the run's end (60 s).
    assert!(
        stopped.elapsed() < Duration::from_secs(30),
        "{:?}",
        stopped.elapsed()
    );
    assert_no_processes_left(&d);

    // What happened: the states stop (without a gap before), every controller had answered
    // the last one before the stop and none commanded a tick the plant never published. (When
    // the launcher resumes the plant to stop it, it may publish one more state, which the
    // controllers, stopping too, may not answer.)
    let rec = Recording::open(&dir.path("run.mcap")).expect("the recording is finalised");
    let last = rec
        .states
        .last()
        .expect("states before the stop")
        .header
        .tick;
    assert!(
        (100..5000).contains(&last),
        "the plant stopped at tick {last}"
    );
    assert!(rec
        .states
        .iter()
        .enumerate()
        .all(|(i, s)| s.header.tick == i as u64));
    for c in 0..N_CYLINDERS {
        let newest = rec.commands[c].last().expect("commands").header.tick;
        assert!(
            newest == last || newest + 1 == last,
            "cylinder {c}: commanded up to tick {newest}, the last state is {last}"
        );
    }
}

#[test]
fn sigkill_of_the_plant_planner_or_recorder_stops_the_stack_naming_it() {
    // The controllers and the learner: tests/e2e/stack.rs.
    for name in ["plant", "planner", "recorder"] {
        let (dir, d, run) = realtime_run_with(
            &format!("kill_{name}"),
            Scheduling::TimeShared,
            60.0,
            name,
            Duration::from_secs(2),
            libc::SIGKILL,
        );
        let killed = monotonic_ns();
        let out = run.finish(LONG);
        let log = text(&out);
        assert!(!out.status.success(), "{name}:\n{log}");
        assert!(
            log.contains(&format!("critical process `{name}` exited")),
            "{name}: the launcher names it:\n{log}"
        );
        assert_no_processes_left(&d);
        let rec = Recording::open(&dir.path("run.mcap")).expect("a readable recording");
        assert!(rec.states.len() > 50, "{name}: {} states", rec.states.len());
        if name == "recorder" {
            // The launcher recovered what the killed recorder left.
            assert!(
                log.contains("the recorder did not finish") && log.contains("recovered"),
                "{log}"
            );
            assert!(rec.recovered.is_some());
            assert!(!dir.path("run.mcap.part").exists());
            assert_recorded_until(&rec, killed);
        } else {
            assert!(rec.recovered.is_none(), "{name}: the recorder finalised it");
        }
    }
}

/// Files of `domain` in the shared-memory and iceoryx2 directories.
fn domain_files(domain: &str) -> Vec<String> {
    let prefix = format!("xcav_{domain}_");
    let mut found = Vec::new();
    let mut stack = vec![
        std::path::PathBuf::from("/dev/shm"),
        std::path::PathBuf::from("/tmp/iceoryx2"),
    ];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(&prefix) {
                found.push(e.path().display().to_string());
            } else if e.path().is_dir() {
                stack.push(e.path());
            }
        }
    }
    found
}

/// Also: a second run cannot record to the path of the live one, the killed recorder's file is
/// recovered, and the next run keeps it.
#[test]
fn a_stack_killed_all_at_once_leaves_nothing_a_new_stack_trips_over() {
    let dir = TempDir::new("kill_all");
    let stack = time_shared_stack(&dir, 60.0);
    let d = domain("kill_all");
    let run = Launcher::start(&["run", stack.to_str().expect("utf8"), "--domain", &d]);
    wait_for_process(&d, "learner");
    let running = Instant::now();
    // A second run recording to the same path is refused before its stack starts.
    let other = domain("kill_all_second");
    let out = run_xcav(&["run", stack.to_str().unwrap(), "--domain", &other], LONG);
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("run.mcap is being recorded by a live run") && log.contains("run.mcap.part"),
        "{log}"
    );
    assert!(
        !log.contains("stack running"),
        "refused before the stack starts:\n{log}"
    );
    assert_no_processes_left(&other);
    std::thread::sleep(Duration::from_secs(3).saturating_sub(running.elapsed()));
    let mut pids = processes_in_domain(&d);
    pids.push(run.pid());
    // All at once means the launcher's warden too (which would otherwise stop what is left and
    // clean up: tests/e2e/wrappers.rs).
    let warden = live_processes(|dir| {
        std::fs::read(dir.join("cmdline")).is_ok_and(|c| {
            let args: Vec<&[u8]> = c.split(|b| *b == 0).collect();
            args.contains(&&b"warden"[..]) && args.contains(&d.as_bytes())
        })
    });
    assert_eq!(warden.len(), 1, "one warden: {warden:?}");
    pids.extend(warden);
    assert!(
        pids.len() >= 9,
        "launcher, warden and 7 processes: {pids:?}"
    );
    for pid in &pids {
        // SAFETY: signalling processes this test started.
        unsafe { libc::kill(*pid as i32, libc::SIGKILL) };
    }
    let killed = monotonic_ns();
    let _ = run.finish(LONG);
    assert_no_processes_left(&d);

    // The killed recorder's `.part`: named by the tools, recovered by `xcav recover`.
    let record = dir.path("run.mcap");
    let record = record.to_str().expect("utf8");
    let out = run_xcav(&["report", record], LONG);
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("run.mcap.part exists") && log.contains("xcav recover"),
        "{log}"
    );
    let out = run_xcav(&["recover", record], LONG);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("recovered"), "{}", text(&out));
    let recovered = Recording::open(&dir.path("run.mcap")).expect("recovered");
    assert_recorded_until(&recovered, killed);
    for tool in ["report", "latency"] {
        let out = run_xcav(&[tool, record], LONG);
        assert!(out.status.success(), "{tool}: {}", text(&out));
    }
    let report = text(&run_xcav(&["report", record], LONG));
    assert!(
        report.contains("recording recovered by xcav recover"),
        "{report}"
    );
    let left = domain_files(&d);
    assert!(
        !left.is_empty(),
        "SIGKILL leaves the dead nodes' resources behind"
    );

    // Same domain: the launcher removes the dead nodes' resources and the stack runs (in
    // lockstep: the clock is not under test, and a loaded machine cannot fail it).
    let stack = leveling_stack(&dir, "lockstep", 2.0);
    let out = run_xcav(
        &["run", stack.to_str().expect("utf8"), "--domain", &d],
        LONG,
    );
    let log = text(&out);
    assert!(
        out.status.success(),
        "a new stack in the same domain failed:\n{log}"
    );
    assert!(
        log.contains("removed stale resources of dead nodes"),
        "{log}"
    );
    assert_no_processes_left(&d);
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    assert_eq!(rec.states.len(), 200);
    // The recovered recording was not replaced: it is kept under the next number.
    assert!(
        log.contains("kept it as") && log.contains("run.1.mcap"),
        "{log}"
    );
    let kept = Recording::open(&dir.path("run.1.mcap")).expect("the recovered one");
    assert_eq!(kept.states.len(), recovered.states.len());
    assert_eq!(rec.total_drops(), Some(0));
    let after = domain_files(&d);
    assert!(
        after.is_empty(),
        "left behind after a clean run: {after:?}\n{log}"
    );
}

#[test]
fn at_its_size_limit_the_recorder_stops_recording_and_the_stack_runs_on() {
    let dir = TempDir::new("rec_limit");
    // Lockstep: the limit is in bytes, not time (20 s of plant time, a second of wall time).
    let stack = leveling_stack(&dir, "lockstep", 20.0);
    let limit = xcav_stack::MIN_RECORD_BYTES;
    let toml = std::fs::read_to_string(&stack).unwrap().replacen(
        "[record]\n",
        &format!("[record]\nmax_bytes = {limit}\n"),
        1,
    );
    assert!(toml.contains("max_bytes"));
    std::fs::write(&stack, toml).unwrap();
    let d = domain("rec_limit");
    let out = run_xcav(&["run", stack.to_str().unwrap(), "--domain", &d], LONG);
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("recording truncated at record.max_bytes"),
        "{log}"
    );
    assert!(
        log.contains("plant finished its run"),
        "the plant ran all its ticks:\n{log}"
    );
    assert_no_processes_left(&d);
    let path = dir.path("run.mcap");
    let size = std::fs::metadata(&path).unwrap().len();
    assert!(size <= limit, "{size} bytes");
    let rec = Recording::open(&path).expect("a finished, readable MCAP");
    let cut = rec.truncated.clone().expect("truncation recorded");
    assert!(cut.left_out > 0);
    assert_eq!(
        rec.total_drops(),
        Some(0),
        "drop counts still written at the end"
    );
    // The file holds the run's beginning: every tick from 0 up to the cut.
    assert!(
        rec.states.len() > 100 && rec.states.len() < 2000,
        "{}",
        rec.states.len()
    );
    assert!(rec
        .states
        .iter()
        .enumerate()
        .all(|(i, s)| s.header.tick == i as u64));
}

#[test]
fn a_full_disk_leaves_a_finished_recording_of_everything_before_it() {
    let disk = 3u64 << 20;
    let fs = testkit::Tmpfs::mount("full_disk", disk);
    let dir = TempDir::new("full_disk");
    // Lockstep, 40 s of plant time: about 5 MB of recording (0.12 MB/s) in a few seconds.
    let stack = leveling_stack(&dir, "lockstep", 40.0);
    let record = fs.path().join("full.mcap");
    let d = domain("full_disk");
    let record_arg = record.to_str().expect("utf8");
    let out = run_xcav(
        &[
            "run",
            stack.to_str().unwrap(),
            "--domain",
            &d,
            "--record",
            record_arg,
        ],
        LONG,
    );
    let log = text(&out);
    assert!(
        log.contains("plant finished its run"),
        "the stack ran on to the end:\n{log}"
    );
    assert!(log.contains("the disk is full"), "{log}");
    assert!(
        !out.status.success() && log.contains("recorder"),
        "the recorder reports the full disk at the end:\n{log}"
    );
    assert!(
        log.contains("recording truncated at a full disk"),
        "the summary says so:\n{log}"
    );
    assert_no_processes_left(&d);
    let size = std::fs::metadata(&record).expect("the recording").len();
    let rec = Recording::open(&record).expect("a finished, readable MCAP");
    let cut = rec.truncated.clone().expect("the truncation is noted");
    assert_eq!(cut.reason, xcav_recorder::TruncationReason::DiskFull);
    assert!(cut.left_out > 0);
    assert_eq!(rec.total_drops(), Some(0), "drop counts still written");
    // Everything from tick 0 up to the chunk that did not fit (1 MiB uncompressed, so at most
    // about 0.2 MiB compressed are lost, plus the reserve).
    assert!(rec
        .states
        .iter()
        .enumerate()
        .all(|(i, s)| s.header.tick == i as u64));
    eprintln!(
        "full disk: {size} of {disk} bytes, {} states, {} messages left out",
        rec.states.len(),
        cut.left_out
    );
    assert!(size > disk - (1 << 20), "{size} of {disk} bytes used");
    assert!(rec.states.len() > 500, "{} states", rec.states.len());
}
