//! End-to-end tests of the whole stack: real processes over iceoryx2, each test in its own domain.

use crate::common;

use std::time::Duration;

use crate::common::*;
use shm_types::{FAULT_STALE_COMMANDS, N_CYLINDERS};
use xcav_recorder::Recording;

const LONG: Duration = Duration::from_secs(240);

/// Every topic of the contract is a channel with a JSON schema and JSON messages (what Foxglove
/// needs to plot any field), and every schema parses as JSON.
fn assert_foxglove_readable(path: &std::path::Path) {
    let bytes = std::fs::read(path).expect("recording");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("the file has a summary");
    let mut topics: Vec<String> = summary.channels.values().map(|c| c.topic.clone()).collect();
    topics.sort();
    let mut expected = xcav_recorder::topics();
    expected.sort();
    assert_eq!(topics, expected, "one channel per contract topic");
    for ch in summary.channels.values() {
        assert_eq!(ch.message_encoding, "json", "{}", ch.topic);
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema", "{}", ch.topic);
        let parsed: serde_json::Value =
            serde_json::from_slice(&schema.data).expect("schema is JSON");
        assert_eq!(parsed["type"], "object", "{}: an object schema", ch.topic);
        assert_eq!(
            parsed["additionalProperties"], false,
            "{}: a strict schema",
            ch.topic
        );
    }
    // Every message has exactly the schema's properties; life-cycle events are logged when
    // they were published, not when the recorder drained them.
    let mut exact_strings = 0;
    for m in mcap::MessageStream::new(&bytes).expect("messages") {
        let m = m.expect("a readable message");
        let schema = m.channel.schema.as_ref().unwrap();
        let schema: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        let msg: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON message");
        let mut keys: Vec<&String> = msg.as_object().expect("an object").keys().collect();
        let mut props: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        keys.sort();
        props.sort();
        assert_eq!(
            keys, props,
            "{}: message keys against schema",
            m.channel.topic
        );
        if m.channel.topic == shm_types::STATUS {
            assert_eq!(
                serde_json::json!(m.log_time),
                msg["header"]["t_pub_ns"],
                "status logged at its publish time"
            );
        }
        // u64 values above 2^53 (TICK_NONE) are written as decimal strings.
        if m.channel.topic.ends_with("/command") {
            if let Some(t) = msg["setpoint_tick"].as_str() {
                assert_eq!(t.parse::<u64>().unwrap(), shm_types::TICK_NONE);
                exact_strings += 1;
            }
        }
    }
    // Tick 0's commands have no setpoint yet (the planner sends tick k + 1's on tick k).
    assert!(
        exact_strings >= N_CYLINDERS,
        "TICK_NONE written as a string"
    );
}

fn lockstep_run(tag: &str, seed: u64, duration_s: f64) -> (TempDir, Recording, String) {
    let dir = TempDir::new(tag);
    let stack = leveling_stack(&dir, "lockstep", duration_s);
    let d = domain(tag);
    let seed = seed.to_string();
    let out = run_xcav(
        &[
            "run",
            stack.to_str().expect("utf8"),
            "--domain",
            &d,
            "--seed",
            &seed,
        ],
        LONG,
    );
    let log = text(&out);
    assert!(out.status.success(), "lockstep run failed:\n{log}");
    assert_no_processes_left(&d);
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    assert_foxglove_readable(&dir.path("run.mcap"));
    (dir, rec, log)
}

