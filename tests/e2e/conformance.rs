//! `xcav conformance` end to end: the simulator passes every point in both clock modes, and the
//! kit rejects deliberately broken plants naming the point each breaks (`tests/bin/
//! contract_plant.rs`: no staleness or bad-command handling, a tick gap, no READY).

use std::time::Duration;

use crate::common::{self, run_xcav, text};

const TICKS: &str = "300";

/// The probe leaves the lockstep run; the plant drops it after this [s] (the stack's default,
/// 10 s, is sized for loaded machines in long runs; waiting it out proved nothing more).
const BARRIER_TIMEOUT: &str = "2";

fn conformance(plant: &[&str]) -> (bool, String) {
    conformance_with(&[], plant)
}

/// `xcav conformance` with extra kit options.
fn conformance_with(options: &[&str], plant: &[&str]) -> (bool, String) {
    let mut args = vec![
        "conformance",
        "--ticks",
        TICKS,
        "--barrier-timeout",
        BARRIER_TIMEOUT,
    ];
    args.extend_from_slice(options);
    args.push("--");
    args.extend_from_slice(plant);
    let out = run_xcav(&args, Duration::from_secs(600));
    (out.status.success(), text(&out))
}

fn broken(mode: &str) -> Vec<&'static str> {
    let mut v = vec![env!("CARGO_BIN_EXE_xcav-contract-plant"), "--ticks", TICKS];
    if !mode.is_empty() {
        v.extend([
            "--break",
            match mode {
                "gap" => "gap",
                "coast" => "coast",
                _ => "ready",
            },
        ]);
    }
    v
}

#[test]
fn the_simulator_passes_every_point_in_both_clock_modes() {
    let (ok, log) = conformance(&["{xcav}", "plant-sim"]);
    assert!(ok, "{log}");
    assert!(!log.contains('✗'), "{log}");
    // Both modes, the lockstep-only barrier points and the SIGTERM runs.
    for mode in ["lockstep", "realtime"] {
        for point in [
            "3. a cylinder without commands goes safe and is flagged",
            "3. a cylinder without commands stops moving (zero flow, not only reported safe)",
            "3. a non-finite or out-of-range command is applied as 0 and flagged",
            "3. a command for a tick not yet published is ignored and flagged",
            "4. status life cycle: STARTING, READY, DONE in order, pid, lockstep = 0",
            "4. ticks start after RUN_START",
            "4. stops cleanly (exit 0 within 5 s) on SIGTERM",
        ] {
            let line = format!("✓ {mode:<8} {point}");
            assert!(log.contains(&line), "missing `{line}`:\n{log}");
        }
    }
    assert!(log.contains("all 26 checks passed"), "{log}");
    for line in [
        "✓ lockstep 5. lockstep: a participant that leaves is dropped and flagged",
        "✓ lockstep 5. lockstep: tick k+1 only after every ack of tick k",
    ] {
        assert!(log.contains(line), "missing `{line}`:\n{log}");
    }
}

#[test]
fn a_plant_without_staleness_handling_is_rejected_at_point_3() {
    let (ok, log) = conformance(&broken(""));
    assert!(!ok, "{log}");
    assert!(
        log.contains("✗ lockstep 3.") && log.contains("✗ realtime 3."),
        "{log}"
    );
    assert!(log.contains("FAULT_STALE_COMMANDS not set"), "{log}");
    // It applies whatever comes, bad or from the future, and flags nothing.
    for mode in ["lockstep", "realtime"] {
        for point in [
            "3. a non-finite or out-of-range command is applied as 0 and flagged",
            "3. a command for a tick not yet published is ignored and flagged",
        ] {
            let line = format!("✗ {mode:<8} {point}");
            assert!(log.contains(&line), "missing `{line}`:\n{log}");
        }
    }
    // It also never reports which command it applied, nor a lost participant.
    assert!(
        log.contains("✗ lockstep 2.") && log.contains("✗ lockstep 5."),
        "{log}"
    );
}

/// A plant that reports the safe state by the book but whose cylinder coasts on at its last
/// command: the kit drives the bucket, withholds its commands and names the motion.
#[test]
fn a_plant_that_keeps_moving_after_stop_is_named_at_point_3() {
    let (ok, log) = conformance_with(&["--clock", "lockstep"], &broken("coast"));
    assert!(!ok, "{log}");
    // What it reports is right: it goes "safe" and flags it.
    let point = "✓ lockstep 3. a cylinder without commands goes safe and is flagged";
    assert!(log.contains(point), "missing `{point}`:\n{log}");
    let line = "✗ lockstep 3. a cylinder without commands stops moving (zero flow, not only \
                reported safe): the bucket cylinder kept moving after stop:";
    assert!(log.contains(line), "missing `{line}`:\n{log}");
    assert!(
        log.contains("its actuator did not go to zero flow"),
        "{log}"
    );
}

