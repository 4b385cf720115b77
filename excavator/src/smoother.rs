//! Local polynomial smoothing of cylinder positions: position, velocity and acceleration from
//! one weighted least-squares cubic fit over ±`half_window` samples.
//!
//! The same linear kernel serves offline (centred on every sample of a recording:
//! [`Smoother::smooth`]) and online with a fixed lag ([`FixedLagSmoother`]: the estimate for the
//! sample `half_window` ticks back, once the samples after it are in). Away from a recording's
//! edges both give identical values, so training, learning and evaluation see the same features.
//!
//! The weights are tricube, (1 − |j/(L+1)|³)³, which keeps the side lobes of the frequency
//! response low. A cubic fit reproduces any cubic exactly (no bias on curved motion); its −3 dB
//! bandwidth is [`Smoother::bandwidth_hz`], computed from the kernel.

use nalgebra::{Matrix4, Vector4};

/// Kernels of one window shape: sample offsets `lo..=hi` around the evaluated sample.
#[derive(Debug, Clone)]
struct Kernel {
    lo: isize,
    /// Position, velocity (per second) and acceleration (per second²) coefficients, one per
    /// offset from `lo`.
    s: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
}

impl Kernel {
    /// Weighted cubic fit over the offsets `lo..=hi` (tricube weights of a window of half-width
    /// `half`), evaluated at offset 0.
    fn new(lo: isize, hi: isize, half: usize, dt: f64) -> Self {
        let h = (half + 1) as f64;
        let mut m = Matrix4::<f64>::zeros();
        let rows: Vec<(f64, Vector4<f64>)> = (lo..=hi)
            .map(|j| {
                let x = j as f64;
                let w = (1.0 - (x.abs() / h).powi(3)).powi(3);
                (w, Vector4::new(1.0, x, x * x, x * x * x))
            })
            .collect();
        for (w, r) in &rows {
            m += *w * r * r.transpose();
        }
        // Fewer than ORDER + 1 points cannot pin a cubic; a short edge falls back to lower
        // effective order through the pseudo-inverse.
        let inv = m
            .try_inverse()
            .unwrap_or_else(|| m.pseudo_inverse(1e-12).unwrap_or_else(|_| Matrix4::zeros()));
        let coef = |row: usize, scale: f64| -> Vec<f64> {
            rows.iter()
                .map(|(w, r)| (inv.row(row) * r)[0] * w * scale)
                .collect()
        };
        Kernel {
            lo,
            s: coef(0, 1.0),
            v: coef(1, 1.0 / dt),
            a: coef(2, 2.0 / (dt * dt)),
        }
    }

    fn apply(&self, x: &[f64], at: usize) -> (f64, f64, f64) {
        let start = (at as isize + self.lo) as usize;
        let mut out = (0.0, 0.0, 0.0);
        for (i, xi) in x[start..start + self.s.len()].iter().enumerate() {
            out.0 += self.s[i] * xi;
            out.1 += self.v[i] * xi;
            out.2 += self.a[i] * xi;
        }
        out
    }
}

/// Smoothed position, velocity and acceleration of a sampled signal.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Smoothed {
    /// Smoothed values.
    pub s: Vec<f64>,
    /// First derivative [unit/s].
    pub v: Vec<f64>,
    /// Second derivative [unit/s²].
    pub a: Vec<f64>,
}

/// A local cubic smoother of half-width `half_window` samples at period `dt`.
#[derive(Debug, Clone)]
pub struct Smoother {
    half: usize,
    dt: f64,
    centre: Kernel,
}

/// A smoother that cannot be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SmootherError {
    /// The half-width must allow a cubic fit and stay short enough to be useful online.
    #[error("smoother half window {0} ticks: must be 2..=200")]
    HalfWindow(usize),
    /// The sample period must be positive and finite.
    #[error("smoother sample period {0} s: must be positive and finite")]
    Period(f64),
}

impl Smoother {
    /// Largest accepted half-width [samples].
    pub const MAX_HALF_WINDOW: usize = 200;