#[test]
fn lockstep_leveling_records_every_topic_and_delivers_new_weights() {
    let (_dir, rec, log) = lockstep_run("lockstep", 3, 20.0);
    let ticks = 2000;
    assert_eq!(rec.states.len(), ticks, "one state per tick");
    assert_eq!(rec.truths.len(), ticks, "one truth per tick");
    // Pump flow in L/min: the simulated pump delivers tens of litres a minute while leveling
    // (it was once recorded in m³/s).
    let flow_max = rec
        .truths
        .iter()
        .map(|t| t.pump_flow_lpm)
        .fold(0.0f64, f64::max);
    assert!(
        (20.0..=300.0).contains(&flow_max),
        "peak pump flow {flow_max} L/min"
    );
    // Every process's life cycle is recorded, STARTING included.
    for role in common::DEFAULT_PROCESSES {
        for state in [shm_types::STATE_STARTING, shm_types::STATE_READY] {
            assert!(
                rec.statuses
                    .iter()
                    .any(|s| s.role.as_str() == role && s.state == state),
                "{role}: no status {state} recorded"
            );
        }
    }
    assert_eq!(rec.setpoints.len(), ticks, "one setpoint per tick");
    for c in 0..N_CYLINDERS {
        assert_eq!(
            rec.commands[c].len(),
            ticks,
            "one command per tick for cylinder {c}"
        );
        assert!(rec.commands[c]
            .windows(2)
            .all(|w| w[1].header.tick == w[0].header.tick + 1));
        let newest = rec.commands[c]
            .iter()
            .map(|m| m.weights_version)
            .max()
            .unwrap_or(0);
        assert!(
            newest > 0,
            "cylinder {c}: the controllers applied learner weights (newest v{newest})"
        );
        assert!(
            !rec.weights[c].is_empty(),
            "cylinder {c}: weights were published"
        );
    }
    assert_eq!(
        rec.total_drops(),
        Some(0),
        "the recorder lost nothing in lockstep mode (and says so)"
    );
    assert!(log.contains("height error"), "summary printed:\n{log}");
    println!("{log}");
}

#[test]
fn lockstep_runs_are_deterministic_learner_included() {
    let (_a, ra, _) = lockstep_run("det_a", 11, 8.0);
    let (_b, rb, _) = lockstep_run("det_b", 11, 8.0);
    for c in 0..N_CYLINDERS {
        // The command stream without its wall-clock stamps.
        let stream = |r: &Recording| -> String {
            r.commands[c]
                .iter()
                .map(|m| {
                    let mut m = *m;
                    m.header.t_origin_ns = 0;
                    m.header.t_recv_ns = 0;
                    m.header.t_pub_ns = 0;
                    serde_json::to_string(&m).expect("json")
                })
                .collect::<Vec<_>>()
                .join("\n")
        };
        assert!(!ra.commands[c].is_empty());
        assert_eq!(
            stream(&ra),
            stream(&rb),
            "cylinder {c}: command streams differ"
        );
        let versions = |r: &Recording| {
            r.weights[c]
                .iter()
                .map(|w| (w.version, w.used().to_vec()))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            versions(&ra),
            versions(&rb),
            "cylinder {c}: learner weights differ"
        );
    }
}

/// A 3 s realtime run of the default stack, its text passed through `edit` first; the
/// recording, the log, and no process left behind.
fn realtime_run(tag: &str, edit: impl Fn(&str) -> String) -> (TempDir, Recording, String) {
    let dir = TempDir::new(tag);
    let stack = leveling_stack(&dir, "realtime", 3.0);
    let original = std::fs::read_to_string(&stack).expect("stack");
    std::fs::write(&stack, edit(&original)).expect("stack");
    let d = domain(tag);
    let out = run_xcav(
        &["run", stack.to_str().expect("utf8"), "--domain", &d],
        LONG,
    );
    let log = text(&out);
    assert!(out.status.success(), "realtime run failed:\n{log}");
    assert_no_processes_left(&d);
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    (dir, rec, log)
}

