//! The plant swap: a plant process that is not plant-sim runs with the rest of the stack unchanged.

mod common;

use std::time::Duration;

use common::*;
use shm_types::{MODE_UNKNOWN, N_CYLINDERS};
use xcav_recorder::Recording;

#[test]
fn a_contract_only_plant_runs_with_the_unchanged_stack() {
    let dir = TempDir::new("hw_swap");
    let stack = leveling_stack(&dir, "lockstep", 30.0);
    let text = std::fs::read_to_string(&stack).expect("stack");
    // Only the plant's command line changes.
    let swapped = text.replace(
        "command = [\"{xcav}\", \"plant-sim\"]",
        &format!(
            "command = [{:?}, \"--ticks\", \"400\"]",
            env!("CARGO_BIN_EXE_xcav-contract-plant")
        ),
    );
    assert_ne!(swapped, text, "the plant command was replaced");
    std::fs::write(&stack, swapped).expect("write");
    let d = domain("hw_swap");
    let out = run_xcav(
        &["run", stack.to_str().expect("utf8"), "--domain", &d],
        Duration::from_secs(240),
    );
    assert!(
        out.status.success(),
        "stack with the contract plant failed:\n{}",
        common::text(&out)
    );
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    assert_eq!(rec.states.len(), 400);
    assert!(
        rec.states.iter().all(|s| s.mode == MODE_UNKNOWN),
        "states came from the contract plant"
    );
    assert!(
        rec.truths.is_empty(),
        "a hardware-like plant publishes no truth"
    );
    for c in 0..N_CYLINDERS {
        assert_eq!(
            rec.commands[c].len(),
            400,
            "cylinder {c}: the controllers drove it"
        );
    }
    assert_no_processes_left(&d);
}
