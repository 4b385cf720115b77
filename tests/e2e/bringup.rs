//! Bringing up a machine the shipped models were not trained on, end to end and through the
//! hardware interface only (docs/hardware.md): the Rust example plant (`examples/rust-plant`,
//! its own hydraulics — dead bands 9 / 7 / 11 %, a 40 ms transport delay, a 60 ms valve lag,
//! per-direction speed limits) behind the plant contract; the safe excitation of
//! `examples/rust-plant/excite.toml` with `xcav collect`; `xcav train`; then leveling
//! (`examples/rust-plant/level.toml`, shortened to two strokes, one each way) without and with
//! learning. Lockstep throughout, so it runs as fast as the CPUs allow and every run is the same.
//!
//! Measured on a 2-core machine (three runs, identical to the last digit; the table of
//! docs/hardware.md, which this test checks): speed tracking boom / arm / bucket and max |height
//! error| with feedback — golden models 25.1 / 6.6 / 7.2 %, 4.5 cm; brought up, fixed 1.9 / 1.5
//! / 1.6 %, 0.3 cm; brought up, learning 3.5 / 1.4 / 1.5 %, 0.9 cm — and feed-forward only with
//! learning 4.2 / 3.1 / 3.4 %. The test takes 7–11 s.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::common::*;

/// The example plant the stacks start (the repository root is the launcher's working directory).
const PLANT: &str = "target/release/xcav-example-plant";

/// An example stack of `examples/rust-plant/` rewritten for the test: every path absolute, the
/// recording and checkpoints in `dir`, the edits applied (each must match).
fn stack(dir: &TempDir, file: &str, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let ex = root().join("examples/rust-plant");
    let mut text = std::fs::read_to_string(ex.join(file)).expect("example stack");
    let mut replace = |a: &str, b: &str| {
        assert!(text.contains(a), "{file}: no `{a}`");
        text = text.replacen(a, b, 1);
    };
    replace(
        "machine = \"machine.toml\"",
        &format!(
            "machine = {:?}",
            ex.join("machine.toml").display().to_string()
        ),
    );
    for (a, b) in edits {
        replace(a, b);
    }
    assert!(
        !text.contains("\"../"),
        "{file}: every relative path is redirected"
    );
    let path = dir.path(&format!("{name}.toml"));
    std::fs::write(&path, text).expect("write stack");
    path
}

/// Runs `xcav ARGS` from the repository root; fails with its output unless it succeeds.
fn xcav_ok(args: &[&str], timeout: Duration) -> String {
    let out = run_xcav(args, timeout);
    let log = text(&out);
    assert!(out.status.success(), "xcav {}:\n{log}", args.join(" "));
    log
}

/// What `xcav report --machine --json` says of a leveling recording: speed tracking per
/// cylinder [%] and the max |height error| [cm], from the measured lengths.
#[derive(Debug, Clone, Copy)]
struct Scores {
    tracking: [f64; 3],
    height_max_cm: f64,
}