#[test]
fn realtime_run_keeps_its_deadline_grid_and_reports_what_the_recording_says() {
    let _turn = crate::common::realtime_turn();
    let (_dir, rec, log) = realtime_run("realtime", str::to_string);
    assert_eq!(rec.states.len(), 300, "3 s at 100 Hz");
    // The deadlines are computed (one period apart); what is measured is when each tick was
    // sampled (`t_origin_ns`) and which command each tick applied, and the counters the
    // plant reports must be those measurements counted.
    let period = 10_000_000u64;
    let stale_ticks = 5; // plant.stale_ticks of the default stack
    let mut lateness = Vec::new();
    let (mut overruns, mut late_commands) = (0u64, 0u64);
    for (i, s) in rec.states.iter().enumerate() {
        let k = s.header.tick;
        assert_eq!(k, i as u64, "one state per tick");
        if i > 0 {
            let prev = &rec.states[i - 1];
            assert_eq!(s.t_deadline_ns - prev.t_deadline_ns, period, "tick {k}");
            // Tick k - 1's selection, reported in state k: a command that is not for k - 1
            // is late; none at all is late only after the start-up grace.
            for t in s.cmd_tick_applied {
                assert!(t == shm_types::TICK_NONE || t < k, "tick {k}: applied {t}");
                if t != k - 1 && (t != shm_types::TICK_NONE || k > stale_ticks) {
                    late_commands += 1;
                }
            }
        }
        // No tick is sampled before its deadline; one sampled more than half a period after
        // it is a missed deadline.
        assert!(s.header.t_origin_ns >= s.t_deadline_ns, "tick {k}");
        let late = s.header.t_origin_ns - s.t_deadline_ns;
        overruns += u64::from(late > period / 2);
        lateness.push(late);
        assert_eq!(
            s.overruns, overruns,
            "tick {k}: missed deadlines as measured"
        );
        assert_eq!(
            s.late_commands, late_commands,
            "tick {k}: late commands as applied"
        );
    }
    // On the grid: absolute deadlines keep a late tick from delaying the next. A plant that
    // slept one period from each wake-up would drift by its wake-up latency every tick
    // (40–60 µs here: a median of several ms over 300 ticks). Measured median: 0.4 µs with
    // SCHED_FIFO; the bound leaves room for a loaded machine without it.
    lateness.sort_unstable();
    let median = lateness[lateness.len() / 2];
    assert!(median < 1_000_000, "median sampling lateness {median} ns");
    let last = rec.states.last().expect("states");
    println!(
        "realtime 100 Hz, 300 ticks: late commands {}, missed deadlines {}",
        last.late_commands, last.overruns
    );
    // The summary prints the recording's own counters.
    let line = log
        .lines()
        .find(|l| l.starts_with("ticks 300   late commands"))
        .unwrap_or_else(|| panic!("no summary line:\n{log}"));
    let expected = format!(
        "ticks 300   late commands {}   missed deadlines {}   recorder drops 0",
        last.late_commands, last.overruns
    );
    assert_eq!(line.trim(), expected);
}

#[test]
fn a_plant_clock_off_nominal_and_jittering_runs_on_its_own_grid_with_every_command_applied() {
    let _turn = crate::common::realtime_turn();
    // A plant whose period is 1 % long and whose sampling jitters by up to 2 ms: the
    // controllers' deadline waits follow its schedule (`xcav_runtime::schedule`, whose unit
    // tests bound the prediction), so every tick's commands still arrive in time.
    let (_dir, rec, log) = realtime_run("offclock", |original| {
        let edited = original.replacen(
            "mode = \"power\"\n",
            "mode = \"power\"\nclock_rate = 1.01\nsampling_jitter_us = 2000.0\n",
            1,
        );
        assert_ne!(edited, original, "the stack has a simulator section");
        edited
    });
    assert_eq!(rec.states.len(), 300, "3 s of ticks");
    let period = 10_000_000f64 * 1.01;
    let t0 = rec.states[0].t_deadline_ns - xcav_runtime::tick_jitter(0, 2_000_000);
    let mut applied = 0;
    for (k, s) in rec.states.iter().enumerate() {
        let k = k as u64;
        let due = t0 + (k as f64 * period) as u64 + xcav_runtime::tick_jitter(k, 2_000_000);
        assert!(
            s.t_deadline_ns.abs_diff(due) <= 1,
            "tick {k}: deadline {} vs {due}",
            s.t_deadline_ns
        );
        if k > 0 && s.cmd_tick_applied.iter().all(|t| *t == k - 1) {
            applied += 1;
        }
    }
    // Every tick after the first few (the planner's first setpoint) applied its own commands.
    assert!(
        applied >= 290,
        "{applied} of 299 ticks applied their own commands:\n{log}"
    );
}

#[test]
fn two_stacks_in_different_domains_do_not_interfere() {
    let dirs = [TempDir::new("par_a"), TempDir::new("par_b")];
    let domains = [domain("par_a"), domain("par_b")];
    let stacks: Vec<_> = dirs
        .iter()
        .map(|d| leveling_stack(d, "lockstep", 5.0))
        .collect();
    let runs: Vec<_> = (0..2)
        .map(|i| {
            Launcher::start(&[
                "run",
                stacks[i].to_str().expect("utf8"),
                "--domain",
                &domains[i],
                "--seed",
                &(i + 20).to_string(),
            ])
        })
        .collect();
    for (i, r) in runs.into_iter().enumerate() {
        let out = r.finish(LONG);
        assert!(out.status.success(), "stack {i} failed:\n{}", text(&out));
        let rec = Recording::open(&dirs[i].path("run.mcap")).expect("recording");
        assert_eq!(
            rec.states.len(),
            500,
            "stack {i}: its own 500 ticks, none of the other's"
        );
        for c in 0..N_CYLINDERS {
            assert_eq!(rec.commands[c].len(), 500, "stack {i}, cylinder {c}");
        }
    }
}

