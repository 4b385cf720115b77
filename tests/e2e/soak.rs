//! Soak: a realtime leveling stack running for a long time keeps every process's resident
//! memory flat, loses no recorded sample, and keeps the learner's weights bounded; the
//! latency of every 1/12 of the run is printed (no timed assertions).
//!
//! Both are opt-in (length is what they test): CI runs the minute in a step of its own
//! (`.ci/run`); the hour the README reports:
//! `XCAV_SOAK_S=3600 cargo test --release --test e2e -- --ignored --nocapture soak::soak_for`.

use crate::common;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use crate::common::table_report::{self, Table};
use crate::common::*;
use shm_types::{cylinder_name, N_CYLINDERS};
use xcav_recorder::Recording;

/// Resident memory of process `pid` [KiB] (`VmRSS` of `/proc/<pid>/status`).
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// What one soak measured.
struct Soak {
    /// Per process: (seconds since start, RSS KiB) samples.
    rss: BTreeMap<String, Vec<(f64, u64)>>,
    rec: Recording,
    duration_s: f64,
    log: String,
}

fn soak(tag: &str, duration_s: f64) -> Soak {
    let dir = TempDir::new(tag);
    let stack = leveling_stack(&dir, "realtime", duration_s);
    // Enough strokes (about 10 s each) to keep the machine working the whole run.
    let strokes = (duration_s / 10.0).ceil() as usize + 1;
    let toml = std::fs::read_to_string(&stack)
        .unwrap()
        .replace("strokes = 6\n", &format!("strokes = {strokes}\n"));
    assert!(toml.contains(&format!("strokes = {strokes}\n")));
    std::fs::write(&stack, toml).unwrap();
    let d = domain(tag);
    let run = Launcher::start(&["run", stack.to_str().unwrap(), "--domain", &d]);
    let pids: Vec<(String, u32)> = common::DEFAULT_PROCESSES
        .iter()
        .map(|n| (n.to_string(), wait_for_process(&d, n)))
        .collect();
    let start = Instant::now();
    let every = Duration::from_secs_f64((duration_s / 120.0).max(0.5));
    let mut rss: BTreeMap<String, Vec<(f64, u64)>> = BTreeMap::new();
    'sampling: loop {
        for (name, pid) in &pids {
            match rss_kib(*pid) {
                Some(kib) => rss
                    .entry(name.clone())
                    .or_default()
                    .push((start.elapsed().as_secs_f64(), kib)),
                None => break 'sampling, // the stack is stopping
            }
        }
        std::thread::sleep(every);
    }
    let out = run.finish(Duration::from_secs_f64(duration_s + 240.0));
    let log = text(&out);
    assert!(out.status.success(), "soak run failed:\n{log}");
    assert_no_processes_left(&d);
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    Soak {
        rss,
        rec,
        duration_s,
        log,
    }
}

