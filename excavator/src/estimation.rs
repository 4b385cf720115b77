//! Velocity and acceleration from noisy sampled positions, and Δp filtering.
//!
//! * [`CausalEstimator`] — online: a third-order Butterworth state-variable filter (SVF), exactly
//!   discretised. Its states are the filtered position and its first two derivatives, so v and a
//!   come out without numerical differentiation. The price is a documented, constant low-frequency
//!   lag ([`CausalEstimator::lag`]) that the learner aligns its samples with.
//! * [`zero_phase_derivatives`] — offline: forward-backward Butterworth then central differences,
//!   no lag.
//! * [`LowPass`] — first-order filter for pressures.

use nalgebra::{SMatrix, Vector3};

/// exp(M) by scaling and squaring with a Taylor series (M small after scaling).
fn expm<const N: usize>(m: SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    let norm = m.iter().fold(0.0f64, |acc, x| acc.max(x.abs())) * 4.0;
    let mut k = 0;
    let mut scale = 1.0;
    while norm * scale > 0.1 {
        scale *= 0.5;
        k += 1;
    }
    let a = m * scale;
    let mut term = SMatrix::<f64, N, N>::identity();
    let mut sum = SMatrix::<f64, N, N>::identity();
    for n in 1..=14 {
        term = term * a / n as f64;
        sum += term;
    }
    for _ in 0..k {
        sum = sum * sum;
    }
    sum
}

/// Causal velocity / acceleration estimator for one cylinder, sampled at a fixed period.
///
/// Transfer function from position to the filtered position state:
/// ω³ / (s³ + 2ω s² + 2ω² s + ω³) (Butterworth), v and a are its derivatives.
#[derive(Debug, Clone)]
pub struct CausalEstimator {
    phi: [[f64; 3]; 3],
    /// Response to the within-sample ramp s_k − s_{k−1}.
    gamma: [f64; 3],
    /// Previous input sample.
    prev: f64,
    x: [f64; 3],
    initialised: bool,
    lag: f64,
    dt: f64,
    omega: f64,
    rejected: u64,
}

impl CausalEstimator {
    /// Estimator at sample period `dt` [s] with bandwidth `bandwidth_hz` (−3 dB of the position
    /// filter). Non-positive or non-finite arguments fall back to 10 ms / 5 Hz.
    pub fn new(dt: f64, bandwidth_hz: f64) -> Self {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.01 };
        let f = if bandwidth_hz.is_finite() && bandwidth_hz > 0.0 {
            bandwidth_hz
        } else {
            5.0
        };
        let w = 2.0 * std::f64::consts::PI * f;
        // Ramp-invariant (first-order-hold) discretisation: between samples the input is the
        // straight line from s_{k-1} to s_k, so ramps are tracked exactly. Augmented
        // [[A, B, 0], [0, 0, 1/T], [0, 0, 0]]·T, in states scaled by diag(1, 1/ω, 1/ω²) so every
        // entry is O(ω·T); exp gives Φ, the hold input Γ0 and the ramp input Γ1.
        let wd = w * dt;
        let mut m = SMatrix::<f64, 5, 5>::zeros();
        m[(0, 1)] = wd;
        m[(1, 2)] = wd;
        m[(2, 0)] = -wd;
        m[(2, 1)] = -2.0 * wd;
        m[(2, 2)] = -2.0 * wd;
        m[(2, 3)] = wd;
        m[(3, 4)] = 1.0;
        let e = expm(m);
        let mut phi = [[0.0; 3]; 3];
        let mut gamma = [0.0; 3];
        for r in 0..3 {
            for c in 0..3 {
                phi[r][c] = e[(r, c)] * w.powi(r as i32 - c as i32);
            }
            gamma[r] = e[(r, 4)] * w.powi(r as i32);
        }
        let mut est = CausalEstimator {
            phi,
            gamma,
            x: [0.0; 3],
            prev: 0.0,
            initialised: false,
            lag: 0.0,
            dt,
            omega: w,
            rejected: 0,
        };
        est.lag = est.ramp_lag();
        est
    }

    /// Steady-state lag on a ramp: the filtered position trails the input by `lag`·slope.
    fn ramp_lag(&self) -> f64 {
        let mut e = self.clone();
        e.reset(0.0);
        let settle = (40.0 / (self.omega * self.dt)) as usize + 200;
        let mut t = 0.0;
        for k in 0..settle.min(1_000_000) {
            t = k as f64 * self.dt;
            e.step(t);
        }
        // Δ between input ramp (slope 1) and the filtered position.
        t - e.x[0]
    }

    fn step(&mut self, s: f64) {
        // x_k = Φ·x_{k−1} + Γ0·s_{k−1} + Γ1·(s_k − s_{k−1}) with Γ0 = e0 − Φ·e0 (a constant input is
        // a fixed point at [s, 0, 0]). Written in deviations from s_{k−1} so a large position
        // does not eat the precision of its small changes.
        let x = self.x;
        let d = self.prev - x[0];
        let ds = s - self.prev;
        let mut n = [0.0; 3];
        for (r, nr) in n.iter_mut().enumerate() {
            *nr = -self.phi[r][0] * d
                + self.phi[r][1] * x[1]
                + self.phi[r][2] * x[2]
                + self.gamma[r] * ds;
        }
        n[0] += self.prev;
        self.x = n;
        self.prev = s;
    }

    /// Feed one position sample; returns (v, a). The first sample initialises the filter at rest.
    /// A non-finite sample is rejected (counted) and the filter coasts on its last input.
    pub fn update(&mut self, s: f64) -> (f64, f64) {
        if !s.is_finite() {
            self.rejected += 1;
            if self.initialised {
                // Coast: hold the filtered position as the input.
                let hold = self.x[0];
                self.step(hold);
            }
            return (self.x[1], self.x[2]);
        }
        if !self.initialised {
            self.reset(s);
        }
        self.step(s);
        (self.x[1], self.x[2])
    }

    /// Low-frequency lag of the estimates behind the true signal [s]
    /// (2/ω of the Butterworth, measured on a ramp at construction).
    pub fn lag(&self) -> f64 {
        self.lag
    }

    /// Restart at rest at position `s`.
    pub fn reset(&mut self, s: f64) {
        let s0 = if s.is_finite() { s } else { 0.0 };
        self.x = [s0, 0.0, 0.0];
        self.prev = s0;
        self.initialised = s.is_finite();
    }

    /// Filtered position (lagged by [`Self::lag`]).
    pub fn position(&self) -> f64 {
        self.x[0]
    }

    /// Number of rejected (non-finite) samples.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Current state (filtered position, velocity, acceleration).
    pub fn state(&self) -> Vector3<f64> {
        Vector3::new(self.x[0], self.x[1], self.x[2])
    }
}

