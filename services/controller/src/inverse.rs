//! The inverse model as the controller uses it: the LMN outside the dead band's data-free gap,
//! and inside it a monotone bridge to the dead-band edge, so a command never has the wrong sign.
//!
//! Training and the learner leave out every sample with |v| < `min_speed` (standing still, as
//! inside the dead band, the command is ambiguous), so the network has no data there and its
//! edge leaves extrapolate: measured, the adapted boom commanded −5 % at +1.5 mm/s where the
//! plant needs +17 %. Inside the gap this module does not evaluate the network at v; it
//! evaluates it at the gap's edges ±g and ±2g of the same side and
//!
//! - estimates the dead-band edge u₀ of that side as the network's secant through g and 2g
//!   extrapolated to v = 0, limited to [0, u(g)] in the side's sign (a concave inverse, as a
//!   progressive valve has, makes the secant overshoot the true edge, so u₀ errs toward moving);
//! - bridges linearly from u₀ at v = 0± to the network at ±g;
//! - and goes to zero linearly over |v| < `g / 4`, so a reference that crosses zero does not
//!   switch between ±u₀ in one tick.
//!
//! The edge follows the weights the learner publishes: it is adapted with them.

use lomonet::Lmn;
use shm_types::MAX_FEATURES;

/// Fraction of the gap over which the command fades to zero at v = 0.
pub const ZERO_BAND_FRACTION: f64 = 0.25;

/// Where `speed` sits in the feature vector, and the gap's half-width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadBandGap {
    /// Index of the `speed` feature.
    pub speed_index: usize,
    /// Half-width of the data-free gap [m/s] (the pipeline's `min_speed`).
    pub half_width: f64,
}

impl DeadBandGap {
    /// The command for features `x` (speed at `speed_index`). Allocation free.
    pub fn command(&self, model: &Lmn, x: &[f64]) -> f64 {
        let g = self.half_width;
        let v = x[self.speed_index];
        let outside = g.is_nan() || g <= 0.0 || !v.is_finite() || v.abs() >= g;
        if outside {
            return model.predict(x);
        }
        let side = if v > 0.0 {
            1.0
        } else if v < 0.0 {
            -1.0
        } else {
            return 0.0;
        };
        let mut at = [0.0; MAX_FEATURES];
        let n = x.len().min(MAX_FEATURES);
        at[..n].copy_from_slice(&x[..n]);
        at[self.speed_index] = side * g;
        let u_g = model.predict(&at[..n]);
        at[self.speed_index] = side * 2.0 * g;
        let u_2g = model.predict(&at[..n]);
        let u_g_side = (side * u_g).max(0.0);
        let u0_side = (side * (2.0 * u_g - u_2g)).clamp(0.0, u_g_side);
        let m = v.abs();
        let z = ZERO_BAND_FRACTION * g;
        let bridged = |m: f64| u0_side + (u_g_side - u0_side) * m / g;
        let u_side = if m >= z {
            bridged(m)
        } else {
            bridged(z) * m / z
        };
        side * u_side
    }
}
