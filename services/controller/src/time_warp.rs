//! The reference's pace given to the pump: a time lag that the position loop's reference keeps.
//!
//! A load-sensing pump follows a rising demand with a lag; until it catches up, every
//! pump-fed valve gets the same share of its flow (post-compensated flow sharing), while a
//! cylinder whose load overruns meters out at its own opening and runs on. On a stroke start
//! the pump-fed cylinders fall behind the plan by ∫(1 − share) dt, and a position loop on the
//! plan's own timing then drives them to catch up — a dead time late, so they overshoot, and
//! the tool leaves its line. Instead every controller follows the plan *delayed* by that lag:
//! the position error is taken against s_R(t − Δσ) ≈ s_R − v_R·Δσ. The share is measured, not
//! modelled: through a compensated valve the flow goes as √Δp, so the share is
//! √(Δp_sys / margin), the margin being what Δp_sys reads while the pump keeps up. Every
//! controller computes the same Δσ from the same states, so all three keep one timing, and the
//! lag is given back slowly (`recovery_per_s`), far below the loop's own gain, so catching up
//! never makes the tool overshoot. The feed-forward (the inverse model and what it learns) is
//! untouched.

/// Cut-off of the Δp_sys low-pass [Hz]: above the pump's response, below the sensor noise.
const DP_LOWPASS_HZ: f64 = 10.0;
/// Shares above this count as 1: the pump keeps up, and noise on Δp_sys must not accumulate
/// into a lag.
const FULL_SHARE: f64 = 0.95;
/// Below this margin [bar] no share is read (no pressure seen yet).
const MIN_MARGIN_BAR: f64 = 1.0;

/// The time lag of the reference, from the measured flow share.
#[derive(Debug, Clone)]
pub struct TimeWarp {
    period_s: f64,
    /// Fraction of the lag given back per tick.
    recovery: f64,
    dp_alpha: f64,
    dp_lowpassed: Option<f64>,
    margin_bar: f64,
    share: f64,
    lag_s: f64,
}

impl TimeWarp {
    /// For a control period `period_s` [s], giving back the lag at `recovery_per_s` [1/s].
    pub fn new(period_s: f64, recovery_per_s: f64) -> Self {
        TimeWarp {
            period_s,
            recovery: (recovery_per_s * period_s).clamp(0.0, 1.0),
            dp_alpha: 1.0 - (-2.0 * std::f64::consts::PI * DP_LOWPASS_HZ * period_s).exp(),
            dp_lowpassed: None,
            margin_bar: 0.0,
            share: 1.0,
            lag_s: 0.0,
        }
    }

    /// Advances one tick with a plausible Δp_sys reading [bar] (`None`: implausible or missing;
    /// the last share is kept). Returns the lag Δσ [s]. Allocation free.
    pub fn update(&mut self, dp_sys_bar: Option<f64>) -> f64 {
        if let Some(dp) = dp_sys_bar.filter(|d| d.is_finite()) {
            let lp = match self.dp_lowpassed {
                Some(lp) => lp + self.dp_alpha * (dp - lp),
                None => dp,
            };
            self.dp_lowpassed = Some(lp);
            self.margin_bar = self.margin_bar.max(lp);
            self.share = if self.margin_bar < MIN_MARGIN_BAR {
                1.0
            } else {
                let s = (lp / self.margin_bar).clamp(0.0, 1.0).sqrt();
                if s > FULL_SHARE {
                    1.0
                } else {
                    s
                }
            };
        }
        self.lag_s = self.lag_s * (1.0 - self.recovery) + (1.0 - self.share) * self.period_s;
        self.lag_s
    }

    /// The lag Δσ [s] the reference is followed with.
    pub fn lag_s(&self) -> f64 {
        self.lag_s
    }

    /// The flow share last measured (0..=1).
    pub fn share(&self) -> f64 {
        self.share
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 0.01;

    #[test]
    fn a_pump_that_keeps_up_leaves_no_lag_whatever_the_noise() {
        let mut w = TimeWarp::new(T, 1.0);
        // ±1 bar of noise around the 25 bar margin.
        for k in 0..2000 {
            let noise = if k % 2 == 0 { 1.0 } else { -1.0 };
            w.update(Some(25.0 + noise));
        }
        assert_eq!(w.share(), 1.0);
        assert_eq!(w.lag_s(), 0.0);
    }

    #[test]
    fn the_share_is_the_root_of_the_pressure_ratio_and_the_lag_its_deficit() {
        let mut w = TimeWarp::new(T, 0.0);
        for _ in 0..200 {
            w.update(Some(25.0));
        }
        // Half the flow: Δp_sys = 0.25 · margin. After the low-pass settles (10 Hz: a few
        // ticks), each tick adds (1 − 0.5) · T of lag.
        for _ in 0..100 {
            w.update(Some(6.25));
        }
        assert!((w.share() - 0.5).abs() < 1e-3, "{}", w.share());
        let lag = w.lag_s();
        assert!((0.45..0.5).contains(&lag), "1 s at half the flow: {lag} s");
    }

    #[test]
    fn the_lag_is_given_back_at_the_recovery_rate() {
        let mut w = TimeWarp::new(T, 1.0);
        for _ in 0..100 {
            w.update(Some(25.0));
        }
        for _ in 0..30 {
            w.update(Some(0.0));
        }
        let peak = w.lag_s();
        assert!(peak > 0.2, "{peak}");
        for _ in 0..100 {
            w.update(Some(25.0));
        }
        // One second at 1 /s: e⁻¹ of the peak left (the low-pass adds a few ticks).
        let left = w.lag_s() / peak;
        assert!((0.33..0.40).contains(&left), "{left}");
    }

    #[test]
    fn implausible_readings_keep_the_last_share() {
        let mut w = TimeWarp::new(T, 0.0);
        w.update(Some(25.0));
        for _ in 0..50 {
            w.update(Some(6.25));
        }
        let share = w.share();
        w.update(None);
        w.update(Some(f64::NAN));
        assert_eq!(w.share(), share);
        // Before any pressure is seen nothing is read as sharing.
        let mut fresh = TimeWarp::new(T, 1.0);
        assert_eq!(fresh.update(Some(0.0)), 0.0);
        assert_eq!(fresh.update(None), 0.0);
    }
}
