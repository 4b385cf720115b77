//! The controller tick and the learner step allocate nothing (counting global allocator).

use lomonet::{Dataset, Lmn, TrainConfig};
use shm_types::{Header, PlantState, Setpoint, Weights, PHASE_TRACKING};
use xcav_controller::{guarded_command, CylinderController, InputLimits, LoopSettings};

#[global_allocator]
static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

fn model() -> lomonet::Lmn {
    let names = vec![
        "speed".to_string(),
        "acceleration".to_string(),
        "dp_sys".to_string(),
    ];
    let mut d = Dataset::new(names.clone(), "u".into());
    for i in 0..2000 {
        let v = (i as f64 * 0.37).sin() * 0.2;
        let a = (i as f64 * 0.11).cos();
        let dp = 10.0 + 15.0 * ((i as f64 * 0.07).sin() + 1.0) / 2.0;
        let u = 300.0 * v + 20.0 * v.signum() * (v.abs() * 20.0).min(1.0) - 0.5 * dp + 2.0 * a;
        d.push(&[v, a, dp], u).expect("finite sample");
    }
    let cfg = TrainConfig {
        x_inputs: names.clone(),
        z_inputs: names,
        max_models: 8,
        ..TrainConfig::default()
    };
    let mut m = lomonet::train(&d, None, &cfg, &mut |_| {}).expect("trains");
    m.set_metadata("cylinder", "boom");
    m.set_metadata("period_ms", "10");
    excavator::FeaturePipeline::for_training(0, 17, 0.004).stamp(&mut m);
    m
}

const PERIOD: f64 = 0.01;

fn limits() -> InputLimits {
    InputLimits {
        ranges: excavator::SensorRanges::of(&excavator::MachineDescription::default_machine()),
        hold_ticks: 5,
    }
}

#[test]
fn controller_tick_and_weight_swap_do_not_allocate() {
    let m = model();
    let mut w = Weights {
        version: 1,
        fingerprint: m.fingerprint(),
        cylinder: 0,
        n_models: m.n_models() as u32,
        n_params: m.n_params() as u32,
        ..Weights::default()
    };
    w.w[..m.weights().len()].copy_from_slice(m.weights());
    // Every option of the tick on, the Δp_sys lead included.
    let mut ctrl = CylinderController::new(0, m, 50.0, PERIOD, limits())
        .expect("boom model fits the boom controller")
        .with_loop(LoopSettings {
            dp_sys_rise_ahead: true,
            ..LoopSettings::default()
        });
    let mut state = PlantState {
        header: Header {
            tick: 5,
            ..Header::default()
        },
        s: [2.0; 3],
        dp_sys: 20.0,
        ..PlantState::default()
    };
    let sp = Setpoint {
        s: [2.01; 3],
        v: [0.1; 3],
        v_preview: [0.1; 3],
        a_preview: [0.2; 3],
        phase: PHASE_TRACKING,
        ..Setpoint::default()
    };

    let machine = excavator::MachineDescription::default_machine();
    let mut envelope = xcav_envelope::Envelope::new(&machine, PERIOD, None);
    let (sum, allocations) = testkit::count_allocations(|| {
        let mut sum = 0.0;
        for k in 0..1000 {
            if k % 10 == 0 {
                w.version += 1;
                assert!(ctrl.offer_weights(&w));
            }
            state.header.tick = k;
            // Stroke starts: Δp_sys dips and climbs back, so the lead runs too.
            state.dp_sys = (1.0 + 0.25 * (k % 200) as f64).min(20.0);
            // The step inside the safety envelope, as the process computes it.
            let cmd = guarded_command(&mut ctrl, &mut envelope, &state, Some(&sp), None, 0);
            assert_eq!(cmd.input_faults, 0, "plausible inputs flagged");
            sum += cmd.u;
        }
        sum
    });
    assert!(sum.is_finite() && sum != 0.0);
    assert_eq!(allocations, 0, "the controller tick allocated");
}

