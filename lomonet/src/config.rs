//! Training hyper-parameters.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How the worst leaf is chosen. `e` is the global model error, `Φ_i` the leaf's validity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum LocalLoss {
    /// Squared error `Σ Φ_i e²`.
    Se,
    /// Root squared error `√(Σ Φ_i e²)` (LMN-Tool default; ranks leaves like `Se`).
    #[default]
    Rse,
    /// Density-normalised RSE `√(Σ Φ_i e²) / Σ Φ_i`: favours small, badly fitted leaves.
    Drse,
}

/// LoLiMoT settings. `x_inputs` / `z_inputs` name dataset features.
///
/// Smoothness convention (LMN-Tool's): `σ_ij = k_σ·Δ_ij` with `k_σ = smoothness / 2.5`,
/// so the default smoothness 1 gives `k_σ = 0.4`, and the paper's 1.2 / 1.5 give
/// `k_σ = 0.48 / 0.60`. Set `sigma_factor` to give `k_σ` directly (e.g. Nelles' 1/3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Local-model (consequent) inputs: the regressors of each local linear model.
    pub x_inputs: Vec<String>,
    /// Validity (premise) inputs: the dimensions that are partitioned.
    pub z_inputs: Vec<String>,
    /// Maximum number of local linear models (1..=MAX_MODELS).
    pub max_models: usize,
    /// LMN-Tool smoothness; `k_σ = smoothness / 2.5` unless `sigma_factor` is set.
    pub smoothness: f64,
    /// Direct `k_σ` override (σ = k_σ·extent); `None` uses `smoothness / 2.5`.
    pub sigma_factor: Option<f64>,
    /// Criterion for the worst leaf.
    pub local_loss: LocalLoss,
    /// Ridge on the slopes, per unit of effective samples, in scaled x units (offset unpenalised).
    pub ridge: f64,
    /// Stop once the training NRMSE is at or below this.
    pub min_error: f64,
    /// A split must lower the training NRMSE by more than this to be accepted.
    pub min_improvement: f64,
    /// Stop after this many splits in a row without a new best validation NRMSE.
    pub max_validation_deterioration: usize,
    /// Effective samples per parameter a child needs (`ΣΦ ≥ f·n_params`; a leaf needs `2f` to split).
    pub points_per_param: f64,
    /// Optional units per feature name and for the output name (stored in the model file).
    pub units: BTreeMap<String, String>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            x_inputs: Vec::new(),
            z_inputs: Vec::new(),
            max_models: 30,
            smoothness: 1.0,
            sigma_factor: None,
            local_loss: LocalLoss::Rse,
            ridge: 1e-8,
            min_error: 0.0,
            min_improvement: 1e-12,
            max_validation_deterioration: 2,
            points_per_param: 1.0,
            units: BTreeMap::new(),
        }
    }
}

impl TrainConfig {
    /// The σ factor in use: `sigma_factor`, or `smoothness / 2.5` (LMN-Tool).
    pub fn k_sigma(&self) -> f64 {
        self.sigma_factor.unwrap_or(self.smoothness / 2.5)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothness_maps_like_lmn_tool() {
        let mut c = TrainConfig {
            smoothness: 1.5,
            ..Default::default()
        };
        assert!((c.k_sigma() - 0.6).abs() < 1e-15);
        c.sigma_factor = Some(1.0 / 3.0);
        assert!((c.k_sigma() - 1.0 / 3.0).abs() < 1e-15);
    }
}
