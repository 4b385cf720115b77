//! Weighted least squares for one local linear model on small fixed-size stack arrays.
//!
//! Solves `min Σ_k φ_k (y_k − w₀ − βᵀx_k)² + ridge·(Σφ)·|β|²`: the offset is never
//! penalised. Moments are accumulated around a shift point (the leaf centre) and then
//! centred on the weighted mean, so the normal equations stay well conditioned even for
//! tiny leaves; rank-deficient directions (a constant x input inside a leaf) are dropped.

use crate::MAX_INPUTS;

/// Running Φ-weighted moments of one local model (allocation-free, `Copy`).
#[derive(Debug, Clone, Copy)]
pub struct WlsAccumulator {
    nx: usize,
    shift: [f64; MAX_INPUTS],
    sw: f64,
    sy: f64,
    sx: [f64; MAX_INPUTS],
    sxy: [f64; MAX_INPUTS],
    /// Upper triangle stored full for simplicity: `sxx[a*MAX_INPUTS+b]`, `a ≤ b`.
    sxx: [f64; MAX_INPUTS * MAX_INPUTS],
}

impl WlsAccumulator {
    /// Empty accumulator for `nx ≤ MAX_INPUTS` regressors, accumulating `x − shift`.
    pub fn new(nx: usize, shift: &[f64]) -> Self {
        let mut s = [0.0; MAX_INPUTS];
        s[..nx].copy_from_slice(&shift[..nx]);
        WlsAccumulator {
            nx,
            shift: s,
            sw: 0.0,
            sy: 0.0,
            sx: [0.0; MAX_INPUTS],
            sxy: [0.0; MAX_INPUTS],
            sxx: [0.0; MAX_INPUTS * MAX_INPUTS],
        }
    }

    /// Adds sample `(x, y)` with weight `w ≥ 0`.
    #[inline]
    pub fn add(&mut self, w: f64, x: &[f64], y: f64) {
        let nx = self.nx;
        let mut u = [0.0; MAX_INPUTS];
        for a in 0..nx {
            u[a] = x[a] - self.shift[a];
        }
        self.sw += w;
        self.sy += w * y;
        for a in 0..nx {
            let wu = w * u[a];
            self.sx[a] += wu;
            self.sxy[a] += wu * y;
            for b in a..nx {
                self.sxx[a * MAX_INPUTS + b] += wu * u[b];
            }
        }
    }

    /// [`WlsAccumulator::add`] with the input count fixed at compile time (`NX == nx`), so
    /// the loops unroll; used by the training hot loop.
    #[inline(always)]
    pub fn add_fixed<const NX: usize>(&mut self, w: f64, x: &[f64; NX], y: f64) {
        let mut u = [0.0; NX];
        for a in 0..NX {
            u[a] = x[a] - self.shift[a];
        }
        self.sw += w;
        self.sy += w * y;
        for a in 0..NX {
            let wu = w * u[a];
            self.sx[a] += wu;
            self.sxy[a] += wu * y;
            for b in a..NX {
                self.sxx[a * MAX_INPUTS + b] += wu * u[b];
            }
        }
    }

    /// Sum of weights `Σφ` (the effective number of samples).
    pub fn weight_sum(&self) -> f64 {
        self.sw
    }

    /// Solves for `[w₀, w₁, …, w_nx]` in the caller's (unshifted) x coordinates.
    ///
    /// `None` if the weight sum is not positive or the result is not finite.
    pub fn solve(&self, ridge: f64) -> Option<[f64; MAX_INPUTS + 1]> {
        let nx = self.nx;
        if self.sw.is_nan() || self.sw <= 0.0 || !self.sw.is_finite() {
            return None;
        }
        let mean_u: [f64; MAX_INPUTS] = std::array::from_fn(|a| self.sx[a] / self.sw);
        let mean_y = self.sy / self.sw;
        // Centred normal equations C β = c.
        let mut c = [0.0; MAX_INPUTS * MAX_INPUTS];
        let mut rhs = [0.0; MAX_INPUTS];
        for a in 0..nx {
            rhs[a] = self.sxy[a] - self.sw * mean_u[a] * mean_y;
            for b in a..nx {
                let v = self.sxx[a * MAX_INPUTS + b] - self.sw * mean_u[a] * mean_u[b];
                c[a * MAX_INPUTS + b] = v;
                c[b * MAX_INPUTS + a] = v;
            }
            c[a * MAX_INPUTS + a] += ridge * self.sw;
        }
        let beta = solve_spd_dropping(&mut c, &mut rhs, nx, self.sw);
        let mut w = [0.0; MAX_INPUTS + 1];
        let mut w0 = mean_y;
        for a in 0..nx {
            w[a + 1] = beta[a];
            w0 -= beta[a] * (mean_u[a] + self.shift[a]);
        }
        w[0] = w0;
        if w[..=nx].iter().all(|v| v.is_finite()) {
            Some(w)
        } else {
            None
        }
    }
}

