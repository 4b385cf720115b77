//! The position loop: moving, the position error is a speed correction through the inverse
//! (so it is scaled by the local valve gain), with the gain the dead time and phase margin
//! give; standing, it is the proportional hold in % per m.

use lomonet::{Dataset, Lmn, TrainConfig};
use shm_types::{Header, PlantState, Setpoint, PHASE_TRACKING};
use xcav_controller::{speed_loop_gain, CylinderController, InputLimits, LoopSettings};

const PERIOD: f64 = 0.01;
/// The model's dead time [ticks].
const DELAY: usize = 17;

/// A linear valve beyond the gap: u = 20 % + 1500 %·s/m · v for v > 0 (one input, speed).
fn model() -> Lmn {
    let mut d = Dataset::new(vec!["speed".into()], "u".into());
    for k in 0..=400 {
        let v = 0.004 + k as f64 * 0.1 / 400.0;
        d.push(&[v], 20.0 + 1500.0 * v).unwrap();
    }
    let cfg = TrainConfig {
        x_inputs: vec!["speed".into()],
        z_inputs: vec!["speed".into()],
        max_models: 2,
        ..TrainConfig::default()
    };
    let mut m = lomonet::train(&d, None, &cfg, &mut |_| {}).unwrap();
    m.set_metadata("cylinder", "boom");
    m.set_metadata("period_ms", "10");
    excavator::FeaturePipeline::for_training(0, DELAY, 0.004).stamp(&mut m);
    m
}

fn controller(kp: f64, settings: LoopSettings) -> CylinderController {
    let limits = InputLimits {
        ranges: excavator::SensorRanges::of(&excavator::MachineDescription::default_machine()),
        hold_ticks: 5,
    };
    CylinderController::new(0, model(), kp, PERIOD, limits)
        .unwrap()
        .with_loop(settings)
}

/// The command for the reference speed `v` at length 2.0 m, the boom measured at `s`.
fn command(ctrl: &mut CylinderController, v: f64, s: f64) -> shm_types::Command {
    tick(ctrl, 1, v, s, 0.0)
}

#[test]
fn moving_the_position_error_goes_through_the_valve_gain() {
    let mut ctrl = controller(1000.0, LoopSettings::default());
    let k = speed_loop_gain(
        DELAY as f64 * PERIOD,
        LoopSettings::default().phase_margin_deg,
    );
    assert_eq!(ctrl.speed_gain(), Some(k));
    // The default 45° at 0.17 s: π/4 / 0.17 = 4.62 /s.
    assert!((k - 4.62).abs() < 0.01, "{k}");
    // 2 mm behind at 30 mm/s: a speed correction of k·2 mm, times the valve's 1500 %·s/m.
    let c = command(&mut ctrl, 0.03, 1.998);
    let expected = 1500.0 * k * 0.002;
    assert!(
        (c.u_fb - expected).abs() < 0.05 * expected,
        "u_fb {} vs {expected}",
        c.u_fb
    );
    assert!(
        (c.u_ff - (20.0 + 1500.0 * 0.03)).abs() < 0.5,
        "u_ff {}",
        c.u_ff
    );
}

#[test]
fn without_the_speed_loop_or_standing_the_gain_is_in_percent_per_metre() {
    let plain = LoopSettings {
        speed_feedback: false,
        ..LoopSettings::default()
    };
    let mut ctrl = controller(1000.0, plain);
    assert_eq!(ctrl.speed_gain(), None);
    let c = command(&mut ctrl, 0.03, 1.998);
    assert!((c.u_fb - 2.0).abs() < 1e-9, "{}", c.u_fb);
    // Standing (no reference motion): the proportional hold, also with the speed loop on.
    let mut ctrl = controller(1000.0, LoopSettings::default());
    let c = command(&mut ctrl, 0.0, 1.998);
    assert_eq!(c.u_ff, 0.0);
    assert!((c.u_fb - 2.0).abs() < 1e-9, "{}", c.u_fb);
    // No feedback gain: no loop at all.
    assert_eq!(controller(0.0, LoopSettings::default()).speed_gain(), None);
}

/// One tick `k` at reference speed `v` (length 2.0 m), the boom measured at `s`, Δp_sys `dp`.
fn tick(ctrl: &mut CylinderController, k: u64, v: f64, s: f64, dp: f64) -> shm_types::Command {
    let state = PlantState {
        header: Header {
            tick: k,
            ..Header::default()
        },
        s: [s, 2.3, 1.7],
        dp_sys: dp,
        ..PlantState::default()
    };
    let sp = Setpoint {
        s: [2.0, 2.3, 1.7],
        v: [v, 0.0, 0.0],
        v_preview: [v, 0.0, 0.0],
        phase: PHASE_TRACKING,
        ..Setpoint::default()
    };
    ctrl.step(&state, Some(&sp))
}

#[test]
fn a_pump_that_lags_delays_the_reference_instead_of_driving_the_starved_cylinder_on() {
    let plain = LoopSettings {
        time_warp_recovery_per_s: None,
        ..LoopSettings::default()
    };
    let mut warped = controller(1000.0, LoopSettings::default());
    let mut fixed = controller(1000.0, plain);
    let v = 0.03;
    // The pump keeps up (the 25 bar margin), then for 0.3 s the valves get half their flow
    // (Δp_sys = 0.5² · 25 bar): the plan runs 0.15 s ahead of what the pump let happen.
    let mut k = 0;
    let mut previous_lag = 0.0;
    for dp in std::iter::repeat_n(25.0, 50).chain(std::iter::repeat_n(6.25, 30)) {
        k += 1;
        previous_lag = warped.time_lag_s();
        tick(&mut warped, k, v, 2.0, dp);
        tick(&mut fixed, k, v, 2.0, dp);
    }
    let lag = warped.time_lag_s();
    // 0.3 s × (1 − 0.5), less what the 1 /s recovery gave back and the low-pass's few ticks.
    assert!((0.12..0.15).contains(&lag), "lag {lag} s");
    assert_eq!(fixed.time_lag_s(), 0.0);
    // The boom is exactly where the delayed plan is: no correction; the plan's own timing
    // would drive it on by v · lag. The next tick's update grows the lag once more.
    let next_lag = 2.0 * lag - previous_lag;
    let behind = 2.0 - v * next_lag;
    let w = tick(&mut warped, k + 1, v, behind, 6.25);
    let f = tick(&mut fixed, k + 1, v, behind, 6.25);
    assert!(w.u_fb.abs() < 0.1, "warped u_fb {}", w.u_fb);
    let gain = speed_loop_gain(
        DELAY as f64 * PERIOD,
        LoopSettings::default().phase_margin_deg,
    );
    let expected = 1500.0 * gain * v * next_lag;
    assert!(
        (f.u_fb - expected).abs() < 0.05 * expected,
        "fixed u_fb {} vs {expected}",
        f.u_fb
    );
}