#[test]
fn a_plant_that_skips_a_tick_is_rejected_at_point_1() {
    let (ok, log) = conformance(&broken("gap"));
    assert!(!ok, "{log}");
    assert!(
        log.contains(
            "✗ lockstep 1. one state per tick, ticks from 0 without gaps: state 100 has tick 101"
        ),
        "{log}"
    );
}

#[test]
fn a_plant_that_never_reports_ready_is_rejected_at_point_4() {
    // The launcher gives up on it after the ready timeout (the stack's 20 s, four times over;
    // 2 s here: the kit waits it out in each of its four runs).
    let (ok, log) = conformance_with(&["--ready-timeout", "2"], &broken("ready"));
    assert!(!ok, "{log}");
    assert!(
        log.contains("✗ lockstep 4. the stack runs on the plant to its end"),
        "{log}"
    );
    assert!(log.contains("✗ realtime 4. stops cleanly"), "{log}");
    assert!(
        log.contains("processes not ready after 2 s (`run.ready_timeout_s`): plant"),
        "the launcher names the plant it waited for:\n{log}"
    );
}

/// The kit's report (`--json`).
fn report(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not a JSON report ({e}):\n{}", text(out)))
}

#[test]
fn no_motion_on_the_simulator_sends_only_tiny_commands_and_names_what_it_skipped() {
    let dir = common::TempDir::new("conf-no-motion");
    let keep = dir.path("kit");
    let out = run_xcav(
        &[
            "conformance",
            "--profile",
            "no-motion",
            "--period-ms",
            "20",
            "--ticks",
            TICKS,
            "--barrier-timeout",
            BARRIER_TIMEOUT,
            "--keep",
            keep.to_str().unwrap(),
            "--json",
            "--",
            "{xcav}",
            "plant-sim",
        ],
        Duration::from_secs(600),
    );
    let r = report(&out);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(r["profile"], "no-motion");
    assert_eq!(r["period_ms"], 20.0);
    let limit = r["no_motion_max_percent"].as_f64().expect("the limit");
    assert_eq!(limit, 2.0);
    // Staleness, bad values (both modes) and a participant leaving (lockstep): skipped with a
    // reason, never passed; everything else ran and passed.
    let checks = r["checks"].as_array().expect("checks");
    let skipped: Vec<String> = checks
        .iter()
        .filter(|c| c["outcome"] == "skipped")
        .map(|c| format!("{} {}. {}", c["clock"], c["point"], c["what"]).replace('"', ""))
        .collect();
    assert_eq!(
        skipped,
        [
            "lockstep 3. a cylinder without commands goes safe and is flagged",
            "lockstep 3. a cylinder without commands stops moving (zero flow, not only reported safe)",
            "lockstep 3. a non-finite or out-of-range command is applied as 0 and flagged",
            "lockstep 5. lockstep: a participant that leaves is dropped and flagged",
            "realtime 3. a cylinder without commands goes safe and is flagged",
            "realtime 3. a cylinder without commands stops moving (zero flow, not only reported safe)",
            "realtime 3. a non-finite or out-of-range command is applied as 0 and flagged",
        ],
        "{r:#}"
    );
    assert!(checks
        .iter()
        .filter(|c| c["outcome"] == "skipped")
        .all(|c| c["reason"]
            .as_str()
            .is_some_and(|r| r.contains("no-motion"))));
    assert_eq!(
        (r["passed"].as_u64(), r["failed"].as_u64()),
        (Some(19), Some(0))
    );
    assert_eq!(r["skipped"].as_u64(), Some(7));

    for mode in ["lockstep", "realtime"] {
        let rec = xcav_recorder::Recording::open(&keep.join(format!("{mode}.mcap")))
            .expect("the kept recording");
        // Every command of the run, of every cylinder: finite and tiny, of both signs.
        let u: Vec<f64> = rec.commands.iter().flatten().map(|c| c.u).collect();
        assert!(u.len() >= 3 * 299, "{mode}: {} commands", u.len());
        let biggest = u.iter().fold(0.0f64, |m, u| m.max(u.abs()));
        assert!(
            u.iter().all(|u| u.is_finite()) && biggest <= limit,
            "{mode}: |u| up to {biggest}"
        );
        assert!(u.contains(&limit) && u.contains(&-limit), "{mode}");
        // Nothing else commanded: no planner ran.
        assert!(rec.setpoints.is_empty(), "{mode}: setpoints recorded");
        // The overridden period: 20 ms of plant time per tick.
        assert!(
            rec.states
                .windows(2)
                .all(|w| (w[1].time_s - w[0].time_s - 0.020).abs() < 1e-9),
            "{mode}"
        );
    }
}

