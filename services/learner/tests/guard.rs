//! The rollback guard against bad data: corrupted weights are never published, the learner
//! falls back to the golden sample when it predicts better, and after an injected fault the
//! published weights predict normal data no worse than the golden ones.

use crate::common;
use lomonet::{LocalRls, RlsConfig};
use xcav_learner::{CylinderLearner, RollbackGuard, Verdict};

/// The "true" inverse of the test machine: u = 400·v + 2·a (+ a dead-band offset).
fn truth(v: f64, a: f64) -> f64 {
    400.0 * v + 2.0 * a + 15.0 * v.signum()
}

fn model() -> lomonet::Lmn {
    let samples = (0..3000)
        .map(|i| {
            let v = (i as f64 * 0.37).sin() * 0.15;
            let a = (i as f64 * 0.11).cos();
            ([v, a], truth(v, a))
        })
        .filter(|(x, _)| x[0].abs() > 0.004);
    common::arm_model(samples, 6, 0)
}

/// Clean samples of the true inverse where the machine works (the reference motion of `run`;
/// directions the work never excites say nothing about the adapted model), for scoring.
/// The same for a machine that moves `load` times as fast for the same command.
fn clean_at(load: f64) -> Vec<([f64; 2], f64)> {
    (0..1000)
        .map(|i| {
            let t = i as f64 * 0.0105;
            let (v, a) = (0.1 * (0.6 * t).sin(), 0.06 * (0.6 * t).cos());
            ([v, a], truth(v / load, a / load))
        })
        .filter(|(x, _)| x[0].abs() > 0.004)
        .collect()
}

fn rms_at(load: f64, f: impl Fn(&[f64]) -> f64) -> f64 {
    let c = clean_at(load);
    (c.iter().map(|(x, u)| (f(x) - u).powi(2)).sum::<f64>() / c.len() as f64).sqrt()
}

#[test]
fn corrupted_candidates_are_kept_back_and_bad_good_weights_fall_back() {
    let m = model();
    let mut guard = RollbackGuard::new(&m);
    let mut rls = LocalRls::new(&m, RlsConfig::default()).expect("rls");
    // Fill the held-out ring with clean samples (every 5th offered one is held out).
    for (x, u) in clean_at(1.0).iter().cycle().take(600) {
        guard.offer(x, *u);
    }
    // A candidate driven by garbage (the command has nothing to do with the speed).
    for i in 0..2000 {
        let v = 0.05 + 0.001 * (i % 50) as f64;
        rls.update(&[v, 0.0], -80.0);
    }
    assert_eq!(guard.judge(&mut rls), Verdict::Keep, "{:?}", guard.scores());
    assert_eq!(
        guard.good_weights(),
        m.weights(),
        "the controllers keep the golden weights"
    );
    // Good weights that went wrong (e.g. resumed from a bad checkpoint) fall back to golden.
    let bad: Vec<f64> = m.weights().iter().map(|w| w * 0.3 + 5.0).collect();
    guard.set_good(&bad).expect("finite");
    assert_eq!(
        guard.judge(&mut rls),
        Verdict::FallBack,
        "{:?}",
        guard.scores()
    );
    assert_eq!(guard.good_weights(), m.weights());
    assert_eq!(
        rls.weights(),
        m.weights(),
        "the RLS restarts from the golden weights"
    );
    assert_eq!(guard.counts().fallbacks, 1);
}

/// Drives a learner through a simulated cylinder; `fault(k)` returns a speed factor (load) and
/// a position offset (sensor outlier) for tick k.
fn run(guard: bool, fault: impl Fn(u64) -> (f64, f64)) -> (f64, f64) {
    run_scored(guard, 1.0, fault)
}