/// Median of the samples taken in `[from, to)` × duration.
fn median_rss(samples: &[(f64, u64)], duration_s: f64, from: f64, to: f64) -> u64 {
    let mut v: Vec<u64> = samples
        .iter()
        .filter(|(t, _)| *t >= from * duration_s && *t < to * duration_s)
        .map(|(_, k)| *k)
        .collect();
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

/// What a soak measured as tables (`table_report`), and what it found wrong.
struct Checked {
    tables: [(&'static str, Table); 4],
    failures: Vec<String>,
}

impl Checked {
    fn assert_passed(&self) {
        assert!(self.failures.is_empty(), "{}", self.failures.join("\n"));
    }
}

/// Checks and prints what a soak measured; `max_growth_kib` is the allowed RSS growth per
/// process between the second tenth of the run (after start-up) and its last tenth. Memory
/// growth is collected rather than asserted at once, so a failing soak still reports what it
/// measured (an hour is too long to lose).
fn check(s: &Soak, max_growth_kib: u64) -> Checked {
    let mut failures = Vec::new();
    let mut summary = Table::new(&["what", "measured"]);
    let mut memory = Table::new(&[
        "process",
        "resident, 2nd tenth (median)",
        "last tenth (median)",
        "max",
    ]);
    let mut weights = Table::new(&[
        "cylinder",
        "weight sets published",
        "largest \\|w\\|",
        "model file's largest \\|w\\|",
    ]);
    let mut windows = Table::new(&[
        "window",
        "sensor → actuator p50",
        "p99",
        "max",
        "plant period error p99",
        "max",
        "misses",
    ]);
    let ticks = s.rec.states.len() as u64;
    assert_eq!(
        ticks,
        (s.duration_s * 100.0).round() as u64,
        "every tick recorded"
    );
    assert_eq!(s.rec.total_drops(), Some(0), "recorder drops");
    summary.row(vec!["length".into(), format!("{} s", s.duration_s)]);
    summary.row(vec![
        "ticks recorded".into(),
        format!("{ticks} of {}", (s.duration_s * 100.0).round()),
    ]);
    summary.row(vec!["recorder drops".into(), "0".into()]);

    println!("resident memory [KiB]: process, 2nd tenth (median), last tenth (median), max");
    for (name, samples) in &s.rss {
        let early = median_rss(samples, s.duration_s, 0.1, 0.2);
        let late = median_rss(samples, s.duration_s, 0.9, 1.01);
        let max = samples.iter().map(|(_, k)| *k).max().unwrap_or(0);
        println!("  {name:<12} {early:>8} {late:>8} {max:>8}");
        let kib = |k: u64| format!("{k} KiB");
        memory.row(vec![name.clone(), kib(early), kib(late), kib(max)]);
        assert!(early > 0 && late > 0, "{name}: no samples");
        // The recorder's MCAP writer keeps one chunk index per chunk (two a second) for the
        // file's summary, which is written at the end: measured over an hour 1520 KiB between
        // the medians, 0.56 KiB/s; allowed 1 KiB per second of the three quarters of the run
        // between them, on top.
        let allowed = match name.as_str() {
            "recorder" => max_growth_kib + (0.75 * s.duration_s) as u64,
            _ => max_growth_kib,
        };
        if late > early + allowed {
            failures.push(format!(
                "{name}: resident memory grew from {early} KiB to {late} KiB (allowed {allowed})"
            ));
        }
    }

    // Weights stay finite and inside the controllers' acceptance bound.
    for c in 0..N_CYLINDERS {
        let w = &s.rec.weights[c];
        assert!(!w.is_empty(), "{}: the learner published", cylinder_name(c));
        let max = w
            .iter()
            .flat_map(|m| m.used().iter())
            .fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(max.is_finite());
        let model =
            lomonet::Lmn::load(&root().join(format!("models/golden/{}.json", cylinder_name(c))))
                .expect("golden model");
        let file_max = model.weights().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        println!(
            "weights {}: {} published, max |w| {max:.3} (model file {file_max:.3})",
            cylinder_name(c),
            w.len()
        );
        weights.row(vec![
            cylinder_name(c).to_string(),
            w.len().to_string(),
            format!("{max:.3}"),
            format!("{file_max:.3}"),
        ]);
        assert!(max <= xcav_controller::WEIGHT_LIMIT_FACTOR * file_max);
        let refused = s.rec.commands[c]
            .windows(2)
            .filter(|p| p[1].weights_version < p[0].weights_version)
            .count();
        assert_eq!(refused, 0, "weights versions never go back");
    }

    // Latency per twelfth of the run (5 min of the hour).
    let window = ticks / 12;
    println!("latency per {:.0} s window [µs]: sensor → actuator p50 / p99 / max, plant period error p99 / max", window as f64 / 100.0);
    for i in 0..12 {
        let part = s.rec.window(i * window..(i + 1) * window);
        let report = xcav_latency::LatencyReport::of(&part);
        let row = |hop: &str| report.get(hop).map(|(r, _)| r.summary).expect(hop);
        let (sa, pe) = (row("sensor → actuator"), row("plant period error"));
        let us = |ns: u64| ns as f64 / 1000.0;
        println!(
            "  {:>5.0} s  {:>7.1} {:>8.1} {:>9.1}   {:>7.1} {:>9.1}   misses {}",
            (i * window) as f64 / 100.0,
            us(sa.p50_ns),
            us(sa.p99_ns),
            us(sa.max_ns),
            us(pe.p99_ns),
            us(pe.max_ns),
            sa.misses + pe.misses
        );
        let from_s = (i * window) as f64 / 100.0;
        let to_s = ((i + 1) * window) as f64 / 100.0;
        let ms = |ns: u64| format!("{:.1} ms", ns as f64 / 1e6);
        let us_cell = |ns: u64| format!("{:.1} µs", us(ns));
        windows.row(vec![
            format!("{from_s:.0}–{to_s:.0} s"),
            us_cell(sa.p50_ns),
            us_cell(sa.p99_ns),
            ms(sa.max_ns),
            us_cell(pe.p99_ns),
            ms(pe.max_ns),
            (sa.misses + pe.misses).to_string(),
        ]);
    }
    let cpu = s
        .log
        .lines()
        .find(|l| l.contains("whole stack"))
        .unwrap_or("");
    println!("{cpu}");
    summary.row(vec![
        "the run's summary".into(),
        cpu.trim().replace('|', "/"),
    ]);
    Checked {
        tables: [
            ("summary", summary),
            ("memory", memory),
            ("weights", weights),
            ("windows", windows),
        ],
        failures,
    }
}

#[test]
#[ignore = "a minute long; CI runs it in its own step: cargo test --release --test e2e -- --ignored --exact soak::a_minute_of_realtime_running_keeps_memory_flat_and_loses_nothing"]
fn a_minute_of_realtime_running_keeps_memory_flat_and_loses_nothing() {
    let _turn = crate::common::realtime_turn();
    let s = soak("soak60", 60.0);
    // Measured over such a minute: 0–8 KiB, the recorder 108 KiB (chunk buffer and indexes),
    // 264 KiB on a machine loaded by parallel builds.
    check(&s, 512).assert_passed();
}

#[test]
#[ignore = "an hour long: XCAV_SOAK_S=3600 cargo test --release --test e2e -- --ignored --nocapture soak::soak_for"]
fn soak_for_xcav_soak_s_seconds() {
    let _turn = crate::common::realtime_turn();
    let duration: f64 = std::env::var("XCAV_SOAK_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3600.0);
    let s = soak("soak", duration);
    let checked = check(&s, 1024);
    // `XCAV_SOAK_REPORT=docs/reports/soak.json`: docs/reliability.md's soak tables.
    if let Some(path) = std::env::var_os("XCAV_SOAK_REPORT") {
        let measured = std::process::Command::new("date")
            .args(["-u", "+%Y-%m-%d"])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default();
        let how = format!(
            "XCAV_SOAK_S={duration} XCAV_SOAK_REPORT={} cargo test --release --test e2e -- \
             --ignored --nocapture soak::soak_for",
            std::path::Path::new(&path).display()
        );
        let named: Vec<(&str, &Table)> = checked.tables.iter().map(|(n, t)| (*n, t)).collect();
        table_report::write(
            std::path::Path::new(&path),
            &table_report::report(&measured, &how, &named),
        );
    }
    checked.assert_passed();
}