fn scores(record: &Path) -> Scores {
    let machine = root().join("examples/rust-plant/machine.toml");
    let out = run_xcav(
        &[
            "report",
            record.to_str().unwrap(),
            "--machine",
            machine.to_str().unwrap(),
            "--json",
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", text(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a JSON summary");
    assert_eq!(v["tracking_from"], "measured lengths", "{v:#}");
    let cyl = |c: &str| {
        v["cylinders"][c]["speed_tracking_rmse_percent"]
            .as_f64()
            .unwrap_or_else(|| panic!("no speed tracking for {c}: {v:#}"))
    };
    Scores {
        tracking: [cyl("boom"), cyl("arm"), cyl("bucket")],
        height_max_cm: v["height_error"]["max_abs_cm"].as_f64().expect("height"),
    }
}

/// One leveling run of two strokes on the example plant: `models` (a folder of three model
/// files), position feedback on or off, learning on or off.
fn level(dir: &TempDir, name: &str, models: &Path, feedback: bool, learning: bool) -> Scores {
    let m = |c: &str| {
        format!(
            "{c} = {:?}",
            models.join(format!("{c}.json")).display().to_string()
        )
    };
    let gain = if feedback { "1000.0" } else { "0.0" };
    let stack = stack(
        dir,
        "level.toml",
        name,
        &[
            // Two strokes, one each way: 33.2 s of plan.
            ("duration_s = 78.0", "duration_s = 34.0"),
            ("strokes = 6", "strokes = 2"),
            (
                "feedback_gain = [1000.0, 1000.0, 1000.0]",
                &format!("feedback_gain = [{gain}, {gain}, {gain}]"),
            ),
            ("boom = \"../../runs/bringup/models/boom.json\"", &m("boom")),
            ("arm = \"../../runs/bringup/models/arm.json\"", &m("arm")),
            (
                "bucket = \"../../runs/bringup/models/bucket.json\"",
                &m("bucket"),
            ),
            ("enabled = true", &format!("enabled = {learning}")),
            (
                "checkpoint_dir = \"../../runs/bringup/weights\"",
                &format!(
                    "checkpoint_dir = {:?}\nresume = false",
                    dir.path(&format!("{name}-weights")).display().to_string()
                ),
            ),
            (
                "path = \"../../runs/bringup/level.mcap\"",
                &format!(
                    "path = {:?}",
                    dir.path(&format!("{name}.mcap")).display().to_string()
                ),
            ),
        ],
    );
    let d = domain(&format!("bringup_{name}"));
    xcav_ok(
        &["run", stack.to_str().unwrap(), "--domain", &d, "--quiet"],
        Duration::from_secs(180),
    );
    assert_no_processes_left(&d);
    let s = scores(&dir.path(&format!("{name}.mcap")));
    eprintln!("bring-up {name}: {s:?}");
    s
}

#[test]
fn a_machine_is_brought_up_through_the_hardware_interface_and_levels_within_2_cm() {
    let t0 = Instant::now();
    let built = PathBuf::from(env!("CARGO_BIN_EXE_xcav-example-plant"));
    assert_eq!(
        root().join(PLANT).canonicalize().ok(),
        built.canonicalize().ok(),
        "the example stacks start {PLANT}: run the tests with --release and the default target \
         directory"
    );
    let dir = TempDir::new("bringup");

    // 1. The safe excitation, through the command topics only.
    let record = dir.path("excite.mcap");
    let excite = stack(
        &dir,
        "excite.toml",
        "excite",
        &[(
            "path = \"../../runs/bringup/excite.mcap\"",
            &format!("path = {:?}", record.display().to_string()),
        )],
    );
    let d = domain("bringup_excite");
    let log = xcav_ok(
        &[
            "collect",
            excite.to_str().unwrap(),
            "--domain",
            &d,
            "--record",
            record.to_str().unwrap(),
            "--quiet",
        ],
        Duration::from_secs(180),
    );
    assert_no_processes_left(&d);
    assert!(
        log.contains("xcav-example-plant: 15000 ticks; valves closed"),
        "{log}"
    );
    let rec = xcav_recorder::Recording::open(&record).expect("the excitation's recording");
    assert_eq!(rec.states.len(), 15000);
    // Inside the envelope by itself: it never had to change a command (the first few ticks
    // may come before the operator's first heartbeat arrived: disabled, not a violation).
    for c in 0..3 {
        let changed: Vec<_> = rec.commands[c]
            .iter()
            .filter(|m| m.envelope & !shm_types::ENVELOPE_DISABLED != 0)
            .map(|m| (m.header.tick, m.envelope))
            .collect();
        assert!(changed.is_empty(), "cylinder {c}: {changed:?}");
        let disabled = rec.commands[c].iter().filter(|m| m.envelope != 0).count();
        assert!(disabled < 50, "cylinder {c}: {disabled} commands disabled");
        let s: Vec<f64> = rec.states.iter().map(|s| s.s[c]).collect();
        let travel =
            s.iter().cloned().fold(f64::MIN, f64::max) - s.iter().cloned().fold(f64::MAX, f64::min);
        // Measured: the bucket, the least, 0.28 m of its 0.78 m stroke.
        eprintln!("bring-up excitation: cylinder {c} travelled {travel:.3} m");
        assert!(travel > 0.2, "cylinder {c} travelled {travel} m");
    }

    // A held-out recording of the same machine: the same programme's first 60 s, another seed.
    let held_out = dir.path("held-out.mcap");
    xcav_ok(
        &[
            "collect",
            excite.to_str().unwrap(),
            "--domain",
            &d,
            "--record",
            held_out.to_str().unwrap(),
            "--seed",
            "12",
            "--duration",
            "60",
            "--quiet",
        ],
        Duration::from_secs(180),
    );
    assert_no_processes_left(&d);

    // 2. Training: dead time and dead band from the data; the plant's constant pump margin is
    //    no input. Then validation on the held-out recording.
    let models = dir.path("models");
    let log = xcav_ok(
        &[
            "train",
            record.to_str().unwrap(),
            "--out-dir",
            models.to_str().unwrap(),
            "--held-out",
            held_out.to_str().unwrap(),
        ],
        Duration::from_secs(240),
    );
    for name in ["boom", "arm", "bucket"] {
        // `boom: held out: 1566 samples, RMSE 5.36 %, R² 0.983`
        let line = log
            .lines()
            .find(|l| l.starts_with(&format!("{name}: held out: ")))
            .unwrap_or_else(|| panic!("no held-out line for {name}:\n{log}"));
        let number = |after: &str| -> f64 {
            let rest = &line[line.find(after).expect(after) + after.len()..];
            rest.split_whitespace()
                .next()
                .unwrap()
                .trim_end_matches(',')
                .parse()
                .unwrap()
        };
        // Measured: RMSE 5.4 / 3.0 / 3.6 %, R² 0.983 / 0.990 / 0.976.
        let (rmse, r2) = (number("RMSE "), number("R² "));
        assert!(rmse < 8.0 && r2 > 0.95, "{line}");
    }
    assert!(
        log.contains("boom: `dp_sys` is constant in the data (25.000): left out"),
        "{log}"
    );
    for name in ["boom", "arm", "bucket"] {
        let m = lomonet::Lmn::load(&models.join(format!("{name}.json"))).expect("model");
        let delay: usize = m.metadata()["delay_ticks"].parse().expect("delay");
        // 4 ticks of transport delay and the 60 ms valve lag: 10 ticks found (measured).
        assert!((8..=12).contains(&delay), "{name}: dead time {delay} ticks");
    }

    // 3. Leveling: the golden sample's models against the brought-up ones, fixed, with the
    //    stack's position feedback; then learning, with feedback and feed-forward only.
    let golden = level(&dir, "golden", &root().join("models/golden"), true, false);
    let fixed = level(&dir, "fixed", &models, true, false);
    let learning = level(&dir, "learning", &models, true, true);
    let feed_forward = level(&dir, "ff-learning", &models, false, true);
    for c in 0..3 {
        assert!(
            fixed.tracking[c] < golden.tracking[c],
            "cylinder {c}: brought-up {fixed:?} vs golden {golden:?}"
        );
        assert!(
            feed_forward.tracking[c] <= 5.0,
            "cylinder {c}: feed-forward tracking with learning {feed_forward:?}"
        );
    }
    assert!(
        fixed.height_max_cm < golden.height_max_cm,
        "brought-up {fixed:?} vs golden {golden:?}"
    );
    assert!(
        learning.height_max_cm < 2.0,
        "with learning and feedback: {learning:?}"
    );
    // docs/hardware.md quotes these numbers: they hold (to the rounding of a few runs).
    let guide = std::fs::read_to_string(root().join("docs/hardware.md")).expect("the guide");
    let mut differ = Vec::new();
    for (row, s, height) in [
        ("| golden sample (shipped) | no | yes |", golden, true),
        ("| brought up | no | yes |", fixed, true),
        ("| brought up | yes | yes |", learning, true),
        (
            "| brought up | yes | no (feed-forward only) |",
            feed_forward,
            false,
        ),
    ] {
        let line = guide
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("docs/hardware.md has no row `{row}`"));
        let cells: Vec<&str> = line[row.len()..].split('|').map(str::trim).collect();
        let quoted: Vec<f64> = cells[0]
            .split('%')
            .next()
            .unwrap_or_default()
            .split('/')
            .map(|x| x.trim().parse().expect("a number"))
            .collect();
        eprintln!("`{row}` measured {s:?}");
        if (0..3).any(|c| (quoted[c] - s.tracking[c]).abs() > 0.3) {
            differ.push(format!("`{row}` says {quoted:?}, measured {s:?}"));
        }
        if height {
            let h: f64 = cells[1].split_whitespace().next().unwrap().parse().unwrap();
            if (h - s.height_max_cm).abs() > 0.3 {
                differ.push(format!("`{row}` says {h} cm, measured {s:?}"));
            }
        }
    }
    assert!(
        differ.is_empty(),
        "docs/hardware.md:\n{}",
        differ.join("\n")
    );
    eprintln!("bring-up: {:.1} s", t0.elapsed().as_secs_f64());
}

