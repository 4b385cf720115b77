//! The stack keys the contract tells a plant to honour (CONTRACT.md, "Inputs") exist in the
//! stack file as the code reads it: renaming one fails here.

use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The `run.*` and `plant.*` keys named in backticks in the Inputs section.
fn contract_keys() -> Vec<String> {
    let inputs = testkit::contract_section("### Inputs");
    let mut keys: Vec<String> = inputs
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|k| k.starts_with("run.") || k.starts_with("plant."))
        .filter(|k| {
            k.chars()
                .all(|c| c.is_ascii_lowercase() || c == '_' || c == '.')
        })
        .map(str::to_string)
        .collect();
    keys.sort();
    keys.dedup();
    keys
}

#[test]
fn every_key_the_contract_names_is_in_the_stack_file() {
    let keys = contract_keys();
    for k in [
        "run.clock",
        "run.period_ms",
        "plant.stale_ticks",
        "plant.kind",
        "plant.machine",
        "plant.simulator",
        "plant.initial",
        "plant.sensor_fault",
    ] {
        assert!(
            keys.iter().any(|c| c == k),
            "the contract no longer names {k}: {keys:?}"
        );
    }
    let mut stack =
        xcav_stack::Stack::load(&root().join("configs/leveling.toml")).expect("default stack");
    // Optional keys appear once set.
    stack.plant.initial = Some([2.0; 3]);
    stack.plant.loads.push(excavator::LoadSegment {
        start_s: 1.0,
        duration_s: None,
        resist_kn: [0.0; 3],
        payload_kg: None,
    });
    stack.plant.sensor_faults.push(xcav_stack::SensorFault {
        field: "s[0]".into(),
        from_tick: 1,
        ticks: 1,
        value: 0.0,
    });
    let value: toml::Value = toml::from_str(&stack.to_toml().expect("toml")).expect("parses");
    for key in &keys {
        let found = key
            .split('.')
            .try_fold(&value, |v, part| v.get(part))
            .is_some();
        assert!(
            found,
            "CONTRACT.md names `{key}`, which the stack file does not have"
        );
    }
}
