//! The inverse model as the controller uses it: the LMN outside the dead band's data-free gap,
//! and inside it a monotone bridge to the dead-band edge, so a command never has the wrong sign.
//!
//! Training and the learner leave out every sample with |v| < `min_speed` (standing still, as
//! inside the dead band, the command is ambiguous), so the network has no data there and its
//! edge leaves extrapolate: measured, the adapted boom commanded −5 % at +1.5 mm/s where the
//! plant needs +17 %. Near the gap the network is not evaluated at v either: over the bridged
//! stretch |v| < w = `BRIDGE_WIDTH`·g (the gap and the sparse samples just beyond it) this module
//! evaluates the network at ±w and ±2w of the same side and
//!
//! - estimates the dead-band edge u₀ of that side as the network's secant through w and 2w
//!   extrapolated to v = 0, limited to [0, u(w)] in the side's sign (a concave inverse, as a
//!   progressive valve has, makes the secant overshoot the true edge, so u₀ errs toward moving);
//! - bridges linearly from u₀ at v = 0± to the network at ±w;
//! - and goes to zero linearly over |v| < `g / 4`, so a reference that crosses zero does not
//!   switch between ±u₀ in one tick.
//!
//! The edge follows the weights the learner publishes: it is adapted with them.

use lomonet::Lmn;
use shm_types::MAX_FEATURES;

/// Fraction of the gap over which the command fades to zero at v = 0.
pub const ZERO_BAND_FRACTION: f64 = 0.25;

/// Half-width of the bridged stretch, in gap half-widths. At the gap's edge the network rests on
/// the fewest samples and often on a local model's boundary: on xcav12's adapted arm it read
/// 4.7 % at +g and 33.6 % at +1.2g, so the secant through g and 2g put the edge at 0. Read at
/// 2g and 4g it is where the data are dense. Measured (four tuning machines, seed 7, bridged
/// to g → 2g): max height error 1.60 / 1.75 / 1.61 / 1.61 → 1.60 / 1.10 / 1.49 / 1.29 cm,
/// boom feed-forward tracking 6.0 / 7.4 / 6.1 / 8.0 → 4.9 / 6.3 / 4.9 / 7.1 % (docs/decisions.md).
pub const BRIDGE_WIDTH: f64 = 2.0;

/// Where `speed` sits in the feature vector, and the gap's half-width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadBandGap {
    /// Index of the `speed` feature.
    pub speed_index: usize,
    /// Half-width of the data-free gap [m/s] (the pipeline's `min_speed`).
    pub half_width: f64,
}

/// Where a feature vector's speed lies relative to the bridged stretch.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Where {
    /// Outside the bridged stretch (or no gap): the network itself.
    Outside,
    /// Exactly v = 0: command 0.
    Zero,
    /// Inside the bridged stretch on this side (±1).
    Inside(f64),
}

impl DeadBandGap {
    /// The gap of `model`'s `speed` input, `min_speed` (the feature pipeline's) wide on each
    /// side; `None` for a model without a speed input.
    pub fn of(model: &Lmn, min_speed: f64) -> Option<Self> {
        model
            .feature_names()
            .iter()
            .position(|n| n == "speed")
            .map(|speed_index| DeadBandGap {
                speed_index,
                half_width: min_speed,
            })
    }

    /// The command for features `x` (speed at `speed_index`). Allocation free.
    pub fn command(&self, model: &Lmn, x: &[f64]) -> f64 {
        match self.place(x) {
            Where::Outside => model.predict(x),
            Where::Zero => 0.0,
            Where::Inside(side) => {
                let (u_w, u_2w) = self.edges(model, x, side);
                self.bridge(x[self.speed_index], side, u_w, u_2w)
            }
        }
    }

    /// [`command`](Self::command) at `x` and at `y`, two feature vectors that differ only in
    /// their speed (the feed-forward and the speed loop's corrected reference): when both lie
    /// inside the bridged stretch on one side, the network is read at its ends once for both. The same
    /// values as two calls, bit for bit. Allocation free.
    pub fn command_pair(&self, model: &Lmn, x: &[f64], y: &[f64]) -> (f64, f64) {
        match (self.place(x), self.place(y)) {
            (Where::Inside(a), Where::Inside(b)) if a == b => {
                let (u_w, u_2w) = self.edges(model, x, a);
                let i = self.speed_index;
                (
                    self.bridge(x[i], a, u_w, u_2w),
                    self.bridge(y[i], a, u_w, u_2w),
                )
            }
            _ => (self.command(model, x), self.command(model, y)),
        }
    }