/// The safe excitation refuses what would hurt the machine: an amplitude beyond the machine's
/// command limit fails before anything starts, naming the segment; a machine outside its
/// workspace (here the ground put above where the plant stands) stops the excitation at once —
/// every command 0 — and the run fails naming the violation.
#[test]
fn the_excitation_refuses_an_amplitude_beyond_the_limit_and_aborts_outside_the_workspace() {
    let dir = TempDir::new("bringup-abort");
    let record = dir.path("abort.mcap");
    let redirect = (
        "path = \"../../runs/bringup/excite.mcap\"",
        format!("path = {:?}", record.display().to_string()),
    );
    let too_much = stack(
        &dir,
        "excite.toml",
        "too-much",
        &[
            (redirect.0, &redirect.1),
            (
                "amplitude = 35.0, cylinders = [1]",
                "amplitude = 95.0, cylinders = [1]",
            ),
        ],
    );
    let out = run_xcav(
        &["check", too_much.to_str().unwrap()],
        Duration::from_secs(30),
    );
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("field `exciter.segments[1].signal.amplitude`: 95 % is beyond the machine's limits.command_max_percent (80 %"),
        "{log}"
    );

    // The machine's description with the ground 1.9 m below the boom foot: the plant starts
    // with its TCP at z = −3.1 m, below it.
    let machine = std::fs::read_to_string(root().join("examples/rust-plant/machine.toml"))
        .expect("machine.toml")
        .replace("ground_z_m = -4.2 ", "ground_z_m = -1.9 ");
    assert!(machine.contains("ground_z_m = -1.9 "));
    let machine_file = dir.path("machine.toml");
    std::fs::write(&machine_file, machine).unwrap();
    let outside = stack(&dir, "excite.toml", "outside", &[(redirect.0, &redirect.1)]);
    let text_of = std::fs::read_to_string(&outside).unwrap().replace(
        &format!(
            "{:?}",
            root()
                .join("examples/rust-plant/machine.toml")
                .display()
                .to_string()
        ),
        &format!("{:?}", machine_file.display().to_string()),
    );
    std::fs::write(&outside, text_of).unwrap();
    let d = domain("bringup_abort");
    let out = run_xcav(
        &[
            "collect",
            outside.to_str().unwrap(),
            "--domain",
            &d,
            "--quiet",
        ],
        Duration::from_secs(120),
    );
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert_no_processes_left(&d);
    for line in [
        "xcav exciter: error: excitation aborted at t = 0.00 s (tick 0, segment 1 of 9: aprbs on boom): the machine left its workspace: the TCP at z = -3.095 m is below the ground plane z = -1.900 m (workspace.ground_z_m). Every command is 0 from this tick on",
        "critical process `exciter` exited",
    ] {
        assert!(log.contains(line), "missing `{line}`:\n{log}");
    }
    // docs/hardware.md shows this very message.
    let guide = std::fs::read_to_string(root().join("docs/hardware.md")).expect("the guide");
    assert!(guide.contains("[exciter] xcav exciter: error: excitation aborted at t = 0.00 s (tick 0, segment 1 of 9: aprbs on boom): the machine left its workspace: the TCP at z = -3.095 m is below the ground plane z = -1.900 m"));
    let rec = xcav_recorder::Recording::open(&record).expect("what was recorded");
    // The exciter exits right after its zero commands of tick 0, and a publisher's samples
    // that nobody took yet may go with it: whatever was recorded is 0, and the plant (which
    // applies 0 to a cylinder without commands) never moved.
    for c in 0..3 {
        assert!(
            rec.commands[c].iter().all(|m| m.u == 0.0),
            "cylinder {c}: moved after the abort"
        );
    }
    // The plant never moved.
    assert!(rec.states.windows(2).all(|w| w[0].s == w[1].s));
}