#[test]
fn a_users_stack_runs_with_its_machine_limits_and_its_plant_process() {
    let _turn = crate::common::realtime_turn();
    let dir = common::TempDir::new("conf-stack");
    // A user's stack: the leveling one on another machine file with a longer staleness limit,
    // its plant the simulator.
    let stack = common::leveling_stack(&dir, "realtime", 5.0);
    let ours = std::fs::read_to_string(&stack)
        .unwrap()
        .replace("/machines/xcav11.toml\"", "/machines/xcav12.toml\"")
        .replace("/machines/xcav11.sim.toml\"", "/machines/xcav12.sim.toml\"")
        .replace("[plant]\n", "[plant]\nstale_ticks = 8\n");
    assert!(ours.contains("/machines/xcav12.toml\"") && ours.contains("stale_ticks = 8\n"));
    assert!(ours.contains("/machines/xcav12.sim.toml\""), "{ours}");
    // Without a recorder: the kit adds its own.
    let recorder = ours.find("name = \"recorder\"").expect("a recorder");
    let from = ours[..recorder].rfind("[[process]]").unwrap();
    let to = ours[recorder..]
        .find("[[process]]")
        .map_or(ours.len(), |i| recorder + i);
    let ours = format!("{}{}", &ours[..from], &ours[to..]);
    assert!(!ours.contains("\"recorder\""), "{ours}");
    std::fs::write(&stack, ours).unwrap();
    let keep = dir.path("kit");
    let out = run_xcav(
        &[
            "conformance",
            stack.to_str().unwrap(),
            "--clock",
            "lockstep",
            "--ticks",
            "250",
            "--barrier-timeout",
            BARRIER_TIMEOUT,
            "--keep",
            keep.to_str().unwrap(),
        ],
        Duration::from_secs(600),
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let header = format!(
        "xcav conformance: {{xcav}} plant-sim (profile full, stack {}, period 10 ms)",
        stack.display()
    );
    assert!(log.contains(&header), "missing `{header}`:\n{log}");
    assert!(log.contains("all 14 checks passed\n"), "{log}");
    // The kit ran their stack, with the probe in place of the bucket's controller.
    let ran = std::fs::read_to_string(keep.join("lockstep.toml")).unwrap();
    for line in [
        "xcav12.toml\"",
        "stale_ticks = 8",
        "\"conformance-probe\"",
        "\"recorder\"",
    ] {
        assert!(ran.contains(line), "no `{line}` in the kit's stack:\n{ran}");
    }
    let rec = xcav_recorder::Recording::open(&keep.join("lockstep.mcap")).expect("recording");
    assert_eq!(rec.states.len(), 250);
}

#[test]
fn a_bad_stack_or_period_is_named_before_anything_starts() {
    let missing = common::root().join("no-such-dir/stack.toml");
    let out = run_xcav(
        &["conformance", missing.to_str().unwrap()],
        Duration::from_secs(30),
    );
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains(&format!("stack {}", missing.display())),
        "{log}"
    );
    assert!(log.contains("No such file"), "{log}");

    let out = run_xcav(
        &[
            "conformance",
            "--period-ms",
            "0.5",
            "--",
            "{xcav}",
            "plant-sim",
        ],
        Duration::from_secs(30),
    );
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("field `run.period_ms`: must be in [1, 1000]"),
        "{log}"
    );

    // The full profile runs the shipped controllers: their models are for 10 ms.
    let out = run_xcav(
        &[
            "conformance",
            "--period-ms",
            "20",
            "--",
            "{xcav}",
            "plant-sim",
        ],
        Duration::from_secs(30),
    );
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("the model was trained at 10 ms, the stack runs at 20 ms"),
        "{log}"
    );
    assert!(!log.contains('✗'), "nothing ran:\n{log}");

    // The full profile needs a bucket controller to stand in for; a collection stack has none.
    let collect = common::root().join("configs/collect.toml");
    let out = run_xcav(
        &["conformance", collect.to_str().unwrap()],
        Duration::from_secs(30),
    );
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains(&format!(
            "{}: the full profile replaces the bucket controller",
            collect.display()
        )) && log.contains("--profile no-motion"),
        "{log}"
    );

    // Neither a plant command nor a stack: nothing to check.
    let out = run_xcav(&["conformance"], Duration::from_secs(30));
    let log = text(&out);
    assert!(
        !out.status.success() && log.contains("no plant to check"),
        "{log}"
    );
}
