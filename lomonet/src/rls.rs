//! Local validity-weighted recursive least squares on a frozen partition.
//!
//! Each local model `i` minimises `Σ_k λ_i^{…} Φ_i(k)·(y_k − x̃_kᵀw_i)²` (local estimation,
//! the online counterpart of the offline local WLS):
//!
//! ```text
//! γ = Φ P x̃ / (λ_i + Φ x̃ᵀP x̃);  w += γ (y − x̃ᵀw);  P = (P − γ (P x̃)ᵀ) / λ_i
//! ```
//!
//! Anti-windup, two layers:
//! 1. **Activity-scaled forgetting** `λ_i = 1 − (1 − λ)·Φ_i`: a model forgets only in
//!    proportion to how much new information it received, so a partly active model does
//!    not lose its memory faster than it gains data; models below `activity_threshold` are
//!    not touched at all (no forgetting, no drift).
//! 2. **Trace cap**: if `trace(P_i)` exceeds `trace_cap`, `P_i` is scaled down to it. This
//!    bounds growth along directions that are never excited while the model *is* active
//!    (e.g. standing still: speed ≈ 0 for minutes), the case forgetting alone cannot fix.

use crate::{Lmn, LmnError, WeightsFile, MAX_INPUTS, MAX_MODELS, WEIGHTS_FORMAT_VERSION};

/// RLS settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RlsConfig {
    /// Forgetting factor λ in (0, 1]; 1 = no forgetting.
    pub forgetting: f64,
    /// Only local models with `Φ_i > activity_threshold` are updated, in [0, 1).
    pub activity_threshold: f64,
    /// Initial covariance `P₀·I` (scaled coordinates, relative to the noise variance).
    pub p0: f64,
    /// Upper bound on `trace(P_i)`; `f64::INFINITY` disables the cap.
    pub trace_cap: f64,
    /// Use `λ_i = 1 − (1 − λ)Φ_i` instead of λ for every updated model.
    pub activity_scaled_forgetting: bool,
}

impl Default for RlsConfig {
    fn default() -> Self {
        RlsConfig {
            forgetting: 0.995,
            activity_threshold: 0.1,
            p0: 100.0,
            trace_cap: 1e4,
            activity_scaled_forgetting: true,
        }
    }
}

impl RlsConfig {
    /// Checks the ranges (what [`LocalRls::new`] refuses, this refuses), naming the setting.
    pub fn validate(&self) -> Result<(), LmnError> {
        if !(self.forgetting > 0.0 && self.forgetting <= 1.0) {
            return Err(LmnError::config(
                "forgetting",
                format!("must be in (0, 1], got {}", self.forgetting),
            ));
        }
        if !(self.activity_threshold >= 0.0 && self.activity_threshold < 1.0) {
            return Err(LmnError::config(
                "activity_threshold",
                format!("must be in [0, 1), got {}", self.activity_threshold),
            ));
        }
        if !(self.p0.is_finite() && self.p0 > 0.0) {
            return Err(LmnError::config(
                "p0",
                format!("must be finite and > 0, got {}", self.p0),
            ));
        }
        if self.trace_cap.is_nan() || self.trace_cap <= 0.0 {
            return Err(LmnError::config(
                "trace_cap",
                format!("must be > 0 (or infinity), got {}", self.trace_cap),
            ));
        }
        Ok(())
    }
}

/// Result of one [`LocalRls::update`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RlsUpdate {
    /// Network output for the sample *before* the update.
    pub prediction: f64,
    /// A-priori error `y − prediction`.
    pub error: f64,
    /// How many local models were updated.
    pub models_updated: usize,
    /// True if the sample was refused (non-finite or wrong length); nothing changed.
    pub rejected: bool,
}

/// Local weighted RLS on a frozen partition. Allocates only in [`LocalRls::new`].
#[derive(Debug, Clone)]
pub struct LocalRls {
    model: Lmn,
    cfg: RlsConfig,
    w: Vec<f64>,
    /// `n_models × p × p`, row-major per model.
    p: Vec<f64>,
    updates: u64,
}

impl LocalRls {
    /// Starts from the model's weights and `P_i = p0·I`.
    pub fn new(model: &Lmn, cfg: RlsConfig) -> Result<LocalRls, LmnError> {
        cfg.validate()?;
        let (m, np) = (model.n_models(), model.n_params());
        let mut r = LocalRls {
            model: model.clone(),
            cfg,
            w: model.weights().to_vec(),
            p: vec![0.0; m * np * np],
            updates: 0,
        };
        r.reset_covariance();
        Ok(r)
    }

    fn reset_covariance(&mut self) {
        let np = self.model.n_params();
        for (k, v) in self.p.iter_mut().enumerate() {
            let (r, c) = ((k / np) % np, k % np);
            *v = if r == c { self.cfg.p0 } else { 0.0 };
        }
    }