    /// Half-width of the bridged stretch.
    fn bridge_width(&self) -> f64 {
        BRIDGE_WIDTH * self.half_width
    }

    fn place(&self, x: &[f64]) -> Where {
        let w = self.bridge_width();
        let v = x[self.speed_index];
        let outside = w.is_nan() || w <= 0.0 || !v.is_finite() || v.abs() >= w;
        if outside {
            Where::Outside
        } else if v > 0.0 {
            Where::Inside(1.0)
        } else if v < 0.0 {
            Where::Inside(-1.0)
        } else {
            Where::Zero
        }
    }

    /// The network at the bridge's end ±w and at ±2w on `side`, the other features as in `x`.
    fn edges(&self, model: &Lmn, x: &[f64], side: f64) -> (f64, f64) {
        let w = self.bridge_width();
        let mut at = [0.0; MAX_FEATURES];
        let n = x.len().min(MAX_FEATURES);
        at[..n].copy_from_slice(&x[..n]);
        at[self.speed_index] = side * w;
        let u_w = model.predict(&at[..n]);
        at[self.speed_index] = side * 2.0 * w;
        let u_2w = model.predict(&at[..n]);
        (u_w, u_2w)
    }

    /// The bridged command at speed `v` inside the bridged stretch on `side`, from the
    /// network at its ends.
    fn bridge(&self, v: f64, side: f64, u_w: f64, u_2w: f64) -> f64 {
        let w = self.bridge_width();
        let u_w_side = (side * u_w).max(0.0);
        let u0_side = (side * (2.0 * u_w - u_2w)).clamp(0.0, u_w_side);
        let m = v.abs();
        let z = ZERO_BAND_FRACTION * self.half_width;
        let bridged = |m: f64| u0_side + (u_w_side - u0_side) * m / w;
        let u_side = if m >= z {
            bridged(m)
        } else {
            bridged(z) * m / z
        };
        side * u_side
    }
}

/// How far a sweep of the inverse may fall back while v rises [% of full deflection]: outside
/// the gap the network's own flat stretches wobble by about 0.001 %.
pub const MONOTONE_SLACK: f64 = 0.01;

/// Points of [`DeadBandGap::sweep`].
pub const SWEEP_POINTS: i32 = 400;

impl DeadBandGap {
    /// (v, command) along v across twice the bridged stretch (±4× the gap) — the stretch and the
    /// network beyond it as far as the bridge reads it — with the other features as in `x`.
    /// Allocates the result.
    pub fn sweep(&self, model: &Lmn, x: &[f64]) -> Vec<(f64, f64)> {
        let mut x = x.to_vec();
        (-SWEEP_POINTS..=SWEEP_POINTS)
            .map(|k| {
                let v = f64::from(k) * 2.0 * self.bridge_width() / f64::from(SWEEP_POINTS);
                x[self.speed_index] = v;
                (v, self.command(model, &x))
            })
            .collect()
    }
}

/// A sweep point whose command is non-finite or has the wrong sign (or is not 0 at v = 0).
fn wrong_sign(&(v, u): &(f64, f64)) -> bool {
    !u.is_finite() || u * v < 0.0 || (v == 0.0 && u != 0.0)
}

/// Whether sweep point `i` falls by more than [`MONOTONE_SLACK`] from the point before.
fn falls_at(sweep: &[(f64, f64)], i: usize) -> bool {
    i > 0 && sweep[i].1 < sweep[i - 1].1 - MONOTONE_SLACK
}

/// Points of a sweep (each counted once) whose command is non-finite, has the wrong sign (or is
/// not 0 at v = 0), or falls by more than [`MONOTONE_SLACK`] from the point before.
pub fn violations(sweep: &[(f64, f64)]) -> usize {
    (0..sweep.len())
        .filter(|&i| wrong_sign(&sweep[i]) || falls_at(sweep, i))
        .count()
}

