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
//!
//! Optionally (`ahead_s` > 0) the input leads the pump's recovery: while Δp_sys climbs back
//! towards the level it came from, the input is the reading extrapolated along its (low-
//! passed) slope to the instant the command acts, never above that level. A command made
//! while Δp_sys recovers acts when the pump has caught up further; read at the present level
//! it asks for flow sharing that is over by then, and the cylinder overshoots.

use excavator::LowPass;

/// The filter (allocation free).
#[derive(Debug, Clone)]
pub struct DpSysInput {
    lowpass: LowPass,
    fall_alpha: f64,
    y: Option<f64>,
    ahead: Option<Ahead>,
}

/// The recovery lead's state.
#[derive(Debug, Clone)]
struct Ahead {
    ahead_s: f64,
    slope: LowPass,
    last: Option<f64>,
    level: f64,
    period_s: f64,
}

/// The level Δp_sys came from decays at this rate [bar/s]: a stroke-start dip (about a
/// second) leaves it within half a bar, a lasting fall is the new level within a minute.
const LEVEL_DECAY_BAR_PER_S: f64 = 0.5;
/// The lead applies only this far below the level [bar]: at the level, sensor noise on the
/// slope would only bias the input upwards.
const LEAD_BELOW_LEVEL_BAR: f64 = 2.0;

impl DpSysInput {
    /// At sample period `period_s`, the model's cut-off `lowpass_hz` and the fall rate
    /// `fall_hz` (both > 0; a `fall_hz` at or above `lowpass_hz` follows falls as fast as rises);
    /// a recovery lead of `ahead_s` (0: none).
    pub fn new(period_s: f64, lowpass_hz: f64, fall_hz: f64, ahead_s: f64) -> Self {
        DpSysInput {
            lowpass: LowPass::new(period_s, lowpass_hz),
            fall_alpha: 1.0 - (-2.0 * std::f64::consts::PI * fall_hz * period_s).exp(),
            y: None,
            ahead: (ahead_s > 0.0).then(|| Ahead {
                ahead_s,
                slope: LowPass::new(period_s, lowpass_hz),
                last: None,
                level: f64::NEG_INFINITY,
                period_s,
            }),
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
        match &mut self.ahead {
            Some(a) => y.max(a.lead(f)),
            None => y,
        }
    }
}

impl Ahead {
    /// The low-passed reading `f` led along its slope while it recovers (else `f`).
    fn lead(&mut self, f: f64) -> f64 {
        let slope = self
            .slope
            .update(self.last.map_or(0.0, |l| (f - l) / self.period_s));
        self.last = Some(f);
        self.level = f.max(self.level - LEVEL_DECAY_BAR_PER_S * self.period_s);
        if slope > 0.0 && f < self.level - LEAD_BELOW_LEVEL_BAR {
            (f + self.ahead_s * slope).min(self.level)
        } else {
            f
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    #[test]
    fn a_short_dip_barely_moves_it_a_lasting_fall_is_followed() {
        let mut f = DpSysInput::new(DT, 3.0, 0.2, 0.0);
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
        let mut a = DpSysInput::new(DT, 3.0, 1e6, 0.0);
        let mut b = LowPass::new(DT, 3.0);
        for k in 0..300 {
            let x = if (k / 40) % 2 == 0 { 25.0 } else { 3.0 };
            assert!((a.update(x) - b.update(x)).abs() < 1e-12);
        }
    }

    #[test]
    fn the_lead_runs_ahead_of_a_recovery_and_never_above_its_level() {
        let (mut led, mut plain) = (
            DpSysInput::new(DT, 3.0, 0.2, 0.17),
            DpSysInput::new(DT, 3.0, 0.2, 0.0),
        );
        // At a steady level the lead changes nothing.
        for _ in 0..300 {
            assert_eq!(led.update(25.0), plain.update(25.0));
        }
        // A dip to 0.5 bar and a linear recovery at 25 bar/s (the pump catching up).
        let mut ahead = 0.0f64;
        for k in 0..150 {
            let x = (0.5 + 25.0 * k as f64 * DT).min(25.0);
            let (a, p) = (led.update(x), plain.update(x));
            assert!(a >= p && a <= 25.0 + 1e-9, "{a} {p}");
            if (0.4..0.8).contains(&(k as f64 * DT)) {
                ahead = ahead.max(a - p);
            }
        }
        // Mid-recovery the lead is about a dead time's climb (0.17 s × 25 bar/s ≈ 4 bar) above.
        assert!(ahead > 3.0 && ahead < 6.0, "{ahead}");
        // Sensor noise at the level adds no bias.
        let mut rng = 12345u64;
        for _ in 0..500 {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0;
            assert_eq!(led.update(25.0 + noise), plain.update(25.0 + noise));
        }
    }
}