/// Second-order Butterworth low-pass biquad (bilinear transform with pre-warping).
#[derive(Debug, Clone, Copy)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
}

impl Biquad {
    fn butter_lowpass(dt: f64, fc: f64) -> Self {
        let fs = 1.0 / dt;
        let fc = fc.min(0.45 * fs);
        let k = (std::f64::consts::PI * fc / fs).tan();
        let q = std::f64::consts::FRAC_1_SQRT_2;
        let norm = 1.0 / (1.0 + k / q + k * k);
        let b0 = k * k * norm;
        Biquad {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm],
        }
    }

    /// Filter in place, starting from the steady state of the first sample.
    fn run(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let (mut x1, mut x2, mut y1, mut y2) = (x0, x0, x0, x0);
        for v in x.iter_mut() {
            let y =
                self.b[0] * *v + self.b[1] * x1 + self.b[2] * x2 - self.a[0] * y1 - self.a[1] * y2;
            x2 = x1;
            x1 = *v;
            y2 = y1;
            y1 = y;
            *v = y;
        }
    }
}

/// Forward-backward (zero-phase) Butterworth low-pass with odd reflection padding at both ends.
pub fn zero_phase_lowpass(s: &[f64], dt: f64, cutoff_hz: f64) -> Vec<f64> {
    let n = s.len();
    if n < 3 || !(dt.is_finite() && dt > 0.0 && cutoff_hz.is_finite() && cutoff_hz > 0.0) {
        return s.to_vec();
    }
    let bq = Biquad::butter_lowpass(dt, cutoff_hz);
    let pad = ((3.0 / (cutoff_hz * dt)) as usize).clamp(3, n - 1);
    let mut x = Vec::with_capacity(n + 2 * pad);
    // Odd reflection keeps value and slope continuous at the ends.
    for k in (1..=pad).rev() {
        x.push(2.0 * s[0] - s[k]);
    }
    x.extend_from_slice(s);
    for k in 1..=pad {
        x.push(2.0 * s[n - 1] - s[n - 1 - k]);
    }
    bq.run(&mut x);
    x.reverse();
    bq.run(&mut x);
    x.reverse();
    x[pad..pad + n].to_vec()
}

fn gradient(y: &[f64], dt: f64) -> Vec<f64> {
    let n = y.len();
    let mut d = vec![0.0; n];
    if n < 2 {
        return d;
    }
    d[0] = (y[1] - y[0]) / dt;
    d[n - 1] = (y[n - 1] - y[n - 2]) / dt;
    for k in 1..n - 1 {
        d[k] = (y[k + 1] - y[k - 1]) / (2.0 * dt);
    }
    d
}

