//! Two networks, one per side of a value of one input, joined into one network with a crisp
//! cut there (for example one per direction of motion, cut at speed 0).
//!
//! Each side keeps its own leaves and local models; the joined network uses the union of both
//! training boxes as its scaling, so every leaf box, centre, σ and local-model weight is mapped
//! into the new coordinates exactly (the map is affine per input).

use std::collections::BTreeMap;

use crate::model::{InputLayout, Lmn, TrainSummary};
use crate::partition::{Cut, Partition};
use crate::LmnError;

impl Lmn {
    /// Joins `below` (trained on data with `feature` ≤ `at`) and `above` (≥ `at`) into one
    /// network with a crisp cut at `at`. Both must have the same inputs and k_σ, `feature` must
    /// be a z input, and their training boxes must meet the cut from either side.
    pub fn join_at(below: &Lmn, above: &Lmn, feature: &str, at: f64) -> Result<Lmn, LmnError> {
        if below.feature_names != above.feature_names
            || below.x_idx != above.x_idx
            || below.z_idx != above.z_idx
            || below.output_name != above.output_name
        {
            return Err(LmnError::field(
                "inputs",
                "the two networks have different layouts",
            ));
        }
        if below.k_sigma != above.k_sigma {
            return Err(LmnError::field(
                "partition.k_sigma",
                "the two networks differ",
            ));
        }
        let j_cut = below
            .feature_names
            .iter()
            .position(|n| n == feature)
            .ok_or_else(|| LmnError::field("cut", format!("unknown feature `{feature}`")))?;
        let dim = below
            .z_idx
            .iter()
            .position(|&j| j == j_cut)
            .ok_or_else(|| LmnError::field("cut", format!("`{feature}` is not a z input")))?;
        if !(below.upper[j_cut] <= at && above.lower[j_cut] >= at) {
            return Err(LmnError::field(
                "cut",
                format!(
                    "`{feature}`: the lower network reaches {} and the upper starts at {}; the cut at {at} must lie between",
                    below.upper[j_cut], above.lower[j_cut]
                ),
            ));
        }
        let nf = below.n_features();
        let lower: Vec<f64> = (0..nf)
            .map(|j| below.lower[j].min(above.lower[j]))
            .collect();
        let upper: Vec<f64> = (0..nf)
            .map(|j| below.upper[j].max(above.upper[j]))
            .collect();
        let scale: Vec<f64> = lower
            .iter()
            .zip(&upper)
            .map(|(l, u)| if u > l { u - l } else { 1.0 })
            .collect();
        let nz = below.z_idx.len();
        let p = below.n_params();
        let (mut plo, mut pup, mut pce, mut psi, mut w) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for net in [below, above] {
            // s_net = a·s_new + b per input.
            let a: Vec<f64> = (0..nf).map(|j| scale[j] / net.scale[j]).collect();
            let b: Vec<f64> = (0..nf)
                .map(|j| (lower[j] - net.offset[j]) / net.scale[j])
                .collect();
            let to_new = |j: usize, s: f64| (s - b[j]) / a[j];
            let part = &net.partition;
            for i in 0..part.n_leaves() {
                for (d, &j) in net.z_idx.iter().enumerate() {
                    let k = i * nz + d;
                    plo.push(to_new(j, part.lower[k]));
                    pup.push(to_new(j, part.upper[k]));
                    pce.push(to_new(j, part.centre[k]));
                    psi.push(part.sigma[k] / a[j]);
                }
                // ŷ = w0 + Σ w_k s_net,k = (w0 + Σ w_k b_k) + Σ (w_k a_k) s_new,k
                let row = &net.weights[i * p..(i + 1) * p];
                let mut w0 = row[0];
                for (k, &j) in net.x_idx.iter().enumerate() {
                    w0 += row[k + 1] * b[j];
                }
                w.push(w0);
                for (k, &j) in net.x_idx.iter().enumerate() {
                    w.push(row[k + 1] * a[j]);
                }
            }
        }
        let at_scaled = (at - lower[j_cut]) / scale[j_cut];
        let partition =
            Partition::new(nz, plo, pup, pce, psi)?.with_cut(Cut { dim, at: at_scaled })?;
        let layout = InputLayout {
            feature_names: below.feature_names.clone(),
            feature_units: below.feature_units.clone(),
            output_name: below.output_name.clone(),
            output_unit: below.output_unit.clone(),
            x_idx: below.x_idx.clone(),
            z_idx: below.z_idx.clone(),
            lower,
            upper,
        };
        let (sb, sa) = (&below.summary, &above.summary);
        let pooled = |nb: usize, rb: f64, na: usize, ra: f64| {
            let n = (nb + na).max(1) as f64;
            ((nb as f64 * rb * rb + na as f64 * ra * ra) / n).sqrt()
        };
        let summary = TrainSummary {
            n_samples: sb.n_samples + sa.n_samples,
            n_validation: sb.n_validation + sa.n_validation,
            train_rmse: pooled(sb.n_samples, sb.train_rmse, sa.n_samples, sa.train_rmse),
            // R² does not pool: the lower of the two sides'.
            train_r2: sb.train_r2.min(sa.train_r2),
            validation_rmse: match (sb.validation_rmse, sa.validation_rmse) {
                (Some(rb), Some(ra)) => Some(pooled(sb.n_validation, rb, sa.n_validation, ra)),
                _ => None,
            },
            validation_r2: match (sb.validation_r2, sa.validation_r2) {
                (Some(rb), Some(ra)) => Some(rb.min(ra)),
                _ => None,
            },
            stop_reason: format!(
                "joined at {feature} = {at}: below ({} leaves): {}; above ({} leaves): {}",
                below.n_models(),
                sb.stop_reason,
                above.n_models(),
                sa.stop_reason
            ),
            history: Vec::new(),
        };
        let mut metadata: BTreeMap<String, String> = below.metadata.clone();
        metadata.extend(above.metadata.clone());
        Lmn::from_parts(
            layout,
            below.k_sigma,
            partition,
            w,
            below.config.clone(),
            summary,
            metadata,
        )
    }
}

