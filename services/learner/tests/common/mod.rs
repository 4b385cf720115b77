//! Test models and messages shared by the learner's integration tests.

use lomonet::{Dataset, TrainConfig};
use shm_types::{Command, Header};

/// An arm model (inputs speed, acceleration) trained on `samples` ((v, a), u) with
/// `max_models` local models, carrying a feature pipeline with dead time `delay_ticks` and
/// ±8-tick smoothers.
pub fn arm_model(
    samples: impl IntoIterator<Item = ([f64; 2], f64)>,
    max_models: usize,
    delay_ticks: usize,
) -> lomonet::Lmn {
    let names = vec!["speed".to_string(), "acceleration".to_string()];
    let mut d = Dataset::new(names.clone(), "u".into());
    for (x, u) in samples {
        d.push(&x, u).expect("finite");
    }
    let cfg = TrainConfig {
        x_inputs: names.clone(),
        z_inputs: names,
        max_models,
        ..TrainConfig::default()
    };
    let mut m = lomonet::train(&d, None, &cfg, &mut |_| {}).expect("trains");
    m.set_metadata("cylinder", "arm");
    excavator::FeaturePipeline {
        delay_ticks,
        min_speed: 0.004,
        train_half_window: 8,
        half_window: 8,
        dp_sys_lowpass_hz: 1.0,
    }
    .stamp(&mut m);
    m
}

/// The command the learner saw for `tick`.
pub fn command(tick: u64, u: f64) -> Command {
    Command {
        header: Header {
            tick,
            ..Header::default()
        },
        u,
        ..Command::default()
    }
}

/// The arm model the step tests learn with: u = 400 v + a over a sine sweep, 4 local models,
/// dead time 4 ticks.
// Not every test binary that includes this module uses it.
#[allow(dead_code)]
pub fn sweep_model() -> lomonet::Lmn {
    let samples = (0..2000).map(|i| {
        let v = (i as f64 * 0.37).sin() * 0.2;
        let a = (i as f64 * 0.11).cos();
        ([v, a], 400.0 * v + a)
    });
    arm_model(samples, 4, 4)
}
