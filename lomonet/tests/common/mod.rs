//! Shared helpers for the integration tests: a tiny deterministic RNG and demo processes.
#![allow(dead_code)]

use lomonet::Dataset;

/// SplitMix64: deterministic, dependency-free.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Noise-free hydraulic-like inverse: joystick u [%] from speed v, acceleration a and
/// system pressure difference dp. Dead band, saturation-like square-root flow law.
pub fn hydraulic_u(v: f64, a: f64, dp: f64) -> f64 {
    // Flow ∝ u·sqrt(dp) above a dead band of 8 %; invert for u; plus inertia term.
    let q = v + 0.05 * a;
    let k = (dp / 100.0).sqrt().max(0.2);
    let core = q / k;
    let dead = 8.0 * core.signum() * (1.0 - (-(core.abs() / 5.0)).exp());
    (dead + 60.0 * core.signum() * (core.abs()).powf(0.7)).clamp(-100.0, 100.0)
}

/// `n` samples of the hydraulic-like process with Gaussian output noise of std `noise`.
pub fn hydraulic_data(n: usize, noise: f64, seed: u64) -> Dataset {
    let mut rng = Rng(seed);
    let mut d = Dataset::new(
        vec!["speed".into(), "accel".into(), "dp_sys".into()],
        "u".into(),
    );
    for _ in 0..n {
        let v = rng.range(-1.2, 1.2);
        let a = rng.range(-4.0, 4.0);
        let dp = rng.range(20.0, 250.0);
        let y = hydraulic_u(v, a, dp) + noise * rng.normal();
        d.push(&[v, a, dp], y).unwrap();
    }
    d
}

/// The project's one RMSE, with the argument order of these tests (prediction first).
pub fn rmse(pred: &[f64], y: &[f64]) -> f64 {
    lomonet::metrics::rmse(y, pred)
}

/// The project's one R², with the argument order of these tests (prediction first).
pub fn r2(pred: &[f64], y: &[f64]) -> f64 {
    lomonet::metrics::r2(y, pred)
}

/// 2-D test process on [0,1]²: y = 1/(0.1+u1) + (2 u2)².
pub fn f2(a: f64, b: f64) -> f64 {
    1.0 / (0.1 + a) + (2.0 * b).powi(2)
}

pub fn data2(n: usize, seed: u64, f: impl Fn(f64, f64) -> f64) -> Dataset {
    let mut rng = Rng(seed);
    let mut d = Dataset::new(vec!["u1".into(), "u2".into()], "y".into());
    for _ in 0..n {
        let (a, b) = (rng.uniform(), rng.uniform());
        d.push(&[a, b], f(a, b)).unwrap();
    }
    d
}

pub fn cfg2(max_models: usize) -> lomonet::TrainConfig {
    lomonet::TrainConfig {
        x_inputs: vec!["u1".into(), "u2".into()],
        z_inputs: vec!["u1".into(), "u2".into()],
        max_models,
        smoothness: 1.2,
        ..Default::default()
    }
}

/// A trained 2-D model with `m` local models on 2000 samples.
pub fn model2(m: usize) -> lomonet::Lmn {
    lomonet::train(&data2(2000, 11, f2), None, &cfg2(m), &mut |_| {}).unwrap()
}
