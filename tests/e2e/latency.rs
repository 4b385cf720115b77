//! End-to-end: wait strategies keep lockstep runs deterministic, the per-hop latency table of a
//! run is the one `xcav latency` prints for its recording, and refused realtime settings are
//! reported without stopping the stack.

use crate::common;

use std::time::Duration;

use crate::common::{leveling_stack, run_xcav, TempDir};
use xcav_latency::{LatencyReport, Unit};
use xcav_recorder::Recording;

/// The default stack with every process's `wait = { … }` line replaced by `wait`.
fn with_wait(dir: &TempDir, clock: &str, duration_s: f64, wait: &str) -> std::path::PathBuf {
    let path = leveling_stack(dir, clock, duration_s);
    let text = std::fs::read_to_string(&path).expect("stack");
    let mut replaced = 0;
    let text: Vec<String> = text
        .lines()
        .map(|l| {
            if l.starts_with("wait = {") {
                replaced += 1;
                format!("wait = {wait}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert_eq!(
        replaced, 7,
        "every process of the default stack names its wait strategy"
    );
    std::fs::write(&path, text.join("\n") + "\n").expect("write stack");
    path
}

fn run(stack: &std::path::Path, dir: &TempDir, tag: &str) -> (Recording, String) {
    let d = common::domain(tag);
    let out = run_xcav(
        &["run", stack.to_str().expect("utf-8 path"), "--domain", &d],
        Duration::from_secs(180),
    );
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{tag}: xcav run failed\nstdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    (rec, stdout)
}

/// (tick, u) of every command, per cylinder.
fn commands(rec: &Recording) -> Vec<Vec<(u64, u64)>> {
    rec.commands
        .iter()
        .map(|cs| cs.iter().map(|c| (c.header.tick, c.u.to_bits())).collect())
        .collect()
}

#[test]
fn every_wait_strategy_gives_the_same_lockstep_run() {
    // `deadline` and `after` wait on a predicted period, which lockstep has not: there they
    // are `block` (`xcav_runtime::wait`'s `lockstep_turns_deadline_and_after_into_block`), so
    // running them here ran `block` twice more. Each delivers every tick in realtime
    // (`services/runtime/tests/runtime/executor.rs`), and the default stack, which the realtime tests
    // run, uses both.
    let strategies = [
        r#"{ strategy = "block" }"#,
        r#"{ strategy = "spin", max_spin_us = 300 }"#,
        r#"{ strategy = "spin-yield", max_spin_us = 300 }"#,
    ];
    let mut reference: Option<Vec<Vec<(u64, u64)>>> = None;
    for (i, wait) in strategies.iter().enumerate() {
        let dir = TempDir::new(&format!("wait{i}"));
        let stack = with_wait(&dir, "lockstep", 8.0, wait);
        let (rec, _) = run(&stack, &dir, &format!("wait{i}"));
        assert_eq!(rec.states.len(), 800, "{wait}: one state per tick");
        let cmds = commands(&rec);
        for (c, cs) in cmds.iter().enumerate() {
            assert_eq!(cs.len(), 800, "{wait}: a command per tick for cylinder {c}");
        }
        assert!(
            rec.weights.iter().all(|w| !w.is_empty()),
            "{wait}: the learner published weights"
        );
        match &reference {
            None => reference = Some(cmds),
            Some(r) => assert!(*r == cmds, "{wait}: commands differ from the `block` run"),
        }
    }
}

#[test]
fn the_run_summary_and_xcav_latency_report_the_same_hops() {
    let dir = TempDir::new("hops");
    let stack = leveling_stack(&dir, "lockstep", 5.0);
    let (rec, stdout) = run(&stack, &dir, "hops");
    let report = LatencyReport::of(&rec);

    // Lockstep: the plant waits for every command, so no tick actuates at a fallback.
    let row = |hop: &str| report.get(hop).unwrap_or_else(|| panic!("row `{hop}`")).0;
    let states = rec.states.len() as u64;
    let s2a = row("sensor → actuator");
    assert_eq!((s2a.summary.n, s2a.summary.misses), (states - 1, 0));
    for c in ["boom", "arm", "bucket"] {
        let r = row(&format!("command {c} → plant received"));
        assert_eq!((r.summary.n, r.summary.misses), (states - 1, 0), "{c}");
        let r = row(&format!("sensor → command {c}"));
        assert_eq!((r.summary.n, r.summary.misses), (states, 0), "{c}");
        assert!(r.summary.p50_ns > 0 && r.summary.p50_ns <= r.summary.max_ns);
    }
    // Every µs hop has samples, except the period error, which only realtime runs have.
    for r in report.rows.iter().filter(|r| r.unit == Unit::Micros) {
        if r.hop == "plant period error" {
            assert_eq!(r.summary.n, 0, "lockstep has no deadlines");
        } else {
            assert!(r.summary.n > 0, "`{}` has no samples", r.hop);
        }
    }

    // `xcav latency` on the same file: the same table as the run summary, and the JSON.
    let rec_path = dir.path("run.mcap");
    let png = dir.path("cdf.png");
    let out = run_xcav(
        &[
            "latency",
            rec_path.to_str().expect("utf-8"),
            "--png",
            png.to_str().expect("utf-8"),
        ],
        Duration::from_secs(60),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(table.contains("sensor → actuator"), "{table}");
    assert!(
        stdout.contains(table.trim_end()),
        "the run summary holds the same table\nsummary:\n{stdout}\nxcav latency:\n{table}"
    );
    let png_bytes = std::fs::read(&png).expect("png written");
    assert_eq!(&png_bytes[..8], b"\x89PNG\r\n\x1a\n");
    let out = run_xcav(
        &["latency", rec_path.to_str().expect("utf-8"), "--json"],
        Duration::from_secs(60),
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(json, report.to_json());

    // `xcav report --json`: the same run as JSON, its latency the same table again.
    let out = run_xcav(
        &["report", rec_path.to_str().expect("utf-8"), "--json"],
        Duration::from_secs(60),
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("report JSON on stdout");
    assert_eq!(summary["ticks"].as_u64(), Some(states));
    assert_eq!(summary["latency"], report.to_json());
    for c in ["boom", "arm", "bucket"] {
        assert_eq!(
            summary["cylinders"][c]["commands"].as_u64(),
            Some(states),
            "{c}: {summary}"
        );
    }
}

#[test]
fn refused_realtime_settings_are_reported_and_the_stack_runs_on() {
    let _turn = crate::common::realtime_turn();
    let dir = TempDir::new("refused");
    let stack = leveling_stack(&dir, "realtime", 3.0);
    // ctrl-boom runs without CAP_SYS_NICE and CAP_IPC_LOCK (and RLIMIT_RTPRIO is 0): the OS
    // refuses its SCHED_FIFO request. setpriv is util-linux, present wherever this runs.
    assert!(
        std::path::Path::new("/usr/bin/setpriv").exists(),
        "this test needs /usr/bin/setpriv (util-linux)"
    );
    let text = std::fs::read_to_string(&stack).expect("stack").replace(
        r#"command = ["{xcav}", "controller", "--cylinder", "boom"]"#,
        r#"command = ["/usr/bin/setpriv", "--bounding-set=-sys_nice,-ipc_lock", "--", "{xcav}", "controller", "--cylinder", "boom"]"#,
    );
    assert!(
        text.contains("setpriv"),
        "the boom controller's command line was found"
    );
    std::fs::write(&stack, text).expect("write stack");
    let d = common::domain("refused");
    let out = run_xcav(
        &["run", stack.to_str().expect("utf-8"), "--domain", &d],
        Duration::from_secs(120),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    let boom = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("ctrl-boom "))
        .unwrap_or_else(|| panic!("no process row for ctrl-boom:\n{stdout}"));
    assert!(
        boom.contains("fifo 80"),
        "the refused request is listed: {boom}"
    );
    assert!(
        stderr.contains("[ctrl-boom]") && stderr.contains("realtime setting refused: SCHED_FIFO"),
        "the controller said so: {stderr}"
    );
    // It said so once, not every tick.
    assert_eq!(stderr.matches("refused: SCHED_FIFO").count(), 1, "{stderr}");
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    assert_eq!(
        rec.commands[0].len(),
        rec.states.len(),
        "the boom still got every command"
    );
}