    /// A smoother over ±`half_window` samples at period `dt` [s].
    pub fn new(half_window: usize, dt: f64) -> Result<Self, SmootherError> {
        if !(2..=Self::MAX_HALF_WINDOW).contains(&half_window) {
            return Err(SmootherError::HalfWindow(half_window));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SmootherError::Period(dt));
        }
        let l = half_window as isize;
        Ok(Smoother {
            half: half_window,
            dt,
            centre: Kernel::new(-l, l, half_window, dt),
        })
    }

    /// Half-width [samples]; also the lag of the online [`FixedLagSmoother`].
    pub fn half_window(&self) -> usize {
        self.half
    }

    /// Sample period [s].
    pub fn period(&self) -> f64 {
        self.dt
    }

    /// The lag of the online estimate [s].
    pub fn lag_s(&self) -> f64 {
        self.half as f64 * self.dt
    }

    /// −3 dB bandwidth of the position kernel [Hz] (from its frequency response; the kernel is
    /// symmetric, so its phase is zero).
    pub fn bandwidth_hz(&self) -> f64 {
        let gain = |f: f64| -> f64 {
            let w = 2.0 * std::f64::consts::PI * f * self.dt;
            self.centre
                .s
                .iter()
                .enumerate()
                .map(|(i, c)| c * (w * (i as f64 + self.centre.lo as f64)).cos())
                .sum::<f64>()
        };
        let target = std::f64::consts::FRAC_1_SQRT_2;
        let nyquist = 0.5 / self.dt;
        // The gain falls monotonically through its first −3 dB crossing; bisect on it.
        let (mut lo, mut hi) = (0.0, nyquist);
        let mut f = nyquist / 1000.0;
        while f < nyquist && gain(f) > target {
            lo = f;
            f *= 1.05;
        }
        hi = hi.min(f);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if gain(mid) > target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// Offline: smoothed values and derivatives of every sample, centred where the window fits
    /// and fitted on the available, one-sided window within `half_window` of either edge.
    pub fn smooth(&self, x: &[f64]) -> Smoothed {
        let n = x.len();
        let mut out = Smoothed {
            s: vec![0.0; n],
            v: vec![0.0; n],
            a: vec![0.0; n],
        };
        if n == 0 {
            return out;
        }
        let l = self.half as isize;
        for k in 0..n {
            let lo = (-l).max(-(k as isize));
            let hi = l.min((n - 1 - k) as isize);
            let (s, v, a) = if lo == -l && hi == l {
                self.centre.apply(x, k)
            } else {
                Kernel::new(lo, hi, self.half, self.dt).apply(x, k)
            };
            out.s[k] = s;
            out.v[k] = v;
            out.a[k] = a;
        }
        out
    }
}

/// The online form of [`Smoother`]: fed one sample per tick, it returns the estimate for the
/// sample `half_window` ticks back, exactly the value [`Smoother::smooth`] gives there.
/// Allocation free after construction.
#[derive(Debug, Clone)]
pub struct FixedLagSmoother {
    smoother: Smoother,
    ring: Vec<f64>,
    head: usize,
    filled: usize,
}

impl FixedLagSmoother {
    /// The online form of `smoother`.
    pub fn new(smoother: Smoother) -> Self {
        let len = 2 * smoother.half + 1;
        FixedLagSmoother {
            smoother,
            ring: vec![0.0; len],
            head: 0,
            filled: 0,
        }
    }

    /// The offline smoother this is the online form of.
    pub fn smoother(&self) -> &Smoother {
        &self.smoother
    }

    /// Lag of the estimates [ticks].
    pub fn lag_ticks(&self) -> usize {
        self.smoother.half
    }

    /// Feeds the newest sample; returns (s, v, a) of the sample `lag_ticks` back once the
    /// window is full, else `None`. A non-finite sample restarts the window (it would poison
    /// every estimate it is part of).
    pub fn update(&mut self, x: f64) -> Option<(f64, f64, f64)> {
        if !x.is_finite() {
            self.reset();
            return None;
        }
        self.ring[self.head] = x;
        self.head = (self.head + 1) % self.ring.len();
        self.filled = (self.filled + 1).min(self.ring.len());
        if self.filled < self.ring.len() {
            return None;
        }
        // The oldest sample sits at `head`; the kernel runs from offset −L (oldest) to +L.
        let k = &self.smoother.centre;
        let mut out = (0.0, 0.0, 0.0);
        let n = self.ring.len();
        for i in 0..n {
            let xi = self.ring[(self.head + i) % n];
            out.0 += k.s[i] * xi;
            out.1 += k.v[i] * xi;
            out.2 += k.a[i] * xi;
        }
        Some(out)
    }

