//! The trained network `Lmn`: scaling, partition, weights, metadata, and its evaluation.

use crate::fastexp::exp_nonpos;
use crate::fingerprint::Fnv1a;
use crate::partition::Partition;
use crate::{Dataset, LmnError, TrainConfig, MAX_INPUTS, MAX_MODELS};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `Σ μ_i x̃ᵀw_i / Σ μ_i` with the parameter count fixed at compile time (unrolled dot).
#[inline]
fn weighted_mean<const P: usize>(weights: &[f64], mu: &[f64], xt: &[f64]) -> f64 {
    let mut x = [0.0; P];
    x.copy_from_slice(&xt[..P]);
    let (mut num, mut den) = (0.0, 0.0);
    for (w, &mu) in weights.chunks_exact(P).zip(mu) {
        let mut yi = 0.0;
        for a in 0..P {
            yi += w[a] * x[a];
        }
        num += mu * yi;
        den += mu;
    }
    num / den
}

/// One row of the training history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryEntry {
    /// Number of local models after this step.
    pub n_models: usize,
    /// Training NRMSE (RMSE / standard deviation of y).
    pub train_nrmse: f64,
    /// Validation NRMSE, when validation data were given.
    pub validation_nrmse: Option<f64>,
}

/// What training did and how well the returned network fits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TrainSummary {
    /// Training samples used.
    pub n_samples: usize,
    /// Validation samples used (0 without validation data).
    pub n_validation: usize,
    /// RMSE of the returned network on the training data, in output units.
    pub train_rmse: f64,
    /// R² of the returned network on the training data.
    pub train_r2: f64,
    /// RMSE on the validation data, if any.
    pub validation_rmse: Option<f64>,
    /// R² on the validation data, if any.
    pub validation_r2: Option<f64>,
    /// Why the split loop ended.
    pub stop_reason: String,
    /// Loss after every accepted split (the first entry is the single global model).
    pub history: Vec<HistoryEntry>,
}

/// A trained local model network `ŷ = Σ Φ_i(z)·x̃ᵀw_i`.
///
/// Coordinates: every feature is scaled as `s = (v − offset)/scale` (min–max of the
/// training data, so the training box is `[0, 1]`). The partition lives in scaled z, and
/// the weights use the scaled regressor `x̃ = [1, s_x1, …, s_xn]`. Before evaluating the
/// validities z is clamped to the training box; x is not clamped (local models extrapolate
/// linearly).
#[derive(Debug, Clone, PartialEq)]
pub struct Lmn {
    pub(crate) feature_names: Vec<String>,
    pub(crate) feature_units: Vec<String>,
    pub(crate) output_name: String,
    pub(crate) output_unit: String,
    pub(crate) x_idx: Vec<usize>,
    pub(crate) z_idx: Vec<usize>,
    pub(crate) offset: Vec<f64>,
    pub(crate) scale: Vec<f64>,
    pub(crate) lower: Vec<f64>,
    pub(crate) upper: Vec<f64>,
    pub(crate) k_sigma: f64,
    pub(crate) partition: Partition,
    pub(crate) weights: Vec<f64>,
    pub(crate) config: TrainConfig,
    pub(crate) summary: TrainSummary,
    pub(crate) metadata: BTreeMap<String, String>,
    pub(crate) fingerprint: u64,
}

/// Input layout and scaling of a network (everything except partition and weights).
#[derive(Debug, Clone, PartialEq)]
pub struct InputLayout {
    /// Feature names, in the order `predict` takes them.
    pub feature_names: Vec<String>,
    /// Unit per feature (may be empty strings).
    pub feature_units: Vec<String>,
    /// Output name.
    pub output_name: String,
    /// Output unit.
    pub output_unit: String,
    /// Indices of the x (local-model) inputs into the feature vector.
    pub x_idx: Vec<usize>,
    /// Indices of the z (validity) inputs into the feature vector.
    pub z_idx: Vec<usize>,
    /// Per-feature lower bound of the training data (also the scaling offset).
    pub lower: Vec<f64>,
    /// Per-feature upper bound of the training data.
    pub upper: Vec<f64>,
}