/// Cholesky solve of the symmetric positive semi-definite `a` (row stride `MAX_INPUTS`).
///
/// A pivot below `1e-12·(largest diagonal)` (or below `1e-14·Σφ`) marks a direction the data
/// do not determine; that unknown is set to 0 and removed, as pivoted QR with column
/// dropping would do.
fn solve_spd_dropping(
    a: &mut [f64; MAX_INPUTS * MAX_INPUTS],
    b: &mut [f64; MAX_INPUTS],
    n: usize,
    sw: f64,
) -> [f64; MAX_INPUTS] {
    const S: usize = MAX_INPUTS;
    let mut dmax = 0.0f64;
    for j in 0..n {
        dmax = dmax.max(a[j * S + j]);
    }
    let tol = (1e-12 * dmax).max(1e-14 * sw).max(f64::MIN_POSITIVE);
    let mut dropped = [false; MAX_INPUTS];
    // In-place lower Cholesky: L[j][k] stored in a[j*S+k], k ≤ j.
    for j in 0..n {
        let mut d = a[j * S + j];
        for k in 0..j {
            d -= a[j * S + k] * a[j * S + k];
        }
        if d <= tol || !d.is_finite() {
            dropped[j] = true;
            for i in j..n {
                a[i * S + j] = 0.0;
            }
            continue;
        }
        let l = d.sqrt();
        a[j * S + j] = l;
        for i in j + 1..n {
            let mut s = a[i * S + j];
            for k in 0..j {
                s -= a[i * S + k] * a[j * S + k];
            }
            a[i * S + j] = s / l;
        }
    }
    // Forward then backward substitution, skipping dropped unknowns.
    let mut z = [0.0; MAX_INPUTS];
    for i in 0..n {
        if dropped[i] {
            continue;
        }
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * S + k] * z[k];
        }
        z[i] = s / a[i * S + i];
    }
    let mut x = [0.0; MAX_INPUTS];
    for i in (0..n).rev() {
        if dropped[i] {
            continue;
        }
        let mut s = z[i];
        for k in i + 1..n {
            s -= a[k * S + i] * x[k];
        }
        x[i] = s / a[i * S + i];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_input_matches_closed_form() {
        // Closed form of weighted simple regression.
        let xs = [0.1, 0.4, 0.35, 0.8, 0.9, 0.05];
        let ys = [1.0, 2.5, 2.0, 3.9, 4.4, 0.7];
        let ws = [0.2, 1.0, 0.5, 0.9, 0.1, 0.7];
        let mut acc = WlsAccumulator::new(1, &[0.5]);
        for k in 0..6 {
            acc.add(ws[k], &[xs[k]], ys[k]);
        }
        let sw: f64 = ws.iter().sum();
        let xm = (0..6).map(|k| ws[k] * xs[k]).sum::<f64>() / sw;
        let ym = (0..6).map(|k| ws[k] * ys[k]).sum::<f64>() / sw;
        let sxy: f64 = (0..6).map(|k| ws[k] * (xs[k] - xm) * (ys[k] - ym)).sum();
        let sxx: f64 = (0..6).map(|k| ws[k] * (xs[k] - xm).powi(2)).sum();
        let slope = sxy / sxx;
        let w = acc.solve(0.0).unwrap();
        assert!((w[1] - slope).abs() < 1e-12, "{} vs {slope}", w[1]);
        assert!((w[0] - (ym - slope * xm)).abs() < 1e-12);
    }

    #[test]
    fn exact_linear_data_is_recovered_and_constant_input_dropped() {
        let mut acc = WlsAccumulator::new(3, &[0.0, 0.0, 0.0]);
        for k in 0..50 {
            let a = (k as f64 * 0.37).sin();
            let b = (k as f64 * 0.11).cos();
            // third input constant: not identifiable, must get slope 0, not garbage.
            let y = 2.0 - 3.0 * a + 0.5 * b + 0.0;
            acc.add(1.0 + (k % 3) as f64, &[a, b, 0.7], y);
        }
        let w = acc.solve(0.0).unwrap();
        assert!((w[0] - 2.0).abs() < 1e-10 && (w[1] + 3.0).abs() < 1e-10);
        assert!((w[2] - 0.5).abs() < 1e-10 && w[3] == 0.0, "{w:?}");
    }

    #[test]
    fn ridge_shrinks_slopes_not_offset() {
        let mut acc = WlsAccumulator::new(1, &[0.0]);
        for k in 0..10 {
            let x = k as f64 / 9.0;
            acc.add(1.0, &[x], 5.0 + 2.0 * x);
        }
        let w0 = acc.solve(0.0).unwrap();
        let w1 = acc.solve(10.0).unwrap();
        assert!(w1[1].abs() < w0[1].abs() * 0.1);
        // Offset adapts so the mean prediction stays at the weighted mean of y.
        assert!((w1[0] + w1[1] * 0.5 - 6.0).abs() < 1e-12);
        assert!(WlsAccumulator::new(1, &[0.0]).solve(0.0).is_none());
    }
}