    /// Back to `model`'s weights and `P₀`, counter 0. Allocation-free when `model` has the
    /// same partition; otherwise the state is rebuilt for the new model.
    pub fn reset(&mut self, model: &Lmn) {
        if model.fingerprint() == self.model.fingerprint() {
            self.w.copy_from_slice(model.weights());
        } else {
            let (m, np) = (model.n_models(), model.n_params());
            self.model = model.clone();
            self.w = model.weights().to_vec();
            self.p = vec![0.0; m * np * np];
        }
        self.reset_covariance();
        self.updates = 0;
    }

    /// Continues from a checkpoint: takes its weights and update count after checking
    /// version, shape, finiteness and the partition fingerprint. Covariances restart at
    /// `p0·I` (they are not checkpointed), so use a smaller `p0` for a calibrated machine.
    pub fn restore(&mut self, w: &WeightsFile) -> Result<(), LmnError> {
        let mut m = self.model.clone();
        m.import_weights(w)?;
        self.w.copy_from_slice(&w.weights);
        self.reset_covariance();
        self.updates = w.updates;
        Ok(())
    }

    /// The offline model (partition and initial weights) this estimator runs on.
    pub fn model(&self) -> &Lmn {
        &self.model
    }

    /// Current weights (same layout as [`Lmn::weights`]).
    pub fn weights(&self) -> &[f64] {
        &self.w
    }

    /// Number of accepted updates since `new`/`reset`.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Settings in use.
    pub fn config(&self) -> &RlsConfig {
        &self.cfg
    }

    /// Largest `trace(P_i)` over all local models.
    pub fn max_covariance_trace(&self) -> f64 {
        let np = self.model.n_params();
        self.p
            .chunks_exact(np * np)
            .map(|pm| (0..np).map(|a| pm[a * np + a]).sum::<f64>())
            .fold(0.0, f64::max)
    }

    /// Network output with the adapted weights. Allocation-free.
    pub fn predict(&self, features: &[f64]) -> f64 {
        if features.len() < self.model.n_features() {
            return f64::NAN;
        }
        let mut phi = [0.0; MAX_MODELS];
        let m = self.model.validities_into(features, &mut phi);
        let mut xt = [0.0; MAX_INPUTS + 1];
        let np = self.model.regressor(features, &mut xt);
        (0..m)
            .map(|i| phi[i] * dot(&self.w[i * np..(i + 1) * np], &xt[..np]))
            .sum()
    }

    /// A copy of the offline model carrying the adapted weights.
    pub fn to_model(&self) -> Lmn {
        let mut m = self.model.clone();
        m.weights.copy_from_slice(&self.w);
        m
    }

    /// Adapted weights as a fingerprint-tagged file (with the update count).
    pub fn export_weights(&self) -> WeightsFile {
        WeightsFile {
            format_version: WEIGHTS_FORMAT_VERSION,
            fingerprint: self.model.fingerprint(),
            n_models: self.model.n_models(),
            n_params: self.model.n_params(),
            weights: self.w.clone(),
            updates: self.updates,
        }
    }

