//! Implausible inputs never reach the model: the controller holds the last plausible state,
//! then commands 0, refuses unusable setpoints and weights, and flags each case.

use lomonet::{Dataset, TrainConfig};
use proptest::prelude::*;
use shm_types::*;
use xcav_controller::{CylinderController, InputLimits, WEIGHT_LIMIT_FACTOR};

const PERIOD: f64 = 0.01;
const HOLD: u64 = 5;

fn model() -> lomonet::Lmn {
    let names = vec!["speed".to_string(), "dp_sys".to_string()];
    let mut d = Dataset::new(names.clone(), "u".into());
    for i in 0..1500 {
        let v = (i as f64 * 0.37).sin() * 0.2;
        let dp = 10.0 + 15.0 * ((i as f64 * 0.07).sin() + 1.0) / 2.0;
        d.push(&[v, dp], 300.0 * v - 0.5 * dp)
            .expect("finite sample");
    }
    let cfg = TrainConfig {
        x_inputs: names.clone(),
        z_inputs: names,
        max_models: 4,
        ..TrainConfig::default()
    };
    let mut m = lomonet::train(&d, None, &cfg, &mut |_| {}).expect("trains");
    m.set_metadata("cylinder", "boom");
    m.set_metadata("period_ms", "10");
    excavator::FeaturePipeline::for_training(0, 17, 0.004).stamp(&mut m);
    m
}

fn controller() -> CylinderController {
    let limits = InputLimits {
        ranges: excavator::SensorRanges::of(&excavator::MachineDescription::default_machine()),
        hold_ticks: HOLD,
    };
    CylinderController::new(0, model(), 50.0, PERIOD, limits).expect("controller")
}

fn state(tick: u64, s0: f64, dp: f64) -> PlantState {
    PlantState {
        header: Header {
            tick,
            ..Header::default()
        },
        s: [s0, 2.3, 1.7],
        dp_sys: dp,
        ..PlantState::default()
    }
}

fn setpoint() -> Setpoint {
    Setpoint {
        s: [2.02, 2.3, 1.7],
        v: [0.05; 3],
        v_preview: [0.05; 3],
        phase: PHASE_TRACKING,
        ..Setpoint::default()
    }
}

/// Runs 200 plausible ticks so the Δp_sys filter has settled; returns the next tick.
fn settle(c: &mut CylinderController) -> (u64, Command) {
    let sp = setpoint();
    let mut last = Command::default();
    for k in 0..200 {
        last = c.step(&state(k, 2.0, 20.0), Some(&sp));
        assert_eq!(last.input_faults, 0);
    }
    (200, last)
}

#[test]
fn a_nan_position_is_held_then_the_command_goes_to_zero() {
    let mut c = controller();
    let (k0, before) = settle(&mut c);
    let sp = setpoint();
    for i in 0..=HOLD + 3 {
        let cmd = c.step(&state(k0 + i, f64::NAN, 20.0), Some(&sp));
        if i < HOLD {
            // Held: the command the last plausible state gave.
            assert_eq!(cmd.input_faults, INPUT_STATE_HELD, "tick {i}");
            assert!((cmd.u - before.u).abs() < 1e-9, "{} vs {}", cmd.u, before.u);
        } else {
            assert_eq!(
                cmd.input_faults,
                INPUT_STATE_HELD | INPUT_STATE_LOST,
                "tick {i}"
            );
            assert_eq!((cmd.u, cmd.u_ff, cmd.u_fb), (0.0, 0.0, 0.0));
        }
    }
    let counts = c.input_faults();
    assert_eq!(counts.states, HOLD + 4);
    assert_eq!(counts.lost, 4);
    // Plausible again: back to normal at once.
    let cmd = c.step(&state(k0 + HOLD + 4, 2.0, 20.0), Some(&sp));
    assert_eq!(cmd.input_faults, 0);
    assert!((cmd.u - before.u).abs() < 1e-6);
    let first = c.first_input_fault().expect("recorded").to_string();
    assert!(
        first.contains("`s[0]`") && first.contains("not finite"),
        "{first}"
    );
}

#[test]
fn an_absurd_pressure_does_not_reach_the_model() {
    let mut c = controller();
    let (k0, before) = settle(&mut c);
    let cmd = c.step(&state(k0, 2.0, 1e12), Some(&setpoint()));
    assert_eq!(cmd.input_faults, INPUT_STATE_HELD);
    // Without the check the model's −0.5 %/bar slope would make this about −5e11 %, clamped to
    // −100 %; held, the command is unchanged.
    assert!((cmd.u - before.u).abs() < 1e-9, "{} vs {}", cmd.u, before.u);
    assert!(
        cmd.features.iter().all(|f| f.abs() < 1e3),
        "{:?}",
        cmd.features
    );
}

#[test]
fn a_position_jump_faster_than_the_cylinder_is_held() {
    let mut c = controller();
    let (k0, before) = settle(&mut c);
    let sp = setpoint();
    // 10 cm in one tick (10 m/s); the machine file's limit is 1 m/s.
    let cmd = c.step(&state(k0, 2.1, 20.0), Some(&sp));
    assert_eq!(cmd.input_faults, INPUT_STATE_HELD);
    assert!((cmd.u - before.u).abs() < 1e-9);
    // A real step (9.5 cm) is accepted once the time since the last plausible reading (tick
    // k0 − 1) allows it: 1 m/s × 10 ticks × 10 ms = 10 cm, at tick k0 + 9.
    let mut k = k0 + 1;
    while c.step(&state(k, 2.095, 20.0), Some(&sp)).input_faults != 0 {
        k += 1;
        assert!(k < k0 + 20, "a persistent step is never accepted");
    }
    assert_eq!(k - k0, 9);
}