impl Lmn {
    /// Assembles and validates a network from its parts (used by training and file loading;
    /// also lets a user define a partition by hand, as the paper suggests for commissioning).
    ///
    /// `scale[j]` is `upper − lower`, or 1 for a constant feature.
    pub fn from_parts(
        layout: InputLayout,
        k_sigma: f64,
        partition: Partition,
        weights: Vec<f64>,
        config: TrainConfig,
        summary: TrainSummary,
        metadata: BTreeMap<String, String>,
    ) -> Result<Lmn, LmnError> {
        let n = layout.feature_names.len();
        let check_len = |name: &str, len: usize| {
            if len != n {
                Err(LmnError::field(
                    name,
                    format!("has {len} entries, expected one per feature ({n})"),
                ))
            } else {
                Ok(())
            }
        };
        check_len("inputs.unit", layout.feature_units.len())?;
        check_len("inputs.lower", layout.lower.len())?;
        check_len("inputs.upper", layout.upper.len())?;
        for (name, idx) in [("x_inputs", &layout.x_idx), ("z_inputs", &layout.z_idx)] {
            if idx.len() > MAX_INPUTS {
                return Err(LmnError::field(
                    name,
                    format!("{} inputs exceed MAX_INPUTS = {MAX_INPUTS}", idx.len()),
                ));
            }
            for (k, &i) in idx.iter().enumerate() {
                if i >= n {
                    return Err(LmnError::field(
                        format!("{name}[{k}]"),
                        format!("index {i} out of range for {n} features"),
                    ));
                }
            }
        }
        for j in 0..n {
            let (l, u) = (layout.lower[j], layout.upper[j]);
            if !l.is_finite() || !u.is_finite() || l > u {
                return Err(LmnError::field(
                    format!("inputs[{j}] ({})", layout.feature_names[j]),
                    format!("training box [{l}, {u}] must be finite with lower ≤ upper"),
                ));
            }
        }
        if partition.nz != layout.z_idx.len() {
            return Err(LmnError::field(
                "partition",
                format!(
                    "has {} dimensions but there are {} z inputs",
                    partition.nz,
                    layout.z_idx.len()
                ),
            ));
        }
        if !(k_sigma.is_finite() && k_sigma > 0.0) {
            return Err(LmnError::field(
                "partition.k_sigma",
                format!("must be > 0, got {k_sigma}"),
            ));
        }
        let m = partition.n_leaves();
        let p = layout.x_idx.len() + 1;
        if m > MAX_MODELS {
            return Err(LmnError::field(
                "partition.leaves",
                format!("{m} leaves exceed MAX_MODELS = {MAX_MODELS}"),
            ));
        }
        let scale = layout
            .lower
            .iter()
            .zip(&layout.upper)
            .map(|(l, u)| if u > l { u - l } else { 1.0 })
            .collect();
        let mut lmn = Lmn {
            offset: layout.lower.clone(),
            scale,
            feature_names: layout.feature_names,
            feature_units: layout.feature_units,
            output_name: layout.output_name,
            output_unit: layout.output_unit,
            x_idx: layout.x_idx,
            z_idx: layout.z_idx,
            lower: layout.lower,
            upper: layout.upper,
            k_sigma,
            partition,
            weights: vec![0.0; m * p],
            config,
            summary,
            metadata,
            fingerprint: 0,
        };
        lmn.set_weights(&weights)
            .map_err(|e| LmnError::field("weights", e.to_string()))?;
        lmn.fingerprint = lmn.compute_fingerprint();
        Ok(lmn)
    }

    /// Feature names, in the order `predict` and friends take them.
    pub fn feature_names(&self) -> &[String] {
        &self.feature_names
    }

    /// Unit of each feature (empty if unknown).
    pub fn feature_units(&self) -> &[String] {
        &self.feature_units
    }