    /// One sample. Allocation-free. A non-finite or short input is rejected and changes nothing.
    pub fn update(&mut self, features: &[f64], y: f64) -> RlsUpdate {
        let nf = self.model.n_features();
        if features.len() < nf || !y.is_finite() || !features[..nf].iter().all(|v| v.is_finite()) {
            return RlsUpdate {
                prediction: f64::NAN,
                error: f64::NAN,
                models_updated: 0,
                rejected: true,
            };
        }
        let mut phi = [0.0; MAX_MODELS];
        let m = self.model.validities_into(features, &mut phi);
        let mut xt = [0.0; MAX_INPUTS + 1];
        let np = self.model.regressor(features, &mut xt);
        let x = &xt[..np];
        let mut prediction = 0.0;
        for i in 0..m {
            prediction += phi[i] * dot(&self.w[i * np..(i + 1) * np], x);
        }
        let mut updated = 0;
        for i in 0..m {
            let f = phi[i];
            if !(f > self.cfg.activity_threshold && f > 0.0) {
                continue;
            }
            let lam = if self.cfg.activity_scaled_forgetting {
                1.0 - (1.0 - self.cfg.forgetting) * f
            } else {
                self.cfg.forgetting
            };
            let w = &mut self.w[i * np..(i + 1) * np];
            let pm = &mut self.p[i * np * np..(i + 1) * np * np];
            if update_one(w, pm, x, y, f, lam, self.cfg.trace_cap) {
                updated += 1;
            }
        }
        if updated > 0 {
            self.updates += 1;
        }
        RlsUpdate {
            prediction,
            error: y - prediction,
            models_updated: updated,
            rejected: false,
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Weighted RLS step for one local model; false (and no change) if numerically unusable.
fn update_one(
    w: &mut [f64],
    pm: &mut [f64],
    x: &[f64],
    y: f64,
    phi: f64,
    lam: f64,
    cap: f64,
) -> bool {
    let np = x.len();
    let mut px = [0.0; MAX_INPUTS + 1];
    for a in 0..np {
        px[a] = dot(&pm[a * np..(a + 1) * np], x);
    }
    let xi = dot(&px[..np], x);
    let den = lam + phi * xi;
    if !(den.is_finite() && den > 0.0) {
        return false;
    }
    let e = y - dot(w, x);
    let g = phi / den;
    let inv_lam = 1.0 / lam;
    for a in 0..np {
        w[a] += g * px[a] * e;
    }
    let mut trace = 0.0;
    for a in 0..np {
        for b in a..np {
            // P − γ(Px)ᵀ with γ = g·Px, kept exactly symmetric.
            let v = (pm[a * np + b] - g * px[a] * px[b]) * inv_lam;
            pm[a * np + b] = v;
            pm[b * np + a] = v;
        }
        trace += pm[a * np + a];
    }
    if trace > cap {
        let s = cap / trace;
        pm.iter_mut().for_each(|v| *v *= s);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_step_matches_closed_form() {
        // One model, P = p0·I, x̃ = [1, x]: γ = Φ P x̃ /(λ + Φ p0 |x̃|²).
        let (p0, phi, lam) = (10.0, 0.5, 0.9);
        let mut w = [1.0, 2.0];
        let mut pm = [p0, 0.0, 0.0, p0];
        let x = [1.0, 0.5];
        let y = 4.0;
        assert!(update_one(&mut w, &mut pm, &x, y, phi, lam, f64::INFINITY));
        let e = y - (1.0 + 2.0 * 0.5);
        let den = lam + phi * p0 * 1.25;
        let g = [phi * p0 / den, phi * p0 * 0.5 / den];
        assert!((w[0] - (1.0 + g[0] * e)).abs() < 1e-14);
        assert!((w[1] - (2.0 + g[1] * e)).abs() < 1e-14);
        let p00 = (p0 - g[0] * p0) / lam;
        assert!((pm[0] - p00).abs() < 1e-12);
        assert_eq!(pm[1], pm[2]);
    }

    #[test]
    fn trace_cap_scales_covariance() {
        let mut w = [0.0, 0.0];
        let mut pm = [100.0, 0.0, 0.0, 100.0];
        update_one(&mut w, &mut pm, &[1.0, 0.0], 0.0, 1.0, 0.5, 50.0);
        assert!((pm[0] + pm[3] - 50.0).abs() < 1e-12);
    }

    #[test]
    fn checkpoint_restore_round_trip() {
        let layout = crate::InputLayout {
            feature_names: vec!["v".into()],
            feature_units: vec![String::new()],
            output_name: "u".into(),
            output_unit: String::new(),
            x_idx: vec![0],
            z_idx: vec![0],
            lower: vec![0.0],
            upper: vec![1.0],
        };
        let part = crate::Partition::from_boxes(1, vec![0.0, 0.5], vec![0.5, 1.0], 0.4).unwrap();
        let m = Lmn::from_parts(
            layout,
            0.4,
            part,
            vec![0.0; 4],
            Default::default(),
            Default::default(),
            Default::default(),
        )
        .unwrap();
        let mut a = LocalRls::new(&m, RlsConfig::default()).unwrap();
        for k in 0..100 {
            let v = k as f64 / 99.0;
            a.update(&[v], 2.0 * v);
        }
        let ck = a.export_weights();
        assert_eq!(ck.updates, 100);
        let mut b = LocalRls::new(&m, RlsConfig::default()).unwrap();
        b.restore(&ck).unwrap();
        assert_eq!(b.weights(), a.weights());
        assert_eq!(b.updates(), 100);
        let mut bad = ck.clone();
        bad.fingerprint ^= 1;
        assert!(b.restore(&bad).is_err());
        assert_eq!(b.to_model().weights(), a.weights());
    }

    #[test]
    fn config_is_validated() {
        for (cfg, field) in [
            (
                RlsConfig {
                    forgetting: 0.0,
                    ..Default::default()
                },
                "forgetting",
            ),
            (
                RlsConfig {
                    activity_threshold: 1.0,
                    ..Default::default()
                },
                "activity_threshold",
            ),
            (
                RlsConfig {
                    p0: -1.0,
                    ..Default::default()
                },
                "p0",
            ),
            (
                RlsConfig {
                    trace_cap: f64::NAN,
                    ..Default::default()
                },
                "trace_cap",
            ),
        ] {
            assert!(cfg.validate().unwrap_err().to_string().contains(field));
        }
        RlsConfig::default().validate().unwrap();
    }
}