/// Points of a sweep whose command is non-finite or has the wrong sign (or is not 0 at v = 0).
pub fn wrong_signs(sweep: &[(f64, f64)]) -> usize {
    sweep.iter().filter(|p| wrong_sign(p)).count()
}

/// Points of a sweep that fall by more than [`MONOTONE_SLACK`] from the point before.
pub fn falls(sweep: &[(f64, f64)]) -> usize {
    (0..sweep.len()).filter(|&i| falls_at(sweep, i)).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn violations_count_wrong_signs_and_falls() {
        assert_eq!(violations(&[(-1.0, -2.0), (0.0, 0.0), (1.0, 2.0)]), 0);
        assert_eq!(violations(&[(-1.0, 1.0), (0.0, 0.0), (1.0, 2.0)]), 2); // wrong sign; falls to 0
        assert_eq!(violations(&[(0.0, 0.5), (1.0, 0.4)]), 2); // not 0 at 0; falls
        assert_eq!(violations(&[(-1.0, -1.0), (1.0, -2.0)]), 1); // both at one point: once
        assert_eq!(
            violations(&[(1.0, 2.0), (2.0, 2.0 - MONOTONE_SLACK / 2.0)]),
            0
        );
        assert_eq!(violations(&[(1.0, f64::NAN)]), 1);
    }

    #[test]
    fn wrong_signs_and_falls_are_counted_apart() {
        let sweep = [(-1.0, 1.0), (0.0, 0.0), (1.0, 2.0), (2.0, 1.0)];
        assert_eq!((wrong_signs(&sweep), falls(&sweep)), (1, 2)); // +1 at −1; to 0 and to 1
        assert_eq!(violations(&sweep), 3);
        let fine = [(-1.0, -2.0), (0.0, 0.0), (1.0, 2.0)];
        assert_eq!((wrong_signs(&fine), falls(&fine)), (0, 0));
    }

    /// A small network with a dead band: u jumps by ±20 % at v = 0.
    fn model() -> Lmn {
        let names = vec!["speed".to_string(), "dp_sys".to_string()];
        let mut d = lomonet::Dataset::new(names.clone(), "u".into());
        for i in 0..1500 {
            let v = (i as f64 * 0.37).sin() * 0.2;
            if v.abs() < 0.004 {
                continue;
            }
            let dp = 10.0 + 15.0 * ((i as f64 * 0.07).sin() + 1.0) / 2.0;
            d.push(&[v, dp], 300.0 * v + 20.0 * v.signum() - 0.3 * dp)
                .expect("finite sample");
        }
        let cfg = lomonet::TrainConfig {
            x_inputs: names.clone(),
            z_inputs: names,
            max_models: 6,
            ..lomonet::TrainConfig::default()
        };
        lomonet::train(&d, None, &cfg, &mut |_| {}).expect("trains")
    }

    #[test]
    fn a_pair_is_two_commands_bit_for_bit() {
        let m = model();
        let gap = DeadBandGap {
            speed_index: 0,
            half_width: 0.004,
        };
        let speeds = [
            -0.01, -0.004, -0.003, -0.0005, -1e-6, 0.0, 1e-6, 0.0005, 0.002, 0.004, 0.02,
        ];
        let mut shared = 0;
        for &a in &speeds {
            for &b in &speeds {
                let (x, y) = ([a, 17.0], [b, 17.0]);
                let (ua, ub) = gap.command_pair(&m, &x, &y);
                assert_eq!(ua.to_bits(), gap.command(&m, &x).to_bits(), "{a} with {b}");
                assert_eq!(ub.to_bits(), gap.command(&m, &y).to_bits(), "{b} with {a}");
                shared += usize::from(
                    gap.place(&x) == gap.place(&y)
                        && gap.place(&x) != Where::Outside
                        && gap.place(&x) != Where::Zero,
                );
            }
        }
        // Both inside the bridged stretch (|v| < 2 × 4 mm/s) on one side: 4 × 4 per side.
        assert_eq!(shared, 32);
    }
}