    /// Name of the modelled output.
    pub fn output_name(&self) -> &str {
        &self.output_name
    }

    /// Unit of the output (empty if unknown).
    pub fn output_unit(&self) -> &str {
        &self.output_unit
    }

    /// Length of the feature vector.
    pub fn n_features(&self) -> usize {
        self.feature_names.len()
    }

    /// Number of local linear models.
    pub fn n_models(&self) -> usize {
        self.partition.n_leaves()
    }

    /// Parameters per local model: `1 + n_x` (offset first).
    pub fn n_params(&self) -> usize {
        self.x_idx.len() + 1
    }

    /// Indices of the x inputs into the feature vector.
    pub fn x_inputs(&self) -> &[usize] {
        &self.x_idx
    }

    /// Indices of the z inputs into the feature vector.
    pub fn z_inputs(&self) -> &[usize] {
        &self.z_idx
    }

    /// The σ factor `k_σ` (σ = k_σ·leaf extent) used to build the partition.
    pub fn k_sigma(&self) -> f64 {
        self.k_sigma
    }

    /// The partition (scaled z coordinates).
    pub fn partition(&self) -> &Partition {
        &self.partition
    }

    /// Hyper-parameters the network was trained with.
    pub fn train_config(&self) -> &TrainConfig {
        &self.config
    }

    /// Training summary (losses, history, stop reason).
    pub fn train_summary(&self) -> &TrainSummary {
        &self.summary
    }

    /// Per-feature lower and upper bound of the training data (original units).
    pub fn training_box(&self) -> (&[f64], &[f64]) {
        (&self.lower, &self.upper)
    }

    /// True if every z input of `features` lies inside the training box.
    pub fn in_training_box(&self, features: &[f64]) -> bool {
        features.len() >= self.n_features()
            && self
                .z_idx
                .iter()
                .all(|&j| features[j] >= self.lower[j] && features[j] <= self.upper[j])
    }

    /// Flat weights, row-major `n_models × n_params`, in scaled x coordinates (see [`Lmn`]).
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Replaces all weights; checks length and finiteness. Allocation-free.
    pub fn set_weights(&mut self, w: &[f64]) -> Result<(), LmnError> {
        if w.len() != self.weights.len() {
            return Err(LmnError::field(
                "weights",
                format!(
                    "length {} but {} models × {} params = {}",
                    w.len(),
                    self.n_models(),
                    self.n_params(),
                    self.weights.len()
                ),
            ));
        }
        if let Some(k) = w.iter().position(|v| !v.is_finite()) {
            let p = self.n_params();
            return Err(LmnError::field(
                format!("weights[{}][{}]", k / p, k % p),
                format!("must be finite, got {}", w[k]),
            ));
        }
        self.weights.copy_from_slice(w);
        Ok(())
    }

    /// Free-form metadata (e.g. `"cylinder" = "boom"`), written to the model file.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// Sets one metadata entry.
    pub fn set_metadata(&mut self, key: impl Into<String>, value: impl Into<String>) {
        self.metadata.insert(key.into(), value.into());
    }

    /// Removes one metadata entry; returns its value.
    pub fn remove_metadata(&mut self, key: &str) -> Option<String> {
        self.metadata.remove(key)
    }

    /// Hash of input layout, scaling and partition (not weights, not metadata): FNV-1a over
    /// little-endian bytes and f64 bit patterns, identical on every platform.
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    pub(crate) fn compute_fingerprint(&self) -> u64 {
        let mut h = Fnv1a::new();
        h.bytes(b"lomonet-partition-v1");
        h.usize(self.n_features());
        for name in &self.feature_names {
            h.str(name);
        }
        for idx in [&self.x_idx, &self.z_idx] {
            h.usize(idx.len());
            for &i in idx {
                h.usize(i);
            }
        }
        for v in [&self.lower, &self.upper] {
            h.f64s(v);
        }
        h.f64(self.k_sigma);
        let p = &self.partition;
        h.usize(p.n_leaves());
        for v in [&p.lower, &p.upper, &p.centre, &p.sigma] {
            h.f64s(v);
        }
        // Appended only when present, so networks without a cut keep their fingerprints.
        if let Some(cut) = p.cut {
            h.bytes(b"cut");
            h.usize(cut.dim);
            h.f64(cut.at);
        }
        h.finish()
    }

