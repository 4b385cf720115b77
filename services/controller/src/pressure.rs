//! The Δp_sys input of the inverse model: low-passed, and slow to follow a fall.
//!
//! When all three cylinders start together, the LS pump lags the demand and Δp_sys dips to
//! near 0 for about half a second. The inverse model, reading the dip as flow sharing, asks
//! for more opening — but the pump caps the total flow whatever the valves ask, and the
//! command acts a dead time later, when the dip is mostly over: every cylinder then
//! overshoots by a different amount, and the tool leaves its line (measured: the bucket 33 %
//! above its reference 0.3 s into a stroke). Lasting flow sharing (the pump at its power
//! limit) is different: the valves must open further for as long as it lasts. So the input
//! follows a rise at the model's own cut-off (`dp_sys_lowpass_hz`) and a fall only at
//! `fall_hz`: a dip shorter than a second barely moves it, a lasting one is followed within
//! a few seconds.

use excavator::LowPass;

/// The filter (allocation free).
#[derive(Debug, Clone)]
pub struct DpSysInput {
    lowpass: LowPass,
    fall_alpha: f64,
    y: Option<f64>,
}

impl DpSysInput {
    /// At sample period `period_s`, the model's cut-off `lowpass_hz` and the fall rate
    /// `fall_hz` (both > 0; a `fall_hz` at or above `lowpass_hz` follows falls as fast as rises).
    pub fn new(period_s: f64, lowpass_hz: f64, fall_hz: f64) -> Self {
        DpSysInput {
            lowpass: LowPass::new(period_s, lowpass_hz),
            fall_alpha: 1.0 - (-2.0 * std::f64::consts::PI * fall_hz * period_s).exp(),
            y: None,
        }
    }

    /// Feeds one plausible reading [bar] and returns the input to use.
    pub fn update(&mut self, dp_sys: f64) -> f64 {
        let f = self.lowpass.update(dp_sys);
        let y = match self.y {
            Some(y) if f < y => y + self.fall_alpha * (f - y),
            _ => f,
        };
        self.y = Some(y);
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    #[test]
    fn a_short_dip_barely_moves_it_a_lasting_fall_is_followed() {
        let mut f = DpSysInput::new(DT, 3.0, 0.2);
        for _ in 0..200 {
            f.update(25.0);
        }
        // A 0.5 s dip to 0 bar.
        let mut lowest = f64::INFINITY;
        for _ in 0..50 {
            lowest = lowest.min(f.update(0.0));
        }
        // The fall filter alone would end at 25·exp(−2π·0.2·0.5) = 13.3 bar, behind the 3 Hz
        // low-pass a little higher (measured 14.2); the low-pass alone falls to 0.2 bar.
        assert!(lowest > 13.3 && lowest < 15.5, "{lowest}");
        // Rising back is at the low-pass's speed: within 0.5 s near 25 bar again.
        let mut y = 0.0;
        for _ in 0..50 {
            y = f.update(25.0);
        }
        assert!(y > 24.0, "{y}");
        // A lasting fall to 5 bar: after 3 s within 1.5 bar of it (exp(−2π·0.2·3) ≈ 2.3 %).
        for _ in 0..300 {
            y = f.update(5.0);
        }
        assert!((y - 5.0).abs() < 1.5, "{y}");
    }

    #[test]
    fn a_fast_fall_setting_follows_like_the_lowpass() {
        let mut a = DpSysInput::new(DT, 3.0, 1e6);
        let mut b = LowPass::new(DT, 3.0);
        for k in 0..300 {
            let x = if (k / 40) % 2 == 0 { 25.0 } else { 3.0 };
            assert!((a.update(x) - b.update(x)).abs() < 1e-12);
        }
    }
}
