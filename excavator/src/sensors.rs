//! Sensor model: what hardware would publish — positions and pressures with seeded Gaussian
//! noise and quantisation. Velocities are never measured; they are estimated
//! ([`crate::estimation`]).

use crate::machine::SensorNoise;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One sensor sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Measurement {
    /// Plant time of the sample [s].
    pub time: f64,
    /// Cylinder lengths [m].
    pub s: [f64; 3],
    /// Piston-side pressures [bar].
    pub p_a: [f64; 3],
    /// Rod-side pressures [bar].
    pub p_b: [f64; 3],
    /// Pump pressure [bar].
    pub p_pump: f64,
    /// Load-sensing pressure [bar].
    pub p_ls: f64,
    /// Δp_sys = p_pump − p_ls from the two measured pressures [bar].
    pub dp_sys: f64,
}

/// Standard normal sampler (Box–Muller; keeps the spare so each pair of uniforms gives two).
#[derive(Debug, Clone)]
pub struct Gaussian {
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl Gaussian {
    /// Seeded sampler on its own ChaCha8 stream.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Gaussian { rng, spare: None }
    }

    /// Next N(0, 1) sample.
    pub fn sample(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        // u1 in (0, 1] so ln is finite.
        let u1: f64 = 1.0 - self.rng.gen::<f64>();
        let u2: f64 = self.rng.gen::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

fn quantise(x: f64, q: f64) -> f64 {
    if q > 0.0 {
        (x / q).round() * q
    } else {
        x
    }
}

/// Noise and quantisation for every published signal.
#[derive(Debug, Clone)]
pub struct SensorModel {
    params: SensorNoise,
    noise: Gaussian,
}

impl SensorModel {
    /// Sensor model with its own noise stream.
    pub fn new(params: &SensorNoise, seed: u64) -> Self {
        SensorModel {
            params: params.clone(),
            noise: Gaussian::new(seed, 7),
        }
    }

    /// Measured cylinder length.
    pub fn position(&mut self, s: f64) -> f64 {
        let n = self.noise.sample() * self.params.position_noise_m;
        quantise(s + n, self.params.position_quantum_m)
    }

    /// Measured pressure (never negative: gauge sensors).
    pub fn pressure(&mut self, p: f64) -> f64 {
        let n = self.noise.sample() * self.params.pressure_noise_bar;
        quantise(p + n, self.params.pressure_quantum_bar).max(0.0)
    }

    /// Sample every sensor from true values.
    pub fn measure(
        &mut self,
        time: f64,
        s: [f64; 3],
        p_a: [f64; 3],
        p_b: [f64; 3],
        p_pump: f64,
        p_ls: f64,
    ) -> Measurement {
        let mut m = Measurement {
            time,
            ..Default::default()
        };
        for i in 0..3 {
            m.s[i] = self.position(s[i]);
            m.p_a[i] = self.pressure(p_a[i]);
            m.p_b[i] = self.pressure(p_b[i]);
        }
        m.p_pump = self.pressure(p_pump);
        m.p_ls = self.pressure(p_ls);
        m.dp_sys = m.p_pump - m.p_ls;
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_moments() {
        let mut g = Gaussian::new(1, 0);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let x = g.sample();
            s1 += x;
            s2 += x * x;
        }
        let mean = s1 / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
    }

    #[test]
    fn position_noise_level_and_quantum() {
        let p = SensorNoise {
            position_noise_m: 5e-4,
            position_quantum_m: 1e-4,
            pressure_noise_bar: 1.0,
            pressure_quantum_bar: 0.1,
        };
        let mut m = SensorModel::new(&p, 3);
        let n = 50_000;
        let mut s2 = 0.0;
        for _ in 0..n {
            let y = m.position(2.0);
            let k = y / 1e-4;
            assert!((k - k.round()).abs() < 1e-6);
            s2 += (y - 2.0).powi(2);
        }
        let rms = (s2 / n as f64).sqrt();
        assert!((rms - 5e-4).abs() < 3e-5, "{rms}");
    }
}