/// Offline velocity and acceleration: zero-phase low-pass of the positions at `cutoff_hz`, then
/// central differences (the derivative of a zero-phase-filtered signal stays zero-phase).
pub fn zero_phase_derivatives(s: &[f64], dt: f64, cutoff_hz: f64) -> (Vec<f64>, Vec<f64>) {
    if s.is_empty() || !(dt.is_finite() && dt > 0.0) {
        return (vec![0.0; s.len()], vec![0.0; s.len()]);
    }
    let f = zero_phase_lowpass(s, dt, cutoff_hz);
    let v = gradient(&f, dt);
    // Differencing amplifies noise again; smooth the velocity before the second derivative.
    let vf = zero_phase_lowpass(&v, dt, cutoff_hz);
    let a = gradient(&vf, dt);
    (v, a)
}

/// First-order low-pass for Δp and other pressures.
#[derive(Debug, Clone, Copy)]
pub struct LowPass {
    alpha: f64,
    y: f64,
    initialised: bool,
    cutoff_hz: f64,
}

impl LowPass {
    /// Low-pass at sample period `dt` [s] and cutoff `cutoff_hz` (exact discretisation).
    pub fn new(dt: f64, cutoff_hz: f64) -> Self {
        let alpha = if dt > 0.0 && cutoff_hz > 0.0 && dt.is_finite() && cutoff_hz.is_finite() {
            1.0 - (-2.0 * std::f64::consts::PI * cutoff_hz * dt).exp()
        } else {
            1.0
        };
        LowPass {
            alpha,
            y: 0.0,
            initialised: false,
            cutoff_hz,
        }
    }

    /// Feed one sample; the first initialises the output. Non-finite samples are ignored.
    pub fn update(&mut self, x: f64) -> f64 {
        if !x.is_finite() {
            return self.y;
        }
        if !self.initialised {
            self.y = x;
            self.initialised = true;
        } else {
            self.y += self.alpha * (x - self.y);
        }
        self.y
    }

    /// Current output.
    pub fn value(&self) -> f64 {
        self.y
    }

    /// Low-frequency lag 1/(2π f_c) [s].
    pub fn lag(&self) -> f64 {
        1.0 / (2.0 * std::f64::consts::PI * self.cutoff_hz)
    }

    /// Restart at `x`.
    pub fn reset(&mut self, x: f64) {
        self.y = x;
        self.initialised = x.is_finite();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svf_tracks_a_ramp_with_its_lag() {
        let dt = 0.01;
        let mut e = CausalEstimator::new(dt, 5.0);
        let w = 2.0 * std::f64::consts::PI * 5.0;
        // The ramp-invariant discretisation keeps the continuous Butterworth lag 2/ω.
        assert!((e.lag() - 2.0 / w).abs() < 1e-9, "lag {}", e.lag());
        let mut out = (0.0, 0.0);
        for k in 0..500 {
            out = e.update(0.2 * k as f64 * dt);
        }
        assert!((out.0 - 0.2).abs() < 1e-9, "{out:?}");
        assert!(out.1.abs() < 1e-9);
        assert!((0.2 * 499.0 * dt - e.position() - 0.2 * e.lag()).abs() < 1e-9);
    }

    #[test]
    fn svf_recovers_parabola_acceleration() {
        let dt = 0.01;
        let mut e = CausalEstimator::new(dt, 8.0);
        let mut a = 0.0;
        for k in 0..800 {
            let t = k as f64 * dt;
            a = e.update(0.5 * 0.3 * t * t).1;
        }
        assert!((a - 0.3).abs() < 3e-4, "{a}");
    }

    #[test]
    fn nan_sample_is_rejected() {
        let mut e = CausalEstimator::new(0.01, 5.0);
        e.update(1.0);
        let (v, a) = e.update(f64::NAN);
        assert!(v.is_finite() && a.is_finite());
        assert_eq!(e.rejected(), 1);
    }

    #[test]
    fn zero_phase_derivative_of_sine_has_no_lag() {
        let dt = 0.01;
        let f = 0.5;
        let w = 2.0 * std::f64::consts::PI * f;
        let s: Vec<f64> = (0..2000).map(|k| (w * k as f64 * dt).sin()).collect();
        let (v, a) = zero_phase_derivatives(&s, dt, 5.0);
        let mut ev: f64 = 0.0;
        let mut ea: f64 = 0.0;
        for k in 200..1800 {
            let t = k as f64 * dt;
            ev = ev.max((v[k] - w * (w * t).cos()).abs());
            ea = ea.max((a[k] + w * w * (w * t).sin()).abs());
        }
        assert!(ev < 0.01 * w, "{ev}");
        assert!(ea < 0.02 * w * w, "{ea}");
    }

    #[test]
    fn lowpass_converges() {
        let mut lp = LowPass::new(0.01, 2.0);
        assert_eq!(lp.update(5.0), 5.0);
        for _ in 0..300 {
            lp.update(10.0);
        }
        assert!((lp.value() - 10.0).abs() < 1e-6);
        assert!(lp.update(f64::NAN).is_finite());
    }
}
