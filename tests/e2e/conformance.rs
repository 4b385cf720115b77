//! `xcav conformance` end to end: the simulator passes every point in both clock modes, and the
//! kit rejects deliberately broken plants naming the point each breaks (`tests/bin/
//! contract_plant.rs`: no staleness or bad-command handling, a tick gap, no READY).

use std::time::Duration;

use crate::common::{run_xcav, text};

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
        v.extend(["--break", if mode == "gap" { "gap" } else { "ready" }]);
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
    assert!(log.contains("all 24 checks passed"), "{log}");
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
    // The launcher gives up on it after the ready timeout (the stack's 20 s, four times over).
    let (ok, log) = conformance_with(&["--ready-timeout", "4"], &broken("ready"));
    assert!(!ok, "{log}");
    assert!(
        log.contains("✗ lockstep 4. the stack runs on the plant to its end"),
        "{log}"
    );
    assert!(log.contains("✗ realtime 4. stops cleanly"), "{log}");
    assert!(
        log.contains("processes not ready after 4 s: plant"),
        "the launcher names the plant it waited for:\n{log}"
    );
}
