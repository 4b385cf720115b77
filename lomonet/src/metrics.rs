//! RMSE and R², one definition for the whole project (training, evaluation, run summaries and
//! tests use these).
//!
//! Slices of unequal length are compared over their common prefix. Empty input gives NaN, so a
//! caller can tell "no data" from a value.

/// Root-mean-square of `reference − prediction`.
pub fn rmse(reference: &[f64], prediction: &[f64]) -> f64 {
    let n = reference.len().min(prediction.len());
    if n == 0 {
        return f64::NAN;
    }
    let ss: f64 = reference
        .iter()
        .zip(prediction)
        .map(|(y, p)| (y - p) * (y - p))
        .sum();
    (ss / n as f64).sqrt()
}

/// Coefficient of determination R² = 1 − SS_res / SS_tot of `prediction` against `reference`.
///
/// For a constant reference (SS_tot = 0) R² is undefined; this returns 1 if the prediction
/// matches it exactly and 0 otherwise (no better than the mean), never −∞ or NaN.
pub fn r2(reference: &[f64], prediction: &[f64]) -> f64 {
    let n = reference.len().min(prediction.len());
    if n == 0 {
        return f64::NAN;
    }
    let mean = reference[..n].iter().sum::<f64>() / n as f64;
    let ss_tot: f64 = reference[..n].iter().map(|y| (y - mean) * (y - mean)).sum();
    let ss_res: f64 = reference[..n]
        .iter()
        .zip(prediction)
        .map(|(y, p)| (y - p) * (y - p))
        .sum();
    if ss_tot > 0.0 {
        1.0 - ss_res / ss_tot
    } else if ss_res == 0.0 {
        1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert!((rmse(&[1.0, 2.0, 3.0], &[1.0, 2.0, 5.0]) - (4.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(rmse(&[], &[]).is_nan());
        let y = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(r2(&y, &y), 1.0);
        // The mean as prediction: R² = 0.
        assert!(r2(&y, &[2.5; 4]).abs() < 1e-12);
        // SS_res = 0.07, SS_tot = 5.
        assert!((r2(&y, &[1.1, 1.9, 3.2, 3.9]) - (1.0 - 0.07 / 5.0)).abs() < 1e-12);
        assert!(
            r2(&y, &[4.0, 3.0, 2.0, 1.0]) < 0.0,
            "worse than the mean is negative"
        );
    }

    #[test]
    fn a_constant_reference_has_a_finite_r2() {
        assert_eq!(r2(&[2.0; 5], &[2.0; 5]), 1.0);
        assert_eq!(r2(&[2.0; 5], &[2.0, 2.0, 2.5, 2.0, 2.0]), 0.0);
        assert!(r2(&[], &[]).is_nan());
    }
}
