//! Readings outside the machine's sensor ranges, ticks that go backwards and commands no
//! plant applies are never learned from; whatever arrives, the weights stay finite.

use crate::common;
use crate::common::command;
use lomonet::RlsConfig;
use proptest::prelude::*;
use xcav_learner::{CylinderLearner, Gate};

fn learner() -> CylinderLearner {
    let ranges = excavator::SensorRanges::of(&excavator::MachineDescription::default_machine());
    CylinderLearner::new(
        1,
        common::sweep_model(),
        RlsConfig::default(),
        0.01,
        ranges,
        true,
        false,
    )
    .expect("learner")
}

/// Learns for 50 ticks from a steadily moving arm; returns the next tick.
fn warm(l: &mut CylinderLearner) -> u64 {
    for k in 0..50u64 {
        l.record_command(&command(k, 50.0));
        l.step(k, 2.0 + 0.001 * k as f64, 20.0);
    }
    assert!(l.updates() > 0);
    50
}

#[test]
fn implausible_readings_and_backward_ticks_are_refused() {
    let mut l = learner();
    let k = warm(&mut l);
    let before = l.updates();
    let s = 2.0 + 0.001 * k as f64;
    l.record_command(&command(k, 50.0));
    assert_eq!(l.step(k, s, 1e12), Gate::Implausible, "1e12 bar Δp_sys");
    assert_eq!(
        l.step(k + 1, 9.0, 20.0),
        Gate::Implausible,
        "a length off the stroke"
    );
    assert_eq!(
        l.step(k + 2, s, 20.0),
        Gate::NoCommand,
        "the smoother restarts"
    );
    assert_eq!(
        l.step(k + 3, s + 0.05, 20.0),
        Gate::Implausible,
        "5 cm in 10 ms"
    );
    assert_eq!(l.step(k + 4, s, 20.0), Gate::NoCommand, "a new baseline");
    assert_eq!(
        l.step(k, s, 20.0),
        Gate::Implausible,
        "a tick from the past"
    );
    assert_eq!(l.updates(), before, "nothing learned");
}

#[test]
fn commands_no_plant_applies_are_not_recorded() {
    let mut l = learner();
    let k0 = warm(&mut l);
    // From here on the only commands are NaN or beyond 100 %: nothing is aligned with them.
    let before = l.updates();
    for k in k0..k0 + 100 {
        let u = if k % 2 == 0 { f64::NAN } else { 1e9 };
        l.record_command(&command(k, u));
        l.step(k, 2.0 + 0.001 * k as f64, 20.0);
    }
    // Commands of ticks before the stretch are still aligned for `align_ticks` ticks.
    assert!(
        l.updates() - before <= l.align_ticks(),
        "learned from refused commands"
    );
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<u64>().prop_map(f64::from_bits),
        1.7..3.0f64,
        Just(f64::NAN),
        Just(1e12),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(
        std::env::var("XCAV_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(256)
    ))]

    #[test]
    fn any_wire_input_keeps_the_weights_finite(
        steps in prop::collection::vec((any::<u64>(), any_f64(), any_f64(), any_f64()), 1..200),
    ) {
        let mut l = learner();
        warm(&mut l);
        for (tick, u, s, dp) in steps {
            let tick = tick % 400;
            l.record_command(&command(tick, u));
            l.step(tick, s, dp);
            let _ = l.publishable();
        }
        prop_assert!(l.weights().iter().all(|w| w.is_finite()));
    }
}

/// `msg.w[..w.len()]` holds MAX_WEIGHT_PARAMS parameters per local model: a model with more
/// (four features, five parameters) is refused naming `inputs`, not truncated to four features.
#[test]
fn a_model_with_more_parameters_than_the_wire_carries_is_refused() {
    // Only three features exist, so the fourth is one the learner does not know; the width
    // is refused first.
    let names: Vec<String> = ["speed", "acceleration", "dp_sys", "pressure"]
        .map(String::from)
        .to_vec();
    let mut d = lomonet::Dataset::new(names.clone(), "u".into());
    for i in 0..400 {
        let v = (i as f64 * 0.37).sin() * 0.2;
        let x = [
            v,
            (i as f64 * 0.11).cos(),
            20.0 + (i % 7) as f64,
            (i % 5) as f64,
        ];
        d.push(&x, 400.0 * x[0] + x[1]).expect("finite");
    }
    let cfg = lomonet::TrainConfig {
        x_inputs: names.clone(),
        z_inputs: names,
        max_models: 2,
        ..lomonet::TrainConfig::default()
    };
    let mut m = lomonet::train(&d, None, &cfg, &mut |_| {}).expect("trains");
    assert_eq!(m.n_params(), 5);
    excavator::FeaturePipeline {
        delay_ticks: 4,
        min_speed: 0.004,
        train_half_window: 8,
        half_window: 8,
        dp_sys_lowpass_hz: 1.0,
    }
    .stamp(&mut m);
    let ranges = excavator::SensorRanges::of(&excavator::MachineDescription::default_machine());
    let e = match CylinderLearner::new(1, m, RlsConfig::default(), 0.01, ranges, true, false) {
        Ok(_) => panic!("a five-parameter model was taken"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("inputs") && e.contains("4 features"), "{e}");
}
