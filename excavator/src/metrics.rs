//! Evaluation metrics, one definition everywhere: RMSE and R² are `lomonet::metrics`'s
//! (re-exported here), the rest build on them.
//!
//! Slices of unequal length are compared over their common prefix. Empty input gives NaN
//! (documented, so a caller can tell "no data" from a real value).

use serde::{Deserialize, Serialize};

pub use lomonet::metrics::{r2, rmse};

/// RMSE in percent of max |reference| (speed tracking, model accuracy in % of full scale).
pub fn rmse_percent(reference: &[f64], measured: &[f64]) -> f64 {
    let n = reference.len().min(measured.len());
    let peak = reference[..n].iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if n == 0 || peak == 0.0 {
        return f64::NAN;
    }
    rmse(reference, measured) / peak * 100.0
}

/// Leveling height-error statistics over the tracking phase.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeightErrorStats {
    /// RMSE of e_z [cm].
    pub rmse_cm: f64,
    /// max |e_z| [cm].
    pub max_abs_cm: f64,
    /// Share of samples with |e_z| ≤ 2 cm (0..1).
    pub within_2cm: f64,
    /// Share of samples with |e_z| ≤ 3 cm (0..1).
    pub within_3cm: f64,
    /// First time (from t[0]) after which the trailing 2 s moving RMSE stays below 2 cm;
    /// `None` if it never settles.
    pub convergence_time_s: Option<f64>,
    /// Number of samples.
    pub samples: usize,
}

/// Height-error statistics of e_z = z_TCP − z_ref [m] sampled at times `t` [s].
pub fn height_error_stats(t: &[f64], e_z_m: &[f64]) -> HeightErrorStats {
    let n = t.len().min(e_z_m.len());
    if n == 0 {
        return HeightErrorStats {
            rmse_cm: f64::NAN,
            max_abs_cm: f64::NAN,
            within_2cm: f64::NAN,
            within_3cm: f64::NAN,
            convergence_time_s: None,
            samples: 0,
        };
    }
    let e = &e_z_m[..n];
    let zeros = vec![0.0; n];
    let rmse_cm = rmse(e, &zeros) * 100.0;
    let max_abs_cm = e.iter().fold(0.0f64, |m, x| m.max(x.abs())) * 100.0;
    let within = |lim: f64| e.iter().filter(|x| x.abs() <= lim).count() as f64 / n as f64;

    let mov = trailing_rms(&t[..n], e, 2.0);
    let mut conv = None;
    for k in (0..n).rev() {
        if mov[k] >= 0.02 {
            break;
        }
        conv = Some(t[k] - t[0]);
    }
    HeightErrorStats {
        rmse_cm,
        max_abs_cm,
        within_2cm: within(0.02),
        within_3cm: within(0.03),
        convergence_time_s: conv,
        samples: n,
    }
}

/// Trailing-window RMS of `err` sampled at increasing times `t` [s]: entry k covers the samples
/// with t[k] − `window` < t ≤ t[k].
pub fn trailing_rms(t: &[f64], err: &[f64], window: f64) -> Vec<f64> {
    let n = t.len().min(err.len());
    let mut out = vec![0.0; n];
    let (mut lo, mut ss) = (0, 0.0);
    for k in 0..n {
        ss += err[k] * err[k];
        while t[k] - t[lo] >= window {
            ss -= err[lo] * err[lo];
            lo += 1;
        }
        out[k] = (ss.max(0.0) / (k - lo + 1) as f64).sqrt();
    }
    out
}

/// Convergence time of a learning run: the time from `t_start` (the first learning update)
/// until the trailing-window RMS of `err` (window `window` s) stays within `factor` × its final
/// value (the RMS over the last window) for the rest of the run. `None` without samples after
/// `t_start`. Samples before `t_start` count in the windows, not in the time.
pub fn convergence_time(
    t: &[f64],
    err: &[f64],
    window: f64,
    factor: f64,
    t_start: f64,
) -> Option<f64> {
    let rms = trailing_rms(t, err, window);
    let (&last_t, &last) = (t.get(rms.len().checked_sub(1)?)?, rms.last()?);
    if last_t < t_start {
        return None;
    }
    let limit = factor.max(1.0) * last;
    // The settled tail: the longest suffix within the limit (it holds the last sample).
    let mut first = rms.len() - 1;
    while first > 0 && rms[first - 1] <= limit {
        first -= 1;
    }
    Some((t[first] - t_start).max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn convergence_time_of_a_known_decay() {
        // Error 1.0 until t = 10 s, then 0.1: with a 2 s window the trailing RMS reaches
        // 1.5 × 0.1 once the window holds (almost) only small samples: sqrt((m·1 + (200−m)·0.01)/200)
        // ≤ 0.15 ⇔ m ≤ 2 samples, i.e. from t = 11.97 s.
        let t: Vec<f64> = (0..3000).map(|k| k as f64 * 0.01).collect();
        let e: Vec<f64> = t
            .iter()
            .map(|&x| if x < 10.0 { 1.0 } else { 0.1 })
            .collect();
        let c = convergence_time(&t, &e, 2.0, 1.5, 5.0).expect("converges");
        assert!((c - 6.97).abs() < 0.015, "{c}");
        // A run that is within bounds from the first update converges at once.
        assert_eq!(
            convergence_time(&t, &vec![0.2; 3000], 2.0, 1.5, 5.0),
            Some(0.0)
        );
        // A late excursion moves the time past it.
        let mut late = e.clone();
        late[2500] = 5.0;
        let c2 = convergence_time(&t, &late, 2.0, 1.5, 5.0).unwrap();
        assert!(c2 > 20.0 - 0.01, "{c2}");
        assert_eq!(convergence_time(&t, &e, 2.0, 1.5, 40.0), None);
    }

    #[test]
    fn rmse_and_percent() {
        assert!((rmse(&[1.0, 2.0, 3.0], &[1.0, 2.0, 5.0]) - (4.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(
            (rmse_percent(&[0.0, -2.0, 1.0], &[0.0, -1.0, 1.0])
                - (1.0f64 / 3.0).sqrt() / 2.0 * 100.0)
                .abs()
                < 1e-9
        );
        assert!(rmse(&[], &[]).is_nan());
    }

    #[test]
    fn height_stats() {
        let t: Vec<f64> = (0..1000).map(|k| k as f64 * 0.01).collect();
        // 5 cm error for the first 3 s, then 1 cm.
        let e: Vec<f64> = t
            .iter()
            .map(|&x| if x < 3.0 { 0.05 } else { 0.01 })
            .collect();
        let s = height_error_stats(&t, &e);
        assert!((s.max_abs_cm - 5.0).abs() < 1e-9);
        assert!((s.within_2cm - 0.7).abs() < 1e-9);
        // The moving RMSE falls below 2 cm once ≥ ~86 % of the 2 s window is at 1 cm.
        let c = s.convergence_time_s.unwrap();
        assert!(c > 3.0 && c < 5.0, "{c}");
        let bad: Vec<f64> = t
            .iter()
            .map(|&x| if x > 9.0 { 0.05 } else { 0.0 })
            .collect();
        assert_eq!(height_error_stats(&t, &bad).convergence_time_s, None);
        assert_eq!(
            height_error_stats(&t, &vec![0.0; 1000]).convergence_time_s,
            Some(0.0)
        );
    }
}