    /// Forgets every sample.
    pub fn reset(&mut self) {
        self.filled = 0;
        self.head = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cubic(t: f64) -> (f64, f64, f64) {
        (
            0.3 + 0.2 * t - 0.5 * t * t + 0.1 * t * t * t,
            0.2 - t + 0.3 * t * t,
            -1.0 + 0.6 * t,
        )
    }

    #[test]
    fn a_cubic_is_reproduced_exactly_centred_and_at_the_edges() {
        let dt = 0.01;
        let sm = Smoother::new(25, dt).unwrap();
        let t: Vec<f64> = (0..300).map(|k| k as f64 * dt).collect();
        let x: Vec<f64> = t.iter().map(|&t| cubic(t).0).collect();
        let out = sm.smooth(&x);
        for (k, &tk) in t.iter().enumerate() {
            let (s, v, a) = cubic(tk);
            assert!((out.s[k] - s).abs() < 1e-9, "s at {k}");
            assert!((out.v[k] - v).abs() < 1e-7, "v at {k}: {} vs {v}", out.v[k]);
            assert!((out.a[k] - a).abs() < 1e-5, "a at {k}: {} vs {a}", out.a[k]);
        }
    }

    #[test]
    fn online_equals_offline_with_the_documented_lag() {
        let dt = 0.01;
        let sm = Smoother::new(20, dt).unwrap();
        let x: Vec<f64> = (0..500)
            .map(|k| (k as f64 * 0.037).sin() + 0.01 * ((k * 7919) % 13) as f64)
            .collect();
        let off = sm.smooth(&x);
        let mut on = FixedLagSmoother::new(sm.clone());
        assert_eq!(on.lag_ticks(), 20);
        for (k, &xk) in x.iter().enumerate() {
            match on.update(xk) {
                None => assert!(k < 40, "no estimate at {k}"),
                Some((s, v, a)) => {
                    let j = k - 20;
                    assert!((s - off.s[j]).abs() < 1e-12);
                    assert!((v - off.v[j]).abs() < 1e-9);
                    assert!((a - off.a[j]).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn bandwidth_falls_with_the_window_and_matches_the_response() {
        let dt = 0.01;
        let b10 = Smoother::new(10, dt).unwrap().bandwidth_hz();
        let b25 = Smoother::new(25, dt).unwrap().bandwidth_hz();
        let b50 = Smoother::new(50, dt).unwrap().bandwidth_hz();
        assert!(b10 > b25 && b25 > b50, "{b10} {b25} {b50}");
        // A sine at the bandwidth comes out at 1/√2 of its amplitude.
        let sm = Smoother::new(25, dt).unwrap();
        let x: Vec<f64> = (0..2000)
            .map(|k| (2.0 * std::f64::consts::PI * b25 * k as f64 * dt).sin())
            .collect();
        let out = sm.smooth(&x);
        let peak = out.s[500..1500].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(
            (peak - std::f64::consts::FRAC_1_SQRT_2).abs() < 0.01,
            "{peak}"
        );
    }

    #[test]
    fn a_non_finite_sample_restarts_the_window() {
        let mut on = FixedLagSmoother::new(Smoother::new(3, 0.01).unwrap());
        for _ in 0..7 {
            on.update(1.0);
        }
        assert!(on.update(1.0).is_some());
        assert!(on.update(f64::NAN).is_none());
        for _ in 0..6 {
            assert!(on.update(1.0).is_none());
        }
        let (s, v, _) = on.update(1.0).unwrap();
        assert!((s - 1.0).abs() < 1e-12 && v.abs() < 1e-9);
    }

    #[test]
    fn bad_settings_are_refused() {
        assert_eq!(
            Smoother::new(1, 0.01).unwrap_err(),
            SmootherError::HalfWindow(1)
        );
        assert_eq!(
            Smoother::new(10, 0.0).unwrap_err(),
            SmootherError::Period(0.0)
        );
    }
}