#[cfg(test)]
mod tests {
    use crate::{train, Dataset, Lmn, TrainConfig};

    /// u = 20·sign(v) + 300·v: a dead band's inverse, jumping at v = 0.
    fn side(lo: f64, hi: f64) -> Dataset {
        let mut d = Dataset::new(vec!["v".into()], "u".into());
        for i in 0..400 {
            let v = lo + (hi - lo) * i as f64 / 399.0;
            d.push(&[v], 20.0 * v.signum() + 300.0 * v).unwrap();
        }
        d
    }

    fn fit(d: &Dataset, models: usize) -> Lmn {
        let cfg = TrainConfig {
            x_inputs: vec!["v".into()],
            z_inputs: vec!["v".into()],
            max_models: models,
            ..TrainConfig::default()
        };
        train(d, None, &cfg, &mut |_| {}).unwrap()
    }

    #[test]
    fn the_joined_network_equals_each_side_and_keeps_the_jump() {
        let neg = fit(&side(-0.1, -0.004), 3);
        let pos = fit(&side(0.004, 0.12), 3);
        let joined = Lmn::join_at(&neg, &pos, "v", 0.0).unwrap();
        assert_eq!(joined.n_models(), neg.n_models() + pos.n_models());
        for v in [-0.09, -0.05, -0.01, -0.004, 0.004, 0.02, 0.07, 0.11] {
            let own = if v < 0.0 { &neg } else { &pos };
            let (a, b) = (joined.predict(&[v]), own.predict(&[v]));
            assert!((a - b).abs() < 1e-6, "v = {v}: joined {a} vs side {b}");
        }
        // The jump: just below and above 0 the joined network commands ≈ ∓20 %.
        assert!(
            joined.predict(&[-0.001]) < -18.0,
            "{}",
            joined.predict(&[-0.001])
        );
        assert!(
            joined.predict(&[0.001]) > 18.0,
            "{}",
            joined.predict(&[0.001])
        );
        // One network over both sides blurs it (same total number of leaves).
        let mut both = side(-0.1, -0.004);
        let other = side(0.004, 0.12);
        for k in 0..other.len() {
            both.push(other.row(k), other.y[k]).unwrap();
        }
        let smooth = fit(&both, 6);
        assert!(
            smooth.predict(&[0.001]) < 15.0,
            "{}",
            smooth.predict(&[0.001])
        );
        // The cut survives a file round trip, with the same fingerprint and outputs.
        let back = Lmn::from_json_str(&joined.to_json_string().unwrap()).unwrap();
        assert_eq!(back.fingerprint(), joined.fingerprint());
        assert_eq!(back.predict(&[0.001]), joined.predict(&[0.001]));
        assert_ne!(joined.fingerprint(), smooth.fingerprint());
    }

    #[test]
    fn overlapping_sides_are_refused() {
        let neg = fit(&side(-0.1, 0.01), 2);
        let pos = fit(&side(0.004, 0.12), 2);
        let e = Lmn::join_at(&neg, &pos, "v", 0.0).unwrap_err().to_string();
        assert!(e.contains("cut"), "{e}");
    }
}