    /// Scaled, clamped z of `features` into `zs`.
    #[inline]
    pub(crate) fn scaled_z(&self, features: &[f64], zs: &mut [f64; MAX_INPUTS]) {
        for (d, &j) in self.z_idx.iter().enumerate() {
            let v = features[j].clamp(self.lower[j], self.upper[j]);
            zs[d] = (v - self.offset[j]) / self.scale[j];
        }
    }

    /// Scaled regressor `[1, s_x…]` of `features` into `xt`; returns `n_params`.
    #[inline]
    pub(crate) fn regressor(&self, features: &[f64], xt: &mut [f64; MAX_INPUTS + 1]) -> usize {
        xt[0] = 1.0;
        for (a, &j) in self.x_idx.iter().enumerate() {
            xt[a + 1] = (features[j] - self.offset[j]) / self.scale[j];
        }
        self.x_idx.len() + 1
    }

    /// Validities into a stack buffer; returns `n_models`. Caller ensures the length.
    #[inline]
    pub(crate) fn validities_into(&self, features: &[f64], phi: &mut [f64; MAX_MODELS]) -> usize {
        let mut zs = [0.0; MAX_INPUTS];
        self.scaled_z(features, &mut zs);
        self.partition
            .validities_scaled(&zs[..self.z_idx.len()], phi);
        self.n_models()
    }

    /// Network output for one feature vector. Allocation-free.
    ///
    /// Returns NaN if `features` is shorter than [`Lmn::n_features`] or contains NaN; use
    /// [`Lmn::try_predict`] to get an error instead.
    pub fn predict(&self, features: &[f64]) -> f64 {
        if features.len() < self.n_features() {
            return f64::NAN;
        }
        // Fused: Σ μ_i ŷ_i / Σ μ_i, without materialising normalised Φ.
        let mut zs = [0.0; MAX_INPUTS];
        self.scaled_z(features, &mut zs);
        let mut q = [0.0; MAX_MODELS];
        let qmin = self.partition.exponents(&zs[..self.z_idx.len()], &mut q);
        let mut xt = [0.0; MAX_INPUTS + 1];
        let p = self.regressor(features, &mut xt);
        let xt = &xt[..p];
        let m = self.n_models();
        // Separate pass so the exponentials vectorise.
        for qi in q[..m].iter_mut() {
            *qi = exp_nonpos(-0.5 * (*qi - qmin));
        }
        match p {
            1 => weighted_mean::<1>(&self.weights, &q[..m], xt),
            2 => weighted_mean::<2>(&self.weights, &q[..m], xt),
            3 => weighted_mean::<3>(&self.weights, &q[..m], xt),
            4 => weighted_mean::<4>(&self.weights, &q[..m], xt),
            5 => weighted_mean::<5>(&self.weights, &q[..m], xt),
            6 => weighted_mean::<6>(&self.weights, &q[..m], xt),
            7 => weighted_mean::<7>(&self.weights, &q[..m], xt),
            8 => weighted_mean::<8>(&self.weights, &q[..m], xt),
            _ => weighted_mean::<9>(&self.weights, &q[..m], xt),
        }
    }

    /// Like [`Lmn::predict`] but checks length and finiteness, naming the bad feature.
    pub fn try_predict(&self, features: &[f64]) -> Result<f64, LmnError> {
        self.check_features(features)?;
        Ok(self.predict(features))
    }

