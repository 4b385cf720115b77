//! The wire cannot poison the loop: a simulated plant publishes NaN, absurd and jumping sensor
//! readings (`[[plant.sensor_fault]]`); the controllers hold the last plausible state or command
//! 0 and flag it, the learner refuses the readings, and the recording keeps the bad values in a
//! form that our reader, the launcher's summary, `xcav report` and the JSON schema accept.

use std::time::Duration;

use crate::common::*;
use shm_types::*;
use xcav_recorder::Recording;

const FAULTS: &str = r#"
[[plant.sensor_fault]]
field = "s[0]"
from_tick = 1000
ticks = 10
value = nan

[[plant.sensor_fault]]
field = "dp_sys"
from_tick = 1500
ticks = 10
value = 1e12

[[plant.sensor_fault]]
field = "s[1]"
from_tick = 2000
ticks = 3
value = 2.9

[[plant.sensor_fault]]
field = "p_pump"
from_tick = 2500
ticks = 5
value = inf
"#;

fn flags(rec: &Recording, c: usize, ticks: std::ops::Range<u64>) -> Vec<u32> {
    rec.commands[c]
        .iter()
        .filter(|m| ticks.contains(&m.header.tick))
        .map(|m| m.input_faults)
        .collect()
}

#[test]
fn bad_sensor_values_are_held_flagged_refused_and_recorded_readably() {
    let dir = TempDir::new("wire-faults");
    let stack = leveling_stack(&dir, "lockstep", 30.0);
    let mut toml = std::fs::read_to_string(&stack).expect("stack");
    toml.push_str(FAULTS);
    std::fs::write(&stack, toml).expect("stack");
    let d = domain("wire-faults");
    let out = run_xcav(
        &["run", stack.to_str().unwrap(), "--domain", &d],
        Duration::from_secs(240),
    );
    let log = text(&out);
    assert!(out.status.success(), "run failed:\n{log}");
    assert!(!log.contains("cannot summarise"), "{log}");
    assert!(
        log.contains("implausible input"),
        "the controllers say so:\n{log}"
    );
    assert_no_processes_left(&d);

    // Our reader reads the bad values back as they were published.
    let path = dir.path("run.mcap");
    let rec = Recording::open(&path).expect("the recording reads back");
    let state = |k: u64| {
        rec.states
            .iter()
            .find(|s| s.header.tick == k)
            .expect("state")
    };
    assert!(state(1000).s[0].is_nan());
    assert_eq!(state(1500).dp_sys, 1e12);
    assert_eq!(state(2500).p_pump, f64::INFINITY);
    assert!(state(999).s[0].is_finite() && state(1010).s[0].is_finite());

    // No command is non-finite or out of range, whatever the states said.
    for c in 0..N_CYLINDERS {
        for m in &rec.commands[c] {
            assert!(
                m.u.is_finite() && m.u.abs() <= 100.0 && m.u_ff.is_finite() && m.u_fb.is_finite(),
                "{} tick {}: u {} u_ff {} u_fb {}",
                cylinder_name(c),
                m.header.tick,
                m.u,
                m.u_ff,
                m.u_fb
            );
            assert!(m.features.iter().all(|f| f.is_finite() && f.abs() < 1e3));
        }
    }
    // Boom: NaN length for 10 ticks; held for `stale_ticks` (5), then 0.
    let boom = flags(&rec, 0, 1000..1010);
    assert_eq!(boom[..5], [INPUT_STATE_HELD; 5], "{boom:?}");
    assert_eq!(
        boom[5..],
        [INPUT_STATE_HELD | INPUT_STATE_LOST; 5],
        "{boom:?}"
    );
    for m in rec.commands[0]
        .iter()
        .filter(|m| (1005..1010).contains(&m.header.tick))
    {
        assert_eq!(m.u, 0.0);
    }
    assert_eq!(flags(&rec, 0, 1010..1011), [0], "plausible again at once");
    // The other controllers do not use the boom's length.
    assert!(flags(&rec, 1, 1000..1010).iter().all(|f| *f == 0));
    // Arm: a 3-tick jump to a length it cannot reach that fast.
    assert!(flags(&rec, 1, 2000..2003)
        .iter()
        .all(|f| *f == INPUT_STATE_HELD));
    // Δp_sys of 1e12 bar: every controller whose model reads it holds, and its command stays
    // where it was instead of jumping to the clamp.
    let mut dp_users = 0;
    for c in 0..N_CYLINDERS {
        let f = flags(&rec, c, 1500..1510);
        if f.iter().all(|f| *f == 0) {
            continue; // this model does not use dp_sys
        }
        dp_users += 1;
        assert_eq!(f[..5], [INPUT_STATE_HELD; 5], "{}: {f:?}", cylinder_name(c));
        let u = |k: u64| {
            rec.commands[c]
                .iter()
                .find(|m| m.header.tick == k)
                .unwrap()
                .u
        };
        for k in 1500..1505 {
            assert!(
                (u(k) - u(1499)).abs() < 5.0,
                "{} at tick {k}: {} after {}",
                cylinder_name(c),
                u(k),
                u(1499)
            );
        }
    }
    assert!(
        dp_users >= 1,
        "no model reads dp_sys: the check above tested nothing"
    );
    // The learner refused them: its weights stay finite.
    for c in 0..N_CYLINDERS {
        assert!(!rec.weights[c].is_empty());
        assert!(rec.weights[c]
            .iter()
            .all(|w| w.used().iter().all(|v| v.is_finite())));
    }

    // In the file, the NaN is the string "NaN", which the channel's schema allows.
    let bytes = std::fs::read(&path).unwrap();
    let mut checked = false;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != PLANT_STATE {
            continue;
        }
        let msg: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if msg["header"]["tick"] == 1000 {
            assert_eq!(msg["s"][0], "NaN", "{msg}");
            let schema: serde_json::Value =
                serde_json::from_slice(&m.channel.schema.as_ref().unwrap().data).unwrap();
            let allowed = schema.to_string();
            assert!(
                allowed.contains(r#""enum":["NaN","Infinity","-Infinity"]"#),
                "{allowed}"
            );
            checked = true;
        }
    }
    assert!(checked, "tick 1000 recorded");

    // `xcav report` reads it.
    let report = run_xcav(&["report", path.to_str().unwrap()], Duration::from_secs(60));
    assert!(report.status.success(), "{}", text(&report));
}
