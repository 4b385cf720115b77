//! The plant swap and the plant-contract conformance check.
//!
//! `conformance` runs the unchanged stack (planner, three controllers, learner, recorder) against
//! a plant command line and checks what `shm-types/CONTRACT.md` promises. It runs against the
//! simulator, against a contract-only test plant, and against any plant you name:
//! `XCAV_PLANT_CMD="/path/to/my-plant --arg" cargo test --release --test hardware_swap`
//! (the plant must stop by itself after `XCAV_PLANT_TICKS`, default 400, ticks).

mod common;

use std::time::Duration;

use common::*;
use shm_types::{MODE_UNKNOWN, N_CYLINDERS};
use xcav_recorder::Recording;

/// Runs the stack on `plant` (TOML array items) and checks the contract; returns the recording.
fn conformance(tag: &str, plant: &str, ticks: usize) -> Recording {
    let dir = TempDir::new(tag);
    let stack = leveling_stack(&dir, "lockstep", ticks as f64 / 100.0);
    let original = std::fs::read_to_string(&stack).expect("stack");
    // Only the plant's command line changes.
    let swapped = original.replace(
        "command = [\"{xcav}\", \"plant-sim\"]",
        &format!("command = [{plant}]"),
    );
    assert!(
        swapped.contains(&format!("command = [{plant}]")),
        "the plant command is in the stack"
    );
    std::fs::write(&stack, swapped).expect("write");
    let d = domain(tag);
    let out = run_xcav(
        &["run", stack.to_str().expect("utf8"), "--domain", &d],
        Duration::from_secs(240),
    );
    assert!(
        out.status.success(),
        "stack with plant `{plant}` failed:\n{}",
        text(&out)
    );
    assert_no_processes_left(&d);
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    // 1. One state per tick, ticks counting up from 0, sampling instants increasing.
    assert_eq!(rec.states.len(), ticks, "one state per tick");
    for (k, s) in rec.states.iter().enumerate() {
        assert_eq!(s.header.tick, k as u64, "ticks count up from 0");
        assert!(
            s.s.iter().chain(&[s.dp_sys]).all(|x| x.is_finite()),
            "tick {k}: finite measurements"
        );
    }
    assert!(rec
        .states
        .windows(2)
        .all(|w| w[1].header.t_origin_ns > w[0].header.t_origin_ns));
    // 2. The stack closed the loop on it: one command per cylinder per tick.
    for c in 0..N_CYLINDERS {
        assert_eq!(
            rec.commands[c].len(),
            ticks,
            "cylinder {c}: one command per tick"
        );
    }
    // 3. Life cycle: the plant reported ready and done.
    let plant_states: Vec<u32> = rec
        .statuses
        .iter()
        .filter(|s| s.role.as_str() == "plant")
        .map(|s| s.state)
        .collect();
    assert!(
        plant_states.contains(&shm_types::STATE_DONE),
        "the plant reported STATE_DONE: {plant_states:?}"
    );
    rec
}

#[test]
fn a_contract_only_plant_runs_with_the_unchanged_stack() {
    let plant = format!(
        "{:?}, \"--ticks\", \"400\"",
        env!("CARGO_BIN_EXE_xcav-contract-plant")
    );
    let rec = conformance("hw_swap", &plant, 400);
    assert!(
        rec.states.iter().all(|s| s.mode == MODE_UNKNOWN),
        "states came from the contract plant"
    );
    assert!(
        rec.truths.is_empty(),
        "a hardware-like plant publishes no truth"
    );
}

#[test]
fn the_simulator_conforms_to_the_plant_contract() {
    conformance("sim_conf", "\"{xcav}\", \"plant-sim\"", 400);
}

#[test]
fn a_user_named_plant_conforms_to_the_plant_contract() {
    let Ok(cmd) = std::env::var("XCAV_PLANT_CMD") else {
        eprintln!("XCAV_PLANT_CMD not set: no external plant to check");
        return;
    };
    let ticks: usize = std::env::var("XCAV_PLANT_TICKS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(400);
    let items: Vec<String> = cmd.split_whitespace().map(|s| format!("{s:?}")).collect();
    conformance("user_conf", &items.join(", "), ticks);
}