    pub(crate) fn check_features(&self, features: &[f64]) -> Result<(), LmnError> {
        if features.len() != self.n_features() {
            return Err(LmnError::Data {
                row: 0,
                column: "<row>".into(),
                reason: format!(
                    "expected {} features ({}), got {}",
                    self.n_features(),
                    self.feature_names.join(", "),
                    features.len()
                ),
            });
        }
        if let Some(j) = features.iter().position(|v| !v.is_finite()) {
            return Err(LmnError::Data {
                row: 0,
                column: self.feature_names[j].clone(),
                reason: format!("value {} is not finite", features[j]),
            });
        }
        Ok(())
    }

    /// Predictions for every row of `data`, whose columns are matched to the model's
    /// features by name. Missing columns give an error naming them.
    pub fn try_predict_batch(&self, data: &Dataset) -> Result<Vec<f64>, LmnError> {
        let map = self
            .feature_names
            .iter()
            .map(|name| {
                data.feature_index(name).ok_or_else(|| {
                    LmnError::config(
                        "dataset",
                        format!("missing feature column `{name}` required by the model"),
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut f = vec![0.0; self.n_features()];
        let mut out = Vec::with_capacity(data.len());
        for k in 0..data.len() {
            let row = data.row(k);
            for (dst, &src) in f.iter_mut().zip(&map) {
                *dst = row[src];
            }
            out.push(self.predict(&f));
        }
        Ok(out)
    }

    /// Predictions for every row of `data`.
    ///
    /// If `data` has exactly the model's feature columns in order, rows are used as they are;
    /// otherwise columns are matched by name and a missing column yields NaN for every row
    /// (use [`Lmn::try_predict_batch`] for an error instead).
    pub fn predict_batch(&self, data: &Dataset) -> Vec<f64> {
        if data.feature_names == self.feature_names {
            return (0..data.len()).map(|k| self.predict(data.row(k))).collect();
        }
        self.try_predict_batch(data)
            .unwrap_or_else(|_| vec![f64::NAN; data.len()])
    }

    /// Validities `Φ_i` into `out[..n_models]`; returns `n_models` (0 if `features` or `out`
    /// is too short). Allocation-free.
    pub fn validities(&self, features: &[f64], out: &mut [f64]) -> usize {
        let m = self.n_models();
        if features.len() < self.n_features() || out.len() < m {
            return 0;
        }
        let mut phi = [0.0; MAX_MODELS];
        self.validities_into(features, &mut phi);
        out[..m].copy_from_slice(&phi[..m]);
        m
    }

    /// Gradient `∂ŷ/∂feature_j` in original units, one entry per feature (so `out` has
    /// length `n_features`). It includes the local slopes of x inputs and the derivative of
    /// the validities for z inputs; a z input outside the training box is clamped and
    /// contributes 0. Allocation-free; fills `out` with NaN if a slice is too short.
    pub fn gradient_x(&self, features: &[f64], out: &mut [f64]) {
        let n = self.n_features();
        if features.len() < n || out.len() < n {
            out.iter_mut().for_each(|o| *o = f64::NAN);
            return;
        }
        out[..n].iter_mut().for_each(|o| *o = 0.0);
        let m = self.n_models();
        let mut zs = [0.0; MAX_INPUTS];
        self.scaled_z(features, &mut zs);
        let mut phi = [0.0; MAX_MODELS];
        self.partition
            .validities_scaled(&zs[..self.z_idx.len()], &mut phi);
        let mut xt = [0.0; MAX_INPUTS + 1];
        let p = self.regressor(features, &mut xt);
        let mut yi = [0.0; MAX_MODELS];
        let mut y = 0.0;
        for (i, w) in self.weights.chunks_exact(p).enumerate().take(m) {
            yi[i] = w.iter().zip(&xt[..p]).map(|(a, b)| a * b).sum();
            y += phi[i] * yi[i];
        }
        // Local slopes: Σ_i Φ_i w_i,a.
        for (a, &j) in self.x_idx.iter().enumerate() {
            let s: f64 = (0..m).map(|i| phi[i] * self.weights[i * p + a + 1]).sum();
            out[j] += s / self.scale[j];
        }
        for (d, &j) in self.z_idx.iter().enumerate() {
            if features[j] < self.lower[j] || features[j] > self.upper[j] {
                continue;
            }
            // ∂Φ_i/∂z = Φ_i (g_i − Σ_k Φ_k g_k), so Σ_i ŷ_i ∂Φ_i/∂z = Σ_i Φ_i g_i (ŷ_i − ŷ).
            let (c, h) = self.partition.dim_row(d);
            let z = zs[d];
            let mut s = 0.0;
            for i in 0..m {
                s -= phi[i] * (z - c[i]) * h[i] * (yi[i] - y);
            }
            out[j] += s / self.scale[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-made two-leaf partition (the paper's manual commissioning case).
    fn manual() -> Lmn {
        let layout = InputLayout {
            feature_names: vec!["v".into(), "dp".into()],
            feature_units: vec!["m/s".into(), "bar".into()],
            output_name: "u".into(),
            output_unit: "%".into(),
            x_idx: vec![0],
            z_idx: vec![1],
            lower: vec![-1.0, 0.0],
            upper: vec![1.0, 200.0],
        };
        let part = Partition::from_boxes(1, vec![0.0, 0.5], vec![0.5, 1.0], 0.4).unwrap();
        Lmn::from_parts(
            layout,
            0.4,
            part,
            vec![1.0, 2.0, -1.0, 4.0],
            TrainConfig::default(),
            TrainSummary::default(),
            BTreeMap::new(),
        )
        .unwrap()
    }

    #[test]
    fn predict_by_hand() {
        let m = manual();
        // dp = 50 → z = 0.25 (centre of leaf 0); v = 0 → scaled x = 0.5.
        let mu0 = 1.0f64;
        let mu1 = (-0.5 * (0.5f64 / 0.2).powi(2)).exp();
        let (y0, y1) = (1.0 + 2.0 * 0.5, -1.0 + 4.0 * 0.5);
        let want = (mu0 * y0 + mu1 * y1) / (mu0 + mu1);
        assert!((m.predict(&[0.0, 50.0]) - want).abs() < 1e-14);
        // Clamped z: far outside equals the boundary.
        assert_eq!(m.predict(&[0.0, 1e6]), m.predict(&[0.0, 200.0]));
        assert!(m.in_training_box(&[0.0, 100.0]) && !m.in_training_box(&[0.0, 201.0]));
        assert_eq!(m.n_params(), 2);
        assert_eq!(m.feature_units()[1], "bar");
    }

    #[test]
    fn fingerprint_ignores_weights_but_not_partition() {
        let a = manual();
        let mut b = a.clone();
        b.set_weights(&[0.0, 0.0, 0.0, 0.0]).unwrap();
        b.set_metadata("cylinder", "boom");
        assert_eq!(a.fingerprint(), b.compute_fingerprint());
        let mut c = a.clone();
        c.partition.sigma[0] *= 1.0 + 1e-15;
        assert_ne!(a.fingerprint(), c.compute_fingerprint());
    }

    #[test]
    fn from_parts_rejects_bad_layout() {
        let m = manual();
        let mut layout = InputLayout {
            feature_names: m.feature_names.clone(),
            feature_units: m.feature_units.clone(),
            output_name: "u".into(),
            output_unit: "%".into(),
            x_idx: vec![5],
            z_idx: vec![1],
            lower: m.lower.clone(),
            upper: m.upper.clone(),
        };
        let mk = |l: InputLayout| {
            Lmn::from_parts(
                l,
                0.4,
                m.partition.clone(),
                m.weights.clone(),
                TrainConfig::default(),
                TrainSummary::default(),
                BTreeMap::new(),
            )
        };
        let e = mk(layout.clone()).unwrap_err().to_string();
        assert!(e.contains("x_inputs[0]"), "{e}");
        layout.x_idx = vec![0];
        layout.upper[1] = -5.0;
        let e = mk(layout).unwrap_err().to_string();
        assert!(e.contains("inputs[1] (dp)"), "{e}");
    }
}