#[test]
fn a_model_of_another_cylinder_is_refused() {
    let m = model();
    let err = CylinderController::new(1, m, 0.0, PERIOD, limits())
        .err()
        .expect("boom model refused for the arm")
        .to_string();
    assert!(
        err.contains("metadata.cylinder") && err.contains("boom") && err.contains("arm"),
        "{err}"
    );
}

#[test]
fn weights_of_another_partition_are_refused() {
    let m = model();
    let mut ctrl =
        CylinderController::new(0, m.clone(), 0.0, PERIOD, limits()).expect("controller");
    let w = Weights {
        version: 1,
        fingerprint: m.fingerprint() ^ 1,
        n_models: m.n_models() as u32,
        n_params: m.n_params() as u32,
        ..Weights::default()
    };
    assert!(!ctrl.offer_weights(&w));
    assert_eq!(ctrl.weights_version(), 0);
    assert_eq!(ctrl.rejected_weights(), 1);
}

#[test]
fn a_model_trained_at_another_period_is_refused() {
    let err = CylinderController::new(0, model(), 0.0, 0.02, limits())
        .err()
        .expect("10 ms model refused at 20 ms")
        .to_string();
    assert!(
        err.contains("metadata.period_ms") && err.contains("20"),
        "{err}"
    );
}

#[test]
fn pressure_noise_is_filtered_before_the_model() {
    let m = model();
    // A fall as fast as a rise: the plain low-pass, whose jitter has a known answer.
    let lowpass_only = LoopSettings {
        dp_sys_fall_hz: 1e6,
        ..LoopSettings::default()
    };
    let ratio = command_jitter_ratio(&m, lowpass_only);
    // A first-order low-pass at f_c passes sqrt(α/(2−α)) of white noise, α = 1 − exp(−2π f_c T)
    // (3 Hz at 100 Hz: 0.31); the model is linear in Δp_sys here, so the command's jitter too.
    let f_c = excavator::FeaturePipeline::from_metadata(m.metadata())
        .expect("pipeline")
        .dp_sys_lowpass_hz;
    let alpha = 1.0 - (-2.0 * std::f64::consts::PI * f_c * PERIOD).exp();
    let expected = (alpha / (2.0 - alpha)).sqrt();
    assert!(
        (0.8 * expected..1.25 * expected).contains(&ratio),
        "command jitter ratio {ratio:.3} (filtered/raw), expected {expected:.3}"
    );
    // The shipped setting follows falls slowly: it jitters less still.
    let shipped = command_jitter_ratio(&m, LoopSettings::default());
    assert!(
        shipped < 0.8 * ratio,
        "slow fall {shipped:.3} vs low-pass {ratio:.3}"
    );
}

/// Standard deviation of the command over that of the model fed the raw Δp_sys, with 20 bar
/// ± 1.4 bar of uniform noise.
fn command_jitter_ratio(m: &Lmn, settings: LoopSettings) -> f64 {
    let mut ctrl = CylinderController::new(0, m.clone(), 0.0, PERIOD, limits())
        .expect("controller")
        .with_loop(settings);
    let sp = Setpoint {
        s: [2.0, 2.3, 1.7],
        v: [0.05; 3],
        v_preview: [0.05; 3],
        phase: PHASE_TRACKING,
        ..Setpoint::default()
    };
    // Δp_sys = 20 bar with ±1.4 bar uniform noise (a fixed LCG, so the test is deterministic).
    let mut seed = 12345u64;
    let mut noise = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.8
    };
    let (mut filtered, mut raw) = (Vec::new(), Vec::new());
    for k in 0..2000u64 {
        let dp = 20.0 + noise();
        let state = PlantState {
            header: Header {
                tick: k,
                ..Header::default()
            },
            s: [2.0, 2.3, 1.7],
            dp_sys: dp,
            ..PlantState::default()
        };
        let u = ctrl.step(&state, Some(&sp)).u;
        if k >= 500 {
            filtered.push(u);
            raw.push(m.predict(&[0.05, 0.0, dp]));
        }
    }
    let sd = |x: &[f64]| {
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
    };
    assert!(sd(&raw) > 0.0);
    sd(&filtered) / sd(&raw)
}
