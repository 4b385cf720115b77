//! The learner's per-tick step allocates nothing, and it learns only from good samples.

use lomonet::{Dataset, RlsConfig, TrainConfig};
use shm_types::{Command, Header};
use xcav_learner::{CylinderLearner, Gate};

#[global_allocator]
static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

fn model() -> lomonet::Lmn {
    let names = vec!["speed".to_string(), "acceleration".to_string()];
    let mut d = Dataset::new(names.clone(), "u".into());
    for i in 0..2000 {
        let v = (i as f64 * 0.37).sin() * 0.2;
        let a = (i as f64 * 0.11).cos();
        d.push(&[v, a], 400.0 * v + a).expect("finite");
    }
    let cfg = TrainConfig {
        x_inputs: names.clone(),
        z_inputs: names,
        max_models: 4,
        ..TrainConfig::default()
    };
    let mut m = lomonet::train(&d, None, &cfg, &mut |_| {}).expect("trains");
    m.set_metadata("cylinder", "arm");
    m.set_metadata("delay_ticks", "4");
    m
}

/// The command the learner saw for `tick`.
fn command(tick: u64, u: f64) -> Command {
    Command {
        header: Header {
            tick,
            ..Header::default()
        },
        u,
        ..Command::default()
    }
}

#[test]
fn learner_step_does_not_allocate_and_gates_bad_samples() {
    let mut l = CylinderLearner::new(1, model(), RlsConfig::default(), 0.01, 8.0, 0.004, true)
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
        }
    });
    assert_eq!(allocations, 0, "the learner step allocated");
    let count = |g: Gate| gates.iter().filter(|x| **x == g).count();
    assert!(
        count(Gate::Learned) > 2000,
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
    let mut l = CylinderLearner::new(1, model(), RlsConfig::default(), 0.01, 8.0, 0.004, true)
        .expect("learner");
    for k in 0..50u64 {
        l.record_command(&command(k, 50.0));
        l.step(k, 2.0 + 0.001 * k as f64, 20.0);
    }
    let before = l.updates();
    for k in 50..60u64 {
        l.record_command(&command(k, 50.0));
        assert_eq!(l.step(k, f64::NAN, 20.0), Gate::NonFinite);
    }
    assert_eq!(l.updates(), before, "nothing learned from NaN positions");
    // And the filter recovers on the next good reading.
    l.record_command(&command(60, 50.0));
    assert!(l.step(60, 2.06, 20.0) != Gate::NonFinite);
}
