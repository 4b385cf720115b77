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

/// One one-way stroke of a run, for [`stroke_convergence_time`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stroke {
    /// Its first sample's time [s].
    pub start: f64,
    /// Its last sample's time [s].
    pub end: f64,
    /// RMS of the error over its judged samples (`None`: none judged).
    pub rms: Option<f64>,
}

/// Convergence time of a learning run at stroke resolution: the time from `t_start` (the first
/// learning update) until the start of the first stroke from which on every stroke's error RMS
/// stays within `factor` × that of the last stroke *in the same direction* (strokes alternate:
/// the plan's odd ones run start → end, the even ones back, and a cylinder's error differs by
/// direction, so a stroke is only compared with its own kind). `strokes` are in plan order;
/// a stroke without judged samples constrains nothing but keeps its place in the alternation.
/// `None` without strokes or when the last one ends before `t_start`. Strokes before
/// `t_start` count in the tail, not in the time.
pub fn stroke_convergence_time(strokes: &[Stroke], factor: f64, t_start: f64) -> Option<f64> {
    if strokes.last()?.end < t_start {
        return None;
    }
    let last_of = |d: usize| {
        strokes
            .iter()
            .skip(d)
            .step_by(2)
            .filter_map(|s| s.rms)
            .next_back()
    };
    let finals = [last_of(0), last_of(1)];
    let within = |k: usize| match (strokes[k].rms, finals[k % 2]) {
        (Some(r), Some(f)) => r <= factor.max(1.0) * f,
        _ => true,
    };
    // The settled tail: the longest suffix of strokes within their limits (the last stroke is
    // always within its own, so the tail holds at least it).
    let mut first = strokes.len() - 1;
    while first > 0 && within(first - 1) {
        first -= 1;
    }
    Some((strokes[first].start - t_start).max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stroke_convergence_compares_each_stroke_with_its_own_direction() {
        let strokes = |rms: &[f64]| -> Vec<Stroke> {
            rms.iter()
                .enumerate()
                .map(|(k, &r)| Stroke {
                    start: 10.0 + 11.0 * k as f64,
                    end: 20.0 + 11.0 * k as f64,
                    rms: Some(r),
                })
                .collect()
        };
        // Pull strokes at 4.6–4.8, push strokes falling to 3.0–3.2: settled from the first
        // stroke, although the pull strokes are above 1.5 × the last (push) stroke's 3.2.
        let alternating = strokes(&[4.6, 4.1, 4.5, 3.0, 4.8, 3.2]);
        assert_eq!(stroke_convergence_time(&alternating, 1.5, 2.0), Some(8.0));
        // A first stroke of each direction far above the last: settled from the third stroke.
        let learning = strokes(&[9.0, 8.0, 2.1, 2.0, 2.0, 1.9]);
        assert_eq!(
            stroke_convergence_time(&learning, 1.5, 2.0),
            Some(32.0 - 2.0)
        );
        // An error that keeps falling slowly is not settled until near its end.
        let slow = strokes(&[10.0, 10.0, 7.0, 7.0, 5.0, 5.0, 4.0, 4.0]);
        assert_eq!(stroke_convergence_time(&slow, 1.5, 0.0), Some(54.0));
        // A late excursion moves the time past it.
        let late = strokes(&[2.0, 2.0, 2.0, 9.0, 2.0, 2.0]);
        assert_eq!(stroke_convergence_time(&late, 1.5, 0.0), Some(54.0));
        // A stroke without judged samples keeps its place in the alternation.
        let mut gap = strokes(&[4.6, 4.1, 4.5, 3.0, 4.8, 3.2]);
        gap[2].rms = None;
        assert_eq!(stroke_convergence_time(&gap, 1.5, 2.0), Some(8.0));
        // Learning that starts after the last stroke has no convergence time; none without strokes.
        assert_eq!(stroke_convergence_time(&alternating, 1.5, 80.0), None);
        assert_eq!(stroke_convergence_time(&[], 1.5, 0.0), None);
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
