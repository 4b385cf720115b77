//! Static hydraulic relations of an LS system with post-compensated (flow-sharing) valves.
//!
//! Pure functions, one per physical effect, so each can be tested on its own; [`crate::plant`]
//! strings them together with the dynamics.

/// Litres per minute → m³/s.
pub const LPM: f64 = 1.0 / 60_000.0;
/// bar → Pa.
pub const BAR: f64 = 1e5;

/// ECU joystick shaping: dead band, then a jump to `spool_start` (I_min) and a power curve up to
/// `k_max`. Input in percent (−100..100, clamped), output spool command in −1..1.
pub fn shape_command(
    u_percent: f64,
    deadband: f64,
    spool_start: f64,
    exponent: f64,
    k_max: f64,
) -> f64 {
    if !u_percent.is_finite() {
        return 0.0;
    }
    let u = (u_percent / 100.0).clamp(-1.0, 1.0);
    let m = u.abs();
    if m <= deadband {
        return 0.0;
    }
    let r = ((m - deadband) / (1.0 - deadband)).clamp(0.0, 1.0);
    u.signum() * (spool_start + (k_max - spool_start) * r.powf(exponent))
}

/// Valve hysteresis as a play (backlash) operator of width `band`: the output follows the input
/// only once it is more than `band / 2` away, so a reversal first crosses the band. `state` is
/// the output, kept between calls.
pub fn play(state: &mut f64, input: f64, band: f64) -> f64 {
    let half = 0.5 * band;
    if input > *state + half {
        *state = input - half;
    } else if input < *state - half {
        *state = input + half;
    }
    *state
}

/// Metering-notch opening 0..1 for spool position `x` (−1..1): zero inside the overlap, then
/// progressive with exponent κ.
pub fn opening(x: f64, overlap: f64, kappa: f64) -> f64 {
    let m = x.abs();
    if m <= overlap {
        0.0
    } else {
        (((m - overlap) / (1.0 - overlap)).min(1.0)).powf(kappa)
    }
}

/// Result of post-compensated flow sharing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sharing {
    /// Share factor s = min(1, Q_P / ΣQ_dem).
    pub share: f64,
    /// Δp_sys = s²·Δp_m [bar].
    pub dp_sys: f64,
}

/// Flow sharing: every section gets the same fraction of its demand, Δp_sys = s²·Δp_m.
pub fn flow_sharing(total_demand: f64, pump_flow: f64, dp_margin_bar: f64) -> Sharing {
    let share = if total_demand > 1e-12 {
        (pump_flow.max(0.0) / total_demand).min(1.0)
    } else {
        1.0
    };
    Sharing {
        share,
        dp_sys: share * share * dp_margin_bar,
    }
}

/// Maximum pump flow [m³/s]: displacement limit and hydraulic power limit at pump pressure.
pub fn pump_limit(displacement_flow: f64, power_limit_w: f64, p_pump_bar: f64) -> f64 {
    let p = (p_pump_bar * BAR).max(1.0);
    displacement_flow.min(power_limit_w / p)
}

/// Static chamber pressures [bar] holding force `f` [N] (positive = push), with the low side at
/// `p_back` — the force balance p_A·A_A − p_B·A_B = F.
pub fn chamber_pressures(f: f64, area_a: f64, area_b: f64, p_back_bar: f64) -> (f64, f64) {
    if f >= 0.0 {
        let pb = p_back_bar;
        ((f / BAR + pb * area_b) / area_a, pb)
    } else {
        let pa = p_back_bar;
        (pa, (pa * area_a - f / BAR) / area_b)
    }
}

/// Meter-out speed [m/s] of an overrunning load: the outlet orifice passes
/// Q = K_out·A(x)·√(p_out / 100 bar); zero if the load does not overrun in direction `dir`.
pub fn meter_out_speed(dir: f64, f: f64, open: f64, k_out: f64, area_a: f64, area_b: f64) -> f64 {
    if dir > 0.0 && f < 0.0 {
        // Extending while pulled out: rod side is the outlet.
        let p_out = -f / area_b / BAR;
        k_out * open * (p_out / 100.0).sqrt() / area_b
    } else if dir < 0.0 && f > 0.0 {
        // Retracting while pushed in (boom down): piston side is the outlet.
        let p_out = f / area_a / BAR;
        -k_out * open * (p_out / 100.0).sqrt() / area_a
    } else {
        0.0
    }
}

/// Stall factor 1 → 0 as the inlet pressure approaches relief over `band` bar.
pub fn stall_factor(p_in_bar: f64, relief_bar: f64, band_bar: f64) -> f64 {
    ((relief_bar - p_in_bar) / band_bar).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shaping_has_dead_band_and_is_monotone() {
        assert_eq!(shape_command(10.0, 0.15, 0.14, 1.6, 0.85), 0.0);
        assert_eq!(shape_command(-15.0, 0.15, 0.14, 1.6, 0.85), 0.0);
        assert!((shape_command(100.0, 0.15, 0.14, 1.6, 0.85) - 0.85).abs() < 1e-12);
        assert!((shape_command(-100.0, 0.15, 0.14, 1.6, 0.85) + 0.85).abs() < 1e-12);
        assert_eq!(shape_command(f64::NAN, 0.15, 0.14, 1.6, 0.85), 0.0);
        let mut prev = 0.0;
        for k in 16..=100 {
            let x = shape_command(k as f64, 0.15, 0.14, 1.6, 0.85);
            assert!(x > prev);
            prev = x;
        }
    }

    #[test]
    fn play_lags_a_reversal_by_the_band() {
        let mut y = 0.0;
        assert_eq!(play(&mut y, 0.03, 0.1), 0.0);
        assert!((play(&mut y, 0.5, 0.1) - 0.45).abs() < 1e-12);
        // Back down: nothing moves until the input is a full band below the peak.
        assert!((play(&mut y, 0.41, 0.1) - 0.45).abs() < 1e-12);
        assert!((play(&mut y, 0.2, 0.1) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn opening_is_zero_in_overlap() {
        assert_eq!(opening(0.1, 0.15, 1.3), 0.0);
        assert_eq!(opening(-0.15, 0.15, 1.3), 0.0);
        assert!((opening(1.0, 0.15, 1.3) - 1.0).abs() < 1e-12);
        assert!(opening(0.5, 0.15, 1.3) < (0.5 - 0.15) / 0.85); // progressive
    }

    #[test]
    fn sharing_scales_dp_quadratically() {
        let s = flow_sharing(2.0, 1.0, 25.0);
        assert!((s.share - 0.5).abs() < 1e-12);
        assert!((s.dp_sys - 6.25).abs() < 1e-12);
        assert_eq!(flow_sharing(0.0, 0.0, 25.0).dp_sys, 25.0);
    }

    #[test]
    fn chamber_pressures_balance_force() {
        for f in [-3e4, 0.0, 5e4] {
            let (pa, pb) = chamber_pressures(f, 0.0157, 0.008, 5.0);
            assert!(((pa * 0.0157 - pb * 0.008) * BAR - f).abs() < 1e-6);
        }
    }

    #[test]
    fn meter_out_only_for_overrunning() {
        assert_eq!(meter_out_speed(1.0, 1e4, 1.0, 0.004, 0.0157, 0.008), 0.0);
        assert!(meter_out_speed(-1.0, 1e5, 1.0, 0.004, 0.0157, 0.008) < 0.0);
        assert!(meter_out_speed(1.0, -1e4, 1.0, 0.004, 0.0157, 0.008) > 0.0);
    }
}