#[test]
fn ticks_going_backwards_or_jumping_are_flagged() {
    let mut c = controller();
    let (k0, _) = settle(&mut c);
    let sp = setpoint();
    assert_eq!(
        c.step(&state(k0 + 5, 2.0, 20.0), Some(&sp)).input_faults,
        INPUT_TICK_GAP
    );
    assert_eq!(
        c.step(&state(3, 2.0, 20.0), Some(&sp)).input_faults,
        INPUT_TICK_BACKWARDS
    );
    assert_eq!(c.step(&state(4, 2.0, 20.0), Some(&sp)).input_faults, 0);
    let n = c.input_faults();
    assert_eq!((n.tick_gaps, n.tick_backwards), (1, 1));
}

#[test]
fn an_unusable_setpoint_gives_zero() {
    let mut c = controller();
    let (k0, _) = settle(&mut c);
    let bad = [
        Setpoint {
            v_preview: [f64::NAN; 3],
            ..setpoint()
        },
        Setpoint {
            s: [f64::INFINITY; 3],
            ..setpoint()
        },
        Setpoint {
            s: [9.0; 3],
            ..setpoint()
        },
    ];
    for (i, sp) in bad.iter().enumerate() {
        let cmd = c.step(&state(k0 + i as u64, 2.0, 20.0), Some(sp));
        assert_eq!(cmd.input_faults, INPUT_SETPOINT_REFUSED, "setpoint {i}");
        assert_eq!((cmd.u, cmd.u_ff, cmd.u_fb), (0.0, 0.0, 0.0));
    }
    assert_eq!(c.input_faults().setpoints, 3);
}

#[test]
fn non_finite_or_absurd_weights_are_refused() {
    let mut c = controller();
    let m = c.model().clone();
    let largest = m.weights().iter().fold(0.0f64, |a, w| a.max(w.abs()));
    let mut w = Weights {
        version: 1,
        fingerprint: m.fingerprint(),
        cylinder: 0,
        n_models: m.n_models() as u32,
        n_params: m.n_params() as u32,
        ..Weights::default()
    };
    w.w[..m.weights().len()].copy_from_slice(m.weights());
    w.w[1] = f64::NAN;
    assert!(!c.offer_weights(&w));
    w.w[1] = 1.01 * WEIGHT_LIMIT_FACTOR * largest;
    assert!(!c.offer_weights(&w));
    w.w[1] = 0.99 * WEIGHT_LIMIT_FACTOR * largest;
    assert!(c.offer_weights(&w), "a large but plausible weight is taken");
    assert_eq!((c.rejected_weights(), c.weights_version()), (2, 1));
}

/// Any f64 bit pattern: NaN payloads, infinities, subnormals, huge and tiny values.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<u64>().prop_map(f64::from_bits),
        -1e3..1e3f64,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(1e12),
    ]
}

fn any_state() -> impl Strategy<Value = PlantState> {
    (
        any::<u64>(),
        prop::array::uniform3(any_f64()),
        any_f64(),
        0..3u64,
    )
        .prop_map(|(tick, s, dp, which)| {
            // Mix wild values into plausible ones, so both paths are taken.
            let mut st = state(tick % 1000, 2.0, 20.0);
            match which {
                0 => st.s = s,
                1 => st.dp_sys = dp,
                _ => {}
            }
            st.header.tick = if which == 2 { tick } else { tick % 1000 };
            st
        })
}

fn any_setpoint() -> impl Strategy<Value = Option<Setpoint>> {
    prop::option::of(
        (
            prop::array::uniform3(any_f64()),
            any_f64(),
            any_f64(),
            any::<u32>(),
        )
            .prop_map(|(s, v, a, phase)| Setpoint {
                s,
                v: [v; 3],
                v_preview: [v; 3],
                a_preview: [a; 3],
                phase: phase % 4,
                ..Setpoint::default()
            }),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(
        std::env::var("XCAV_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(256)
    ))]

    /// Whatever arrives, the command is finite and within ±100 %, and no model input is wild.
    #[test]
    fn any_wire_input_gives_a_finite_bounded_command(
        steps in prop::collection::vec((any_state(), any_setpoint()), 1..64),
        weights in prop::collection::vec(any_f64(), 0..8),
    ) {
        let mut c = controller();
        let m = c.model().clone();
        let mut w = Weights {
            version: 1,
            fingerprint: m.fingerprint(),
            cylinder: 0,
            n_models: m.n_models() as u32,
            n_params: m.n_params() as u32,
            ..Weights::default()
        };
        w.w[..m.weights().len()].copy_from_slice(m.weights());
        for (i, v) in weights.iter().enumerate() {
            w.w[i % m.weights().len()] = *v;
        }
        c.offer_weights(&w);
        for (st, sp) in &steps {
            let cmd = c.step(st, sp.as_ref());
            prop_assert!(cmd.u.is_finite() && cmd.u.abs() <= 100.0, "u = {}", cmd.u);
            prop_assert!(cmd.u_ff.is_finite() && cmd.u_fb.is_finite());
            prop_assert!(cmd.features.iter().all(|f| f.is_finite()), "{:?}", cmd.features);
        }
    }
}