/// As [`run`], scoring against a machine with speed factor `load_after`.
fn run_scored(guard: bool, load_after: f64, fault: impl Fn(u64) -> (f64, f64)) -> (f64, f64) {
    let m = model();
    let golden = rms_at(load_after, |x| m.predict(x));
    let mut l = CylinderLearner::new(1, m, RlsConfig::default(), 0.01, ranges(), true, guard)
        .expect("learner");
    let mut s = 2.0;
    let mut worst_after = 0.0f64;
    for k in 0..9000u64 {
        // A reference motion; the commands come from the true inverse, so a learner on clean
        // data keeps the (already good) model.
        let t = k as f64 * 0.01;
        let v_ref = 0.1 * (0.6 * t).sin();
        let a_ref = 0.06 * (0.6 * t).cos();
        let u = if v_ref.abs() > 0.004 {
            truth(v_ref, a_ref)
        } else {
            0.0
        };
        l.record_command(&common::command(k, u));
        let (load, outlier) = fault(k);
        s += 0.01 * v_ref * load;
        l.step(k, s + outlier, 20.0);
        if k % 10 == 0 {
            let _ = l.publishable();
            if k > 7000 {
                // After the fault (and 20 s of normal work): what the controllers have.
                let mut probe = l.model().clone();
                probe.set_weights(l.published_weights()).expect("finite");
                worst_after = worst_after.max(rms_at(load_after, |x| probe.predict(x)));
            }
        }
    }
    (golden, worst_after)
}

#[test]
fn after_a_digging_load_the_published_model_is_no_worse_than_golden() {
    // 20 s of digging between t = 30 and 50 s: the soil halves the speed of every command.
    let digging = |k: u64| (if (3000..5000).contains(&k) { 0.5 } else { 1.0 }, 0.0);
    let (golden, guarded) = run(true, digging);
    // Without the guard the RLS weights adapted to the soil stay published for a while
    // (measured 3.42 % against golden 2.47 %): the failure the guard exists for.
    let (_, unguarded) = run(false, digging);
    assert!(
        unguarded > golden * 1.05,
        "unguarded {unguarded:.2} %, golden {golden:.2} %"
    );
    assert!(
        guarded <= golden * 1.05,
        "published after digging {guarded:.2} % vs golden {golden:.2} %"
    );
}

#[test]
fn after_sensor_outliers_the_published_model_is_no_worse_than_golden() {
    // A position sensor that jumps by 5 cm for one tick in fifty during 20 s.
    let outliers = |k: u64| {
        (
            1.0,
            if (3000..5000).contains(&k) && k.is_multiple_of(50) {
                0.05
            } else {
                0.0
            },
        )
    };
    // The plausibility gate drops the jumps before they reach the smoother (measured: 2.32 %
    // published without the guard, against 6.9 % before the gate existed).
    let (golden, guarded) = run(true, outliers);
    assert!(
        guarded <= golden * 1.05,
        "published after outliers {guarded:.2} % vs golden {golden:.2} %"
    );
}

#[test]
fn after_sensor_dropouts_the_published_model_is_no_worse_than_golden() {
    // The position reads NaN for 3 ticks in 40 during 20 s (a flaky CAN node); `run` feeds the
    // offset into the reading, so an infinite offset makes it non-finite.
    let dropouts = |k: u64| {
        let out = (3000..5000).contains(&k) && k % 40 < 3;
        (1.0, if out { f64::INFINITY } else { 0.0 })
    };
    let (golden, guarded) = run(true, dropouts);
    assert!(
        guarded <= golden * 1.05,
        "published {guarded:.2} % vs golden {golden:.2} %"
    );
}

#[test]
fn after_a_payload_change_the_published_model_beats_golden_on_the_new_machine() {
    // From t = 30 s on the machine moves at 80 % of the speed (a heavier tool): scored against
    // the new machine, the published model must end better than the golden one.
    let heavier = |k: u64| (if k >= 3000 { 0.8 } else { 1.0 }, 0.0);
    let (golden, guarded) = run_scored(true, 0.8, heavier);
    assert!(
        guarded < golden,
        "published {guarded:.2} % vs golden {golden:.2} %"
    );
}

#[test]
fn after_a_stroke_end_stall_the_published_model_is_no_worse_than_golden() {
    // For 20 s the cylinder sits against its end stop while the commands keep asking it to
    // move: the speed reads 0 whatever the command.
    let at_the_stop = |k: u64| (if (3000..5000).contains(&k) { 0.0 } else { 1.0 }, 0.0);
    let (golden, guarded) = run(true, at_the_stop);
    // The speed gate alone keeps the standing samples out, without the guard too (measured:
    // 2.30 % published, 2.31 % unguarded, golden 2.47 %).
    let (_, unguarded) = run(false, at_the_stop);
    assert!(
        guarded <= golden && unguarded <= golden,
        "published {guarded:.2} % (unguarded {unguarded:.2} %) vs golden {golden:.2} %"
    );
}

fn ranges() -> excavator::SensorRanges {
    excavator::SensorRanges::of(&excavator::MachineDescription::default_machine())
}
