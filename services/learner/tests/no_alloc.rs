//! The learner's per-tick step allocates nothing, and it learns only from good samples.

use crate::common;
use crate::common::command;
use lomonet::RlsConfig;
use xcav_learner::{CylinderLearner, Gate};

#[global_allocator]
static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

#[test]
fn learner_step_does_not_allocate_and_gates_bad_samples() {
    // With the rollback guard: holding out, judging and publishing are allocation free too.
    let mut l = CylinderLearner::new(
        1,
        common::sweep_model(),
        RlsConfig::default(),
        0.01,
        ranges(),
        true,
        true,
    )
    .expect("learner");
    // Warm up (first-sample paths), then count.
    let mut s = 2.0;
    let mut gates = Vec::with_capacity(4000);
    let ((), allocations) = testkit::count_allocations(|| {
        for k in 0..3000u64 {
            let u = if (k / 100) % 2 == 0 { 40.0 } else { -40.0 };
            let u = if (1000..1200).contains(&k) { 5.0 } else { u }; // a dead-band stretch
            l.record_command(&command(k, u));
            // A plant with a dead band: small commands do not move the cylinder.
            if u.abs() > 15.0 {
                s += 0.01 * u / 400.0;
            }
            gates.push(l.step(k, s, 20.0));
            if k % 10 == 0 {
                let _ = l.publishable();
            }
        }
    });
    assert_eq!(allocations, 0, "the learner step allocated");
    assert!(
        l.guard().expect("guard").counts().published > 0,
        "the guard judged and published in the counted loop"
    );
    let count = |g: Gate| gates.iter().filter(|x| **x == g).count();
    assert!(
        count(Gate::Learned) > 1600,
        "learned from the good samples: {}",
        count(Gate::Learned)
    );
    assert!(
        count(Gate::DeadBand) >= 150,
        "dead-band samples refused: {}",
        count(Gate::DeadBand)
    );
    assert!(
        count(Gate::NoCommand) >= l.align_ticks() as usize,
        "the first ticks have no aligned command"
    );
    assert!(l.updates() > 0);
}

#[test]
fn non_finite_measurements_are_refused_not_learned() {
    let mut l = moving_learner();
    let before = l.updates();
    for k in 50..60u64 {
        l.record_command(&command(k, 50.0));
        assert_eq!(l.step(k, f64::NAN, 20.0), Gate::NonFinite);
    }
    assert_eq!(l.updates(), before, "nothing learned from NaN positions");
    // The smoother window refills (2·8 + 1 good readings), then learning resumes.
    let mut gates = Vec::new();
    for k in 60..80u64 {
        l.record_command(&command(k, 50.0));
        gates.push(l.step(k, 2.0 + 0.001 * k as f64, 20.0));
    }
    assert!(
        gates[..16].iter().all(|g| *g == Gate::NoCommand),
        "{gates:?}"
    );
    assert!(gates[16..].iter().all(|g| *g == Gate::Learned), "{gates:?}");
    assert!(l.updates() > before);
}

#[test]
fn a_model_without_its_feature_pipeline_is_refused_naming_the_key() {
    let mut m = common::sweep_model();
    // The learner must not assume a dead time of 0.
    m.remove_metadata("delay_ticks");
    let e = CylinderLearner::new(1, m, RlsConfig::default(), 0.01, ranges(), true, false)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("metadata.delay_ticks"), "{e}");
}

/// A learner without guard that has learned from 50 ticks of clean motion (ticks 0..50).
fn moving_learner() -> CylinderLearner {
    let mut l = CylinderLearner::new(
        1,
        common::sweep_model(),
        RlsConfig::default(),
        0.01,
        ranges(),
        true,
        false,
    )
    .expect("learner");
    for k in 0..50u64 {
        l.record_command(&command(k, 50.0));
        l.step(k, 2.0 + 0.001 * k as f64, 20.0);
    }
    l
}

fn ranges() -> excavator::SensorRanges {
    excavator::SensorRanges::of(&excavator::MachineDescription::default_machine())
}

#[test]
fn commands_the_envelope_zeroed_are_not_learned_from() {
    let mut l = moving_learner();
    let lag = l.align_ticks();
    let before = l.updates();
    assert!(before > 0, "moving with clean commands is learned from");
    // The stroke margin zeroes ten commands: their aligned samples are refused, the rest learned.
    let mut gates = Vec::new();
    for k in 50..80u64 {
        let mut cmd = command(k, 50.0);
        if (50..60).contains(&k) {
            cmd.u = 0.0;
            cmd.envelope = shm_types::ENVELOPE_STROKE;
        }
        l.record_command(&cmd);
        gates.push((k, l.step(k, 2.0 + 0.001 * k as f64, 20.0)));
    }
    for (k, g) in gates {
        let zeroed = (50..60).contains(&(k - lag));
        assert_eq!(g == Gate::Envelope, zeroed, "tick {k}: {g:?}");
        if !zeroed {
            assert_eq!(g, Gate::Learned, "tick {k}");
        }
    }
}