/// What a test signals while its stack runs.
enum Target {
    /// The stack process playing this role.
    Process(&'static str),
    /// The launcher itself.
    Launcher,
}

/// Starts a leveling stack on the realtime clock, time-shared (signals and supervision are
/// under test, not scheduling: no realtime turn), of `duration_s` in its own domain, waits
/// until `target` (for the launcher: the learner, the last process up) runs, lets `after`
/// pass, sends `signal` and waits for the launcher to end. Returns the test dir (with `run.mcap`), the domain and
/// the launcher's output.
fn signal_during_run(
    tag: &str,
    duration_s: f64,
    target: Target,
    after: Duration,
    signal: i32,
) -> (TempDir, String, std::process::Output) {
    let dir = TempDir::new(tag);
    let stack = time_shared_stack(&dir, duration_s);
    let d = domain(tag);
    let run = Launcher::start(&["run", stack.to_str().expect("utf8"), "--domain", &d]);
    let pid = match target {
        Target::Process(name) => wait_for_process(&d, name),
        Target::Launcher => {
            wait_for_process(&d, "learner");
            run.pid()
        }
    };
    std::thread::sleep(after);
    // SAFETY: signalling a process this test started.
    unsafe { libc::kill(pid as i32, signal) };
    let out = run.finish(LONG);
    (dir, d, out)
}

#[test]
fn killing_the_learner_leaves_the_controllers_running_on_their_last_weights() {
    // Killed after 6 s: the rollback guard publishes a cylinder's first weights only once it
    // holds 50 samples out (about 3–5 s into the run).
    let (dir, d, out) = signal_during_run(
        "kill_learner",
        9.0,
        Target::Process("learner"),
        Duration::from_secs(6),
        libc::SIGKILL,
    );
    let log = text(&out);
    assert!(
        out.status.success(),
        "a non-critical learner death must not stop the stack:\n{log}"
    );
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    assert_eq!(rec.states.len(), 900);
    for c in 0..N_CYLINDERS {
        let tail = &rec.commands[c][rec.commands[c].len().saturating_sub(100)..];
        assert!(
            tail.len() == 100,
            "cylinder {c}: commands continued to the end"
        );
        let v = tail[0].weights_version;
        assert!(
            v > 0 && tail.iter().all(|m| m.weights_version == v),
            "cylinder {c}: last weights kept (v{v})"
        );
    }
    assert_no_processes_left(&d);
}

#[test]
fn killing_a_controller_stops_the_stack_naming_it_and_a_new_stack_starts_cleanly() {
    let (dir, d, out) = signal_during_run(
        "kill_ctrl",
        30.0,
        Target::Process("ctrl-boom"),
        Duration::from_secs(2),
        libc::SIGKILL,
    );
    let log = text(&out);
    assert!(
        !out.status.success(),
        "the stack must fail when a critical process dies"
    );
    assert!(
        log.contains("ctrl-boom"),
        "the message names the dead process:\n{log}"
    );
    assert_no_processes_left(&d);
    // The recorder finalised the recording and the stack stopped soon after the boom's last
    // command (measured: 2 ticks, so before any command went stale: the stale count this test
    // printed was 0; the safe state of a silent controller is what
    // `faults::a_stopped_controller_is_named_while_the_plant_holds_its_cylinder_safe` shows).
    // Should the stop take longer, every tick from `stale_ticks` after the last command on
    // must be flagged and hold the boom safe.
    let rec = Recording::open(&dir.path("run.mcap")).expect("the recording is finalised");
    let last_cmd = rec.commands[0].last().expect("boom commands").header.tick;
    let last_state = rec.states.last().expect("states").header.tick;
    let stale_ticks = 5; // plant.stale_ticks of the default stack
    let stale: Vec<u64> = rec
        .states
        .iter()
        .filter(|s| s.faults & FAULT_STALE_COMMANDS != 0)
        .map(|s| s.header.tick)
        .collect();
    println!(
        "boom's last command at tick {last_cmd}, last state {last_state}, stale-flagged \
         states {}",
        stale.len()
    );
    assert!(
        last_state < last_cmd + 300,
        "the stack stopped {} ticks after the controller died",
        last_state - last_cmd
    );
    // The command of tick j may serve until tick j + stale_ticks; the state after that
    // reports it missing.
    let expected: Vec<u64> = (last_cmd + stale_ticks + 2..=last_state).collect();
    assert!(
        stale.ends_with(&expected),
        "stale-flagged states {stale:?}, expected every tick from {} to {last_state}",
        last_cmd + stale_ticks + 2
    );
    for s in rec
        .states
        .iter()
        .filter(|s| expected.contains(&s.header.tick))
    {
        assert_eq!(
            s.cmd_tick_applied[0],
            shm_types::TICK_NONE,
            "tick {}",
            s.header.tick
        );
    }
    // Same domain again: stale resources of the killed node are cleaned, the stack runs.
    let stack = leveling_stack(&dir, "lockstep", 2.0);
    let out = run_xcav(
        &["run", stack.to_str().expect("utf8"), "--domain", &d],
        LONG,
    );
    assert!(
        out.status.success(),
        "a new stack in the same domain failed:\n{}",
        text(&out)
    );
    assert_no_processes_left(&d);
}

fn expect_refused(tag: &str, edit: impl Fn(&str) -> String, must_name: &[&str]) {
    let dir = TempDir::new(tag);
    let stack = leveling_stack(&dir, "lockstep", 2.0);
    let text0 = std::fs::read_to_string(&stack).expect("stack");
    std::fs::write(&stack, edit(&text0)).expect("write");
    let d = domain(tag);
    let out = run_xcav(
        &["run", stack.to_str().expect("utf8"), "--domain", &d],
        LONG,
    );
    let log = text(&out);
    assert!(
        !out.status.success(),
        "{tag}: a bad stack must be refused:\n{log}"
    );
    for n in must_name {
        assert!(log.contains(n), "{tag}: the error names `{n}`:\n{log}");
    }
    assert_no_processes_left(&d);
    // Nor the run's directory (the resolved stack file).
    let run_dir = std::env::temp_dir().join(format!("xcav-{d}"));
    assert!(!run_dir.exists(), "{tag}: {} left", run_dir.display());
}

#[test]
fn bad_stack_files_are_refused_with_the_file_and_field_named() {
    expect_refused(
        "unknown_field",
        |t| t.replacen("[run]", "[run]\nspeed_of_light = 3", 1),
        &["stack.toml", "speed_of_light"],
    );
    expect_refused(
        "missing_model",
        |t| t.replace("golden/arm.json", "golden/nope.json"),
        &["controller.models.arm", "nope.json"],
    );
    expect_refused(
        "wrong_cylinder",
        |t| t.replace("golden/bucket.json", "golden/arm.json"),
        &["controller.models.bucket", "cylinder"],
    );
    let dir = TempDir::new("nan_src");
    let model = std::fs::read_to_string(root().join("models/golden/boom.json")).expect("model");
    // serde_json writes a NaN weight as `null`: that is what a NaN in a model file looks like.
    let mut json: serde_json::Value = serde_json::from_str(&model).expect("model is JSON");
    json["weights"]["values"][0][0] = serde_json::Value::Null;
    let broken = serde_json::to_string_pretty(&json).expect("json");
    let nan_model = dir.path("boom_nan.json");
    std::fs::write(&nan_model, broken).expect("write");
    let p = nan_model.display().to_string();
    expect_refused(
        "nan_model",
        move |t| t.replace(&format!("{}/models/golden/boom.json", root().display()), &p),
        &["controller.models.boom"],
    );
}

#[test]
fn children_never_outlive_a_sigkilled_launcher() {
    let (_dir, d, out) = signal_during_run(
        "sigkill",
        60.0,
        Target::Launcher,
        Duration::from_millis(500),
        libc::SIGKILL,
    );
    assert!(!out.status.success());
    assert_no_processes_left(&d);
    // The warden removed the run's directory too.
    let run_dir = std::env::temp_dir().join(format!("xcav-{d}"));
    common::wait_for("the run's directory to go", Duration::from_secs(10), || {
        !run_dir.exists()
    });
}

#[test]
fn sigint_stops_the_stack_cleanly_and_finalises_the_recording() {
    let (dir, d, out) = signal_during_run(
        "sigint",
        60.0,
        Target::Launcher,
        Duration::from_secs(2),
        libc::SIGINT,
    );
    assert_eq!(
        out.status.code(),
        Some(130),
        "interrupted runs exit 130:\n{}",
        text(&out)
    );
    assert_no_processes_left(&d);
    let rec = Recording::open(&dir.path("run.mcap")).expect("the recording was finalised");
    assert!(
        rec.states.len() > 50 && rec.states.len() < 6000,
        "{} states",
        rec.states.len()
    );
}

#[test]
fn a_restarted_stack_resumes_the_learned_calibration() {
    let dir = TempDir::new("resume");
    let stack = leveling_stack(&dir, "lockstep", 12.0);
    let d = domain("resume");
    let out = run_xcav(
        &[
            "run",
            stack.to_str().expect("utf8"),
            "--domain",
            &d,
            "--quiet",
        ],
        LONG,
    );
    assert!(out.status.success(), "first run failed:\n{}", text(&out));
    for c in ["boom", "arm", "bucket"] {
        let w = lomonet::WeightsFile::load(&dir.path("weights").join(format!("{c}.weights.json")))
            .expect("checkpoint written");
        assert!(w.updates > 0, "{c}: the checkpoint holds adapted weights");
    }
    // Not quiet: the resume is an INFO line of the learner's log.
    let out = run_xcav(
        &["run", stack.to_str().expect("utf8"), "--domain", &d],
        LONG,
    );
    let log = text(&out);
    assert!(out.status.success(), "second run failed:\n{log}");
    assert_eq!(
        log.matches("resumed from checkpoint").count(),
        3,
        "all three cylinders resumed:\n{log}"
    );
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    for c in 0..N_CYLINDERS {
        // The resumed weights are published on the first tick and used from the second.
        assert!(
            rec.commands[c][1].weights_version > 0,
            "cylinder {c} starts calibrated"
        );
    }
}

#[test]
fn a_stack_without_a_controller_for_a_cylinder_is_refused_unless_it_says_so() {
    let dir = TempDir::new("no-bucket");
    let stack = leveling_stack(&dir, "lockstep", 2.0);
    let toml = std::fs::read_to_string(&stack).unwrap();
    // Drop the bucket controller's [[process]] entry.
    let start = toml.find("name = \"ctrl-bucket\"").expect("ctrl-bucket");
    let block_start = toml[..start].rfind("[[process]]").unwrap();
    let block_end = toml[start..]
        .find("[[process]]")
        .map_or(toml.len(), |i| start + i);
    let without = format!("{}{}", &toml[..block_start], &toml[block_end..]);
    std::fs::write(&stack, &without).unwrap();
    let d = domain("no_bucket");
    let out = run_xcav(
        &["run", stack.to_str().unwrap(), "--domain", &d, "--quiet"],
        LONG,
    );
    let log = text(&out);
    assert!(!out.status.success(), "refused:\n{log}");
    assert!(
        log.contains("no process publishes `xcav/ctrl/bucket/command`")
            && log.contains("plant.uncommanded"),
        "{log}"
    );
    assert_no_processes_left(&d);
    // Said explicitly: the run goes ahead, the bucket held safe (and flagged stale).
    let explicit = without.replacen("[plant]\n", "[plant]\nuncommanded = [\"bucket\"]\n", 1);
    assert!(explicit.contains("uncommanded"));
    std::fs::write(&stack, explicit).unwrap();
    let out = run_xcav(
        &["run", stack.to_str().unwrap(), "--domain", &d, "--quiet"],
        LONG,
    );
    assert!(out.status.success(), "{}", text(&out));
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    assert!(rec.commands[2].is_empty());
    assert!(rec
        .states
        .iter()
        .skip(10)
        .all(|s| s.faults & FAULT_STALE_COMMANDS != 0
            && s.cmd_tick_applied[2] == shm_types::TICK_NONE));
    assert_no_processes_left(&d);
}
