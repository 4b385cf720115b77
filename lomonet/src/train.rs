//! LoLiMoT: grow the partition by halving the worst leaf, re-fitting only the two children.
//!
//! Cost control: per sample we keep `S = Σ_j μ_j` and `Num = Σ_j μ_j ŷ_j`, so a split trial
//! only evaluates the parent and the two children (`S' = S − μ_p + μ_1 + μ_2`) and costs
//! O(N) instead of O(N·M). The μ of every leaf is cached (as bfloat16: it only ranks leaves by
//! local loss), so choosing the worst leaf needs no exponentials.

use crate::fastexp::exp_nonpos;
use crate::model::{HistoryEntry, InputLayout, Lmn, TrainSummary};
use crate::partition::Partition;
use crate::wls::WlsAccumulator;
use crate::{Dataset, LmnError, LocalLoss, TrainConfig, MAX_INPUTS, MAX_MODELS};
use std::collections::BTreeMap;

/// Reported after the initial fit and after every accepted split.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainProgress {
    /// Local models in the current network.
    pub n_models: usize,
    /// The configured maximum.
    pub max_models: usize,
    /// Training NRMSE (RMSE / std of y).
    pub train_loss: f64,
    /// Validation NRMSE, when validation data were given.
    pub validation_loss: Option<f64>,
}

#[derive(Clone)]
struct Leaf {
    lo: [f64; MAX_INPUTS],
    up: [f64; MAX_INPUTS],
    w: [f64; MAX_INPUTS + 1],
}

/// Training data in scaled coordinates: x row-major (`k*nx + a`), z column-major.
struct Scaled {
    n: usize,
    nx: usize,
    x: Vec<f64>,
    z: Vec<Vec<f64>>,
    y: Vec<f64>,
    /// For each x input, the z dimension it coincides with (to centre the WLS moments).
    x_as_z: [Option<usize>; MAX_INPUTS],
}

impl Scaled {
    #[inline]
    fn x(&self, k: usize) -> &[f64] {
        &self.x[k * self.nx..(k + 1) * self.nx]
    }
}

struct Geometry {
    nz: usize,
    k_sigma: f64,
}

impl Geometry {
    /// Centre and `1/σ²` of a box in dimension `d`.
    #[inline]
    fn gauss(&self, lo: f64, up: f64) -> (f64, f64) {
        let s = self.k_sigma * (up - lo);
        (0.5 * (lo + up), 1.0 / (s * s))
    }

    fn q(&self, leaf: &Leaf, data: &Scaled, k: usize) -> f64 {
        let mut q = 0.0;
        for d in 0..self.nz {
            let (c, h) = self.gauss(leaf.lo[d], leaf.up[d]);
            let t = data.z[d][k] - c;
            q += t * t * h;
        }
        q
    }
}

fn yhat(w: &[f64; MAX_INPUTS + 1], x: &[f64]) -> f64 {
    let mut y = w[0];
    for (a, xa) in x.iter().enumerate() {
        y += w[a + 1] * xa;
    }
    y
}

fn shift_for(leaf: &Leaf, data: &Scaled) -> [f64; MAX_INPUTS] {
    std::array::from_fn(|a| match data.x_as_z[a] {
        Some(d) if a < data.nx => 0.5 * (leaf.lo[d] + leaf.up[d]),
        _ => 0.5,
    })
}

/// Row accessor returning fixed-size arrays (row-major `n × NX` data).
fn fixed_rows<'a, const NX: usize>(x: &'a [f64], n: usize) -> impl Fn(usize) -> &'a [f64; NX] {
    let x = &x[..n * NX];
    // A slice of exactly NX elements always converts; this cannot fail.
    move |k| <&[f64; NX]>::try_from(&x[k * NX..k * NX + NX]).expect("row of NX inputs")
}

/// μ cached as bfloat16 (the top half of an f32, rounded to nearest): 0.4 % relative
/// precision over the full range, half the memory traffic of f32. Ranking only.
#[inline]
fn to_bf16(x: f64) -> u16 {
    let b = (x as f32).to_bits();
    ((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// `Σ a·b` with `a` in bfloat16, in f32 with 32 independent lanes (8 SSE accumulators).
/// The ranking pass streams the whole μ cache every iteration and is memory-bound; fixed
/// order, so deterministic.
fn dot_bf16(a: &[u16], b: &[f32]) -> f64 {
    const L: usize = 32;
    let n = a.len().min(b.len());
    let mut acc = [0.0f32; L];
    for c in 0..n / L {
        let x = <&[u16; L]>::try_from(&a[c * L..c * L + L]).expect("chunk of L");
        let y = <&[f32; L]>::try_from(&b[c * L..c * L + L]).expect("chunk of L");
        for j in 0..L {
            acc[j] += f32::from_bits((x[j] as u32) << 16) * y[j];
        }
    }
    let mut t = 0.0f64;
    for v in acc {
        t += v as f64;
    }
    for k in n - n % L..n {
        t += (f32::from_bits((a[k] as u32) << 16) * b[k]) as f64;
    }
    t
}

fn nrmse(sse: f64, sst: f64, n: usize) -> f64 {
    if sst > 0.0 {
        (sse / sst).sqrt()
    } else {
        (sse / n.max(1) as f64).sqrt()
    }
}

/// Trains a LoLiMoT network on `data`; `validation` (same feature names) enables validation
/// stopping and returns the best network of the history instead of the last.
///
/// The model's feature vector is the x inputs followed by the z inputs not already among
/// them, in the order given in `cfg`. Deterministic: same data and settings, same model.
pub fn train(
    data: &Dataset,
    validation: Option<&Dataset>,
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(&TrainProgress),
) -> Result<Lmn, LmnError> {
    check_config(cfg)?;
    data.validate()?;
    if !data.has_output() || data.is_empty() {
        return Err(LmnError::Training(
            "training data need an output column and at least one row".into(),
        ));
    }
    // Feature layout of the model.
    let mut names: Vec<String> = Vec::new();
    for n in cfg.x_inputs.iter().chain(&cfg.z_inputs) {
        if !names.contains(n) {
            names.push(n.clone());
        }
    }
    let src: Vec<usize> = names
        .iter()
        .map(|n| {
            data.feature_index(n).ok_or_else(|| {
                LmnError::config(
                    "x_inputs/z_inputs",
                    format!(
                        "unknown feature `{n}` (training data have: {})",
                        data.feature_names.join(", ")
                    ),
                )
            })
        })
        .collect::<Result<_, _>>()?;
    let pos = |n: &String| names.iter().position(|m| m == n).unwrap_or(0);
    let x_idx: Vec<usize> = cfg.x_inputs.iter().map(pos).collect();
    let z_idx: Vec<usize> = cfg.z_inputs.iter().map(pos).collect();
    let (nx, nz, n) = (x_idx.len(), z_idx.len(), data.len());
    let p = nx + 1;
    let min_child = cfg.points_per_param * p as f64;
    if (n as f64) < min_child {
        return Err(LmnError::Training(format!(
            "{n} samples are fewer than points_per_param × n_params = {min_child}"
        )));
    }
    // Training box and scaling.
    let nf = names.len();
    let mut lower = vec![f64::INFINITY; nf];
    let mut upper = vec![f64::NEG_INFINITY; nf];
    for k in 0..n {
        let row = data.row(k);
        for j in 0..nf {
            lower[j] = lower[j].min(row[src[j]]);
            upper[j] = upper[j].max(row[src[j]]);
        }
    }
    for &j in &z_idx {
        if lower[j] >= upper[j] {
            return Err(LmnError::Training(format!(
                "z input `{}` is constant ({}) in the training data; it cannot be partitioned",
                names[j], lower[j]
            )));
        }
    }
    let scale: Vec<f64> = (0..nf)
        .map(|j| {
            if upper[j] > lower[j] {
                upper[j] - lower[j]
            } else {
                1.0
            }
        })
        .collect();
    let scaled = |d: &Dataset, map: &[usize], clamp_z: bool| -> Scaled {
        let n = d.len();
        let mut x = Vec::with_capacity(n * nx);
        let mut z = vec![Vec::with_capacity(n); nz];
        for k in 0..n {
            let row = d.row(k);
            for &j in &x_idx {
                x.push((row[map[j]] - lower[j]) / scale[j]);
            }
            for (dd, &j) in z_idx.iter().enumerate() {
                let v = (row[map[j]] - lower[j]) / scale[j];
                z[dd].push(if clamp_z { v.clamp(0.0, 1.0) } else { v });
            }
        }
        let mut x_as_z = [None; MAX_INPUTS];
        for (a, j) in x_idx.iter().enumerate() {
            x_as_z[a] = z_idx.iter().position(|zj| zj == j);
        }
        Scaled {
            n,
            nx,
            x,
            z,
            y: d.y.clone(),
            x_as_z,
        }
    };
    let train_data = scaled(data, &src, false);
    let val_data = match validation {
        None => None,
        Some(v) => {
            v.validate()?;
            if !v.has_output() || v.is_empty() {
                return Err(LmnError::Training(
                    "validation data need an output column and at least one row".into(),
                ));
            }
            let map: Vec<usize> = names
                .iter()
                .map(|nm| {
                    v.feature_index(nm).ok_or_else(|| {
                        LmnError::config(
                            "validation",
                            format!("validation data lack feature column `{nm}`"),
                        )
                    })
                })
                .collect::<Result<_, _>>()?;
            Some(scaled(v, &map, true))
        }
    };
    let geo = Geometry {
        nz,
        k_sigma: cfg.k_sigma(),
    };
    let mut t = Trainer::new(&train_data, val_data.as_ref(), &geo, cfg, min_child)?;
    let history_net = t.run(progress);
    // Assemble the returned network.
    let leaves = history_net;
    let mut plo = Vec::with_capacity(leaves.len() * nz);
    let mut pup = Vec::with_capacity(leaves.len() * nz);
    let mut w = Vec::with_capacity(leaves.len() * p);
    for l in &leaves {
        plo.extend_from_slice(&l.lo[..nz]);
        pup.extend_from_slice(&l.up[..nz]);
        w.extend_from_slice(&l.w[..p]);
    }
    let partition = Partition::from_boxes(nz, plo, pup, geo.k_sigma)?;
    // Units are labels for people and plots; the model file writes "" where none was given
    // (`TrainConfig::units`), never a guessed one.
    let unit = |n: &str| cfg.units.get(n).cloned().unwrap_or_default();
    let layout = InputLayout {
        feature_units: names.iter().map(|n| unit(n)).collect(),
        feature_names: names,
        output_name: data.output_name.clone(),
        output_unit: unit(&data.output_name),
        x_idx,
        z_idx,
        lower,
        upper,
    };
    let mut lmn = Lmn::from_parts(
        layout,
        geo.k_sigma,
        partition,
        w,
        cfg.clone(),
        TrainSummary::default(),
        BTreeMap::new(),
    )?;
    let (rmse, r2) = fit_stats(&lmn, data);
    let (vr, vr2) = match validation {
        Some(v) => {
            let (a, b) = fit_stats(&lmn, v);
            (Some(a), Some(b))
        }
        None => (None, None),
    };
    lmn.summary = TrainSummary {
        n_samples: n,
        n_validation: validation.map_or(0, |v| v.len()),
        train_rmse: rmse,
        train_r2: r2,
        validation_rmse: vr,
        validation_r2: vr2,
        stop_reason: t.stop_reason,
        history: t.history,
    };
    Ok(lmn)
}

/// RMSE and R² of `lmn` on `d` ([`crate::metrics`]).
fn fit_stats(lmn: &Lmn, d: &Dataset) -> (f64, f64) {
    let pred = lmn.predict_batch(d);
    let (rmse, r2) = (
        crate::metrics::rmse(&d.y, &pred),
        crate::metrics::r2(&d.y, &pred),
    );
    if rmse.is_finite() && r2.is_finite() {
        (rmse, r2)
    } else {
        (f64::MAX, 0.0)
    }
}

fn check_config(cfg: &TrainConfig) -> Result<(), LmnError> {
    if cfg.max_models == 0 || cfg.max_models > MAX_MODELS {
        return Err(LmnError::config(
            "max_models",
            format!("must be in 1..={MAX_MODELS}, got {}", cfg.max_models),
        ));
    }
    for (name, list) in [("x_inputs", &cfg.x_inputs), ("z_inputs", &cfg.z_inputs)] {
        if list.len() > MAX_INPUTS {
            return Err(LmnError::config(
                name,
                format!("{} inputs exceed MAX_INPUTS = {MAX_INPUTS}", list.len()),
            ));
        }
        for (k, n) in list.iter().enumerate() {
            if list[..k].contains(n) {
                return Err(LmnError::config(name, format!("`{n}` is listed twice")));
            }
        }
    }
    let ks = cfg.k_sigma();
    if !(0.05..=10.0).contains(&ks) {
        return Err(LmnError::config(
            if cfg.sigma_factor.is_some() {
                "sigma_factor"
            } else {
                "smoothness"
            },
            format!("k_sigma must be in [0.05, 10], got {ks}"),
        ));
    }
    let finite_nonneg = [
        ("ridge", cfg.ridge),
        ("min_error", cfg.min_error),
        ("min_improvement", cfg.min_improvement),
    ];
    for (name, v) in finite_nonneg {
        if !(v.is_finite() && v >= 0.0) {
            return Err(LmnError::config(
                name,
                format!("must be finite and ≥ 0, got {v}"),
            ));
        }
    }
    if !(cfg.points_per_param.is_finite() && cfg.points_per_param > 0.0) {
        return Err(LmnError::config(
            "points_per_param",
            format!("must be > 0, got {}", cfg.points_per_param),
        ));
    }
    Ok(())
}

/// Split buffers of one trial.
struct Trial {
    left: Leaf,
    right: Leaf,
    mu_l: Vec<f64>,
    mu_r: Vec<f64>,
}

struct Trainer<'a> {
    d: &'a Scaled,
    v: Option<&'a Scaled>,
    geo: &'a Geometry,
    cfg: &'a TrainConfig,
    min_child: f64,
    leaves: Vec<Leaf>,
    /// μ of each leaf per training sample (ranking only).
    mu: Vec<Vec<u16>>,
    s: Vec<f64>,
    num: Vec<f64>,
    sst: f64,
    vs: Vec<f64>,
    vnum: Vec<f64>,
    vsst: f64,
    history: Vec<HistoryEntry>,
    stop_reason: String,
    // scratch
    qp: Vec<f64>,
    mup: Vec<f64>,
    yp: Vec<f64>,
    best: Trial,
    cand: Trial,
}

impl<'a> Trainer<'a> {
    fn new(
        d: &'a Scaled,
        v: Option<&'a Scaled>,
        geo: &'a Geometry,
        cfg: &'a TrainConfig,
        min_child: f64,
    ) -> Result<Self, LmnError> {
        let n = d.n;
        let mut root = Leaf {
            lo: [0.0; MAX_INPUTS],
            up: [1.0; MAX_INPUTS],
            w: [0.0; MAX_INPUTS + 1],
        };
        let mut acc = WlsAccumulator::new(d.nx, &shift_for(&root, d));
        for k in 0..n {
            acc.add(1.0, d.x(k), d.y[k]);
        }
        root.w = acc
            .solve(cfg.ridge)
            .ok_or_else(|| LmnError::Training("the global linear model cannot be fitted".into()))?;
        let mut mu0 = Vec::with_capacity(n);
        let mut s = Vec::with_capacity(n);
        let mut num = Vec::with_capacity(n);
        for k in 0..n {
            let m = exp_nonpos(-0.5 * geo.q(&root, d, k));
            mu0.push(to_bf16(m));
            s.push(m);
            num.push(m * yhat(&root.w, d.x(k)));
        }
        let sst_of = |y: &[f64]| {
            let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
            y.iter().map(|v| (v - mean).powi(2)).sum::<f64>()
        };
        let (vs, vnum, vsst) = match v {
            Some(v) => {
                let mut vs = Vec::with_capacity(v.n);
                let mut vnum = Vec::with_capacity(v.n);
                for k in 0..v.n {
                    let m = exp_nonpos(-0.5 * geo.q(&root, v, k));
                    vs.push(m);
                    vnum.push(m * yhat(&root.w, v.x(k)));
                }
                (vs, vnum, sst_of(&v.y))
            }
            None => (Vec::new(), Vec::new(), 0.0),
        };
        let empty_trial = || Trial {
            left: root.clone(),
            right: root.clone(),
            mu_l: vec![0.0; n],
            mu_r: vec![0.0; n],
        };
        Ok(Trainer {
            d,
            v,
            geo,
            cfg,
            min_child,
            leaves: vec![root.clone()],
            mu: vec![mu0],
            s,
            num,
            sst: sst_of(&d.y),
            vs,
            vnum,
            vsst,
            history: Vec::new(),
            stop_reason: String::new(),
            qp: vec![0.0; n],
            mup: vec![0.0; n],
            yp: vec![0.0; n],
            best: empty_trial(),
            cand: empty_trial(),
        })
    }

    fn train_sse(&self) -> f64 {
        (0..self.d.n)
            .map(|k| (self.d.y[k] - self.num[k] / self.s[k]).powi(2))
            .sum()
    }

    fn val_nrmse(&self) -> Option<f64> {
        let v = self.v?;
        let sse: f64 = (0..v.n)
            .map(|k| (v.y[k] - self.vnum[k] / self.vs[k]).powi(2))
            .sum();
        Some(nrmse(sse, self.vsst, v.n))
    }

    /// Runs the split loop; returns the leaves of the network to keep.
    fn run(&mut self, progress: &mut dyn FnMut(&TrainProgress)) -> Vec<Leaf> {
        let mut sse = self.train_sse();
        let mut best_val = f64::INFINITY;
        let mut best_net = self.leaves.clone();
        let mut deteriorations = 0usize;
        loop {
            let loss = nrmse(sse, self.sst, self.d.n);
            let vloss = self.val_nrmse();
            self.history.push(HistoryEntry {
                n_models: self.leaves.len(),
                train_nrmse: loss,
                validation_nrmse: vloss,
            });
            progress(&TrainProgress {
                n_models: self.leaves.len(),
                max_models: self.cfg.max_models,
                train_loss: loss,
                validation_loss: vloss,
            });
            match vloss {
                Some(vl) if vl < best_val => {
                    best_val = vl;
                    best_net = self.leaves.clone();
                    deteriorations = 0;
                }
                Some(_) => deteriorations += 1,
                None => {}
            }
            if self.geo.nz == 0 {
                self.stop_reason = "no z inputs: a single global linear model".into();
                break;
            }
            if self.leaves.len() >= self.cfg.max_models {
                self.stop_reason = format!("reached max_models = {}", self.cfg.max_models);
                break;
            }
            if loss <= self.cfg.min_error {
                self.stop_reason = format!("training NRMSE {loss:.3e} ≤ min_error");
                break;
            }
            if self.cfg.max_validation_deterioration > 0
                && deteriorations >= self.cfg.max_validation_deterioration
            {
                self.stop_reason =
                    format!("validation NRMSE did not improve for {deteriorations} splits");
                break;
            }
            match self.best_split(loss) {
                Some((j, new_sse)) => {
                    self.apply(j);
                    sse = new_sse;
                }
                None => {
                    self.stop_reason = format!(
                        "no allowed split improves the training NRMSE by more than {:e}",
                        self.cfg.min_improvement
                    );
                    break;
                }
            }
        }
        if self.v.is_some() {
            best_net
        } else {
            self.leaves.clone()
        }
    }

    /// Leaves ordered worst first by local loss, and `1/S` per sample (for ΣΦ on demand).
    fn ranked_leaves(&self) -> (Vec<(usize, f64)>, Vec<f32>) {
        let n = self.d.n;
        let mut r = vec![0.0f32; n];
        let mut inv_s = vec![0.0f32; n];
        for k in 0..n {
            let is = 1.0 / self.s[k];
            let e = self.d.y[k] - self.num[k] * is;
            inv_s[k] = is as f32;
            r[k] = (e * e * is) as f32;
        }
        let mut out: Vec<(usize, f64)> = self
            .mu
            .iter()
            .enumerate()
            .map(|(j, mu)| {
                let l = dot_bf16(mu, &r);
                let loss = match self.cfg.local_loss {
                    LocalLoss::Se => l,
                    LocalLoss::Rse => l.sqrt(),
                    LocalLoss::Drse => l.sqrt() / dot_bf16(mu, &inv_s).max(f64::MIN_POSITIVE),
                };
                (j, loss)
            })
            .collect();
        out.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        (out, inv_s)
    }

    /// Tries leaves worst-first; returns the first leaf whose best split improves enough.
    fn best_split(&mut self, loss: f64) -> Option<(usize, f64)> {
        let p = self.d.nx + 1;
        let (ranked, inv_s) = self.ranked_leaves();
        for (j, _) in ranked {
            // Effective samples ΣΦ_j, only for leaves actually considered.
            let eff = dot_bf16(&self.mu[j], &inv_s);
            if eff < 2.0 * self.cfg.points_per_param * p as f64 {
                continue;
            }
            self.prepare_parent(j);
            let mut best_sse = f64::INFINITY;
            for dim in 0..self.geo.nz {
                let leaf = &self.leaves[j];
                if leaf.up[dim] - leaf.lo[dim] < 1e-9 {
                    continue;
                }
                if let Some(s) = self.trial(j, dim) {
                    if s < best_sse {
                        best_sse = s;
                        // Keep the better candidate's buffers.
                        std::mem::swap(&mut self.best, &mut self.cand);
                    }
                }
            }
            let new_loss = nrmse(best_sse, self.sst, self.d.n);
            if best_sse.is_finite() && new_loss < loss - self.cfg.min_improvement {
                return Some((j, best_sse));
            }
        }
        None
    }

    fn prepare_parent(&mut self, j: usize) {
        let leaf = &self.leaves[j];
        for k in 0..self.d.n {
            let q = self.geo.q(leaf, self.d, k);
            self.qp[k] = q;
            self.mup[k] = exp_nonpos(-0.5 * q);
            self.yp[k] = yhat(&leaf.w, self.d.x(k));
        }
    }

    /// Splits leaf `j` in `dim`, fits both halves, returns the new training SSE.
    fn trial(&mut self, j: usize, dim: usize) -> Option<f64> {
        // Monomorphise on the number of x inputs so the per-sample loops unroll.
        match self.d.nx {
            0 => self.trial_n::<0>(j, dim),
            1 => self.trial_n::<1>(j, dim),
            2 => self.trial_n::<2>(j, dim),
            3 => self.trial_n::<3>(j, dim),
            4 => self.trial_n::<4>(j, dim),
            5 => self.trial_n::<5>(j, dim),
            6 => self.trial_n::<6>(j, dim),
            7 => self.trial_n::<7>(j, dim),
            _ => self.trial_n::<8>(j, dim),
        }
    }

    fn trial_n<const NX: usize>(&mut self, j: usize, dim: usize) -> Option<f64> {
        let d = self.d;
        let parent = &self.leaves[j];
        let mid = 0.5 * (parent.lo[dim] + parent.up[dim]);
        let mut left = parent.clone();
        let mut right = parent.clone();
        left.up[dim] = mid;
        right.lo[dim] = mid;
        let (cp, hp) = self.geo.gauss(parent.lo[dim], parent.up[dim]);
        let (cl, hl) = self.geo.gauss(left.lo[dim], left.up[dim]);
        let (cr, hr) = self.geo.gauss(right.lo[dim], right.up[dim]);
        let mut acc_l = WlsAccumulator::new(NX, &shift_for(&left, d));
        let mut acc_r = WlsAccumulator::new(NX, &shift_for(&right, d));
        let z = &d.z[dim][..d.n];
        let c = &mut self.cand;
        let (mu_l, mu_r) = (&mut c.mu_l[..d.n], &mut c.mu_r[..d.n]);
        let (qp, mup, s) = (&self.qp[..d.n], &self.mup[..d.n], &self.s[..d.n]);
        let xs = fixed_rows::<NX>(&d.x, d.n);
        // Branch-free exponentials first, in their own loop so that they vectorise.
        for k in 0..d.n {
            let zk = z[k];
            let tp = (zk - cp) * (zk - cp) * hp;
            let rest = (qp[k] - tp).max(0.0);
            mu_l[k] = exp_nonpos(-0.5 * (rest + (zk - cl) * (zk - cl) * hl));
            mu_r[k] = exp_nonpos(-0.5 * (rest + (zk - cr) * (zk - cr) * hr));
        }
        for k in 0..d.n {
            let (ml, mr) = (mu_l[k], mu_r[k]);
            let inv = 1.0 / (s[k] - mup[k] + ml + mr);
            let x = xs(k);
            acc_l.add_fixed::<NX>(ml * inv, x, d.y[k]);
            acc_r.add_fixed::<NX>(mr * inv, x, d.y[k]);
        }
        if acc_l.weight_sum() < self.min_child || acc_r.weight_sum() < self.min_child {
            return None;
        }
        left.w = acc_l.solve(self.cfg.ridge)?;
        right.w = acc_r.solve(self.cfg.ridge)?;
        let (num, yp, y) = (&self.num[..d.n], &self.yp[..d.n], &d.y[..d.n]);
        let yh = |w: &[f64; MAX_INPUTS + 1], x: &[f64; NX]| {
            let mut v = w[0];
            for a in 0..NX {
                v += w[a + 1] * x[a];
            }
            v
        };
        let mut sse = 0.0;
        for k in 0..d.n {
            let (ml, mr) = (mu_l[k], mu_r[k]);
            let x = xs(k);
            let sk = s[k] - mup[k] + ml + mr;
            let nk = num[k] - mup[k] * yp[k] + ml * yh(&left.w, x) + mr * yh(&right.w, x);
            let e = y[k] - nk / sk;
            sse += e * e;
        }
        if !sse.is_finite() {
            return None;
        }
        c.left = left;
        c.right = right;
        Some(sse)
    }

    /// Replaces leaf `j` by the best trial's children and updates the running sums.
    fn apply(&mut self, j: usize) {
        let t = &self.best;
        let d = self.d;
        let mut mu_l = Vec::with_capacity(d.n);
        let mut mu_r = Vec::with_capacity(d.n);
        for k in 0..d.n {
            let x = d.x(k);
            let (ml, mr) = (t.mu_l[k], t.mu_r[k]);
            self.s[k] += ml + mr - self.mup[k];
            self.num[k] +=
                ml * yhat(&t.left.w, x) + mr * yhat(&t.right.w, x) - self.mup[k] * self.yp[k];
            mu_l.push(to_bf16(ml));
            mu_r.push(to_bf16(mr));
        }
        if let Some(v) = self.v {
            let parent = &self.leaves[j];
            for k in 0..v.n {
                let x = v.x(k);
                let mp = exp_nonpos(-0.5 * self.geo.q(parent, v, k));
                let ml = exp_nonpos(-0.5 * self.geo.q(&t.left, v, k));
                let mr = exp_nonpos(-0.5 * self.geo.q(&t.right, v, k));
                self.vs[k] += ml + mr - mp;
                self.vnum[k] +=
                    ml * yhat(&t.left.w, x) + mr * yhat(&t.right.w, x) - mp * yhat(&parent.w, x);
            }
        }
        self.leaves[j] = t.left.clone();
        self.leaves.push(t.right.clone());
        self.mu[j] = mu_l;
        self.mu.push(mu_r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line_data() -> Dataset {
        let mut d = Dataset::new(vec!["a".into(), "b".into(), "c".into()], "y".into());
        for k in 0..200 {
            let a = k as f64 / 199.0;
            let b = (k as f64 * 0.7).sin();
            d.push(&[a, b, 3.0], 2.0 + 4.0 * a - b).unwrap();
        }
        d
    }

    fn cfg(x: &[&str], z: &[&str]) -> TrainConfig {
        TrainConfig {
            x_inputs: x.iter().map(|s| s.to_string()).collect(),
            z_inputs: z.iter().map(|s| s.to_string()).collect(),
            max_models: 5,
            ..Default::default()
        }
    }

    #[test]
    fn linear_data_needs_no_split_and_no_z_gives_one_global_model() {
        let d = line_data();
        let mut c = cfg(&["a", "b"], &["a"]);
        c.ridge = 0.0;
        let m = train(&d, None, &c, &mut |_| {}).unwrap();
        // A split cannot improve an exact linear fit by more than min_improvement.
        assert_eq!(m.n_models(), 1, "{}", m.train_summary().stop_reason);
        assert!(m.train_summary().train_rmse < 1e-10);
        let m = train(&d, None, &cfg(&["a"], &[]), &mut |_| {}).unwrap();
        assert_eq!(m.n_models(), 1);
        assert!(m.train_summary().stop_reason.contains("no z inputs"));
        assert_eq!(m.feature_names(), &["a".to_string()]);
    }

    #[test]
    fn feature_order_is_x_then_new_z() {
        let d = line_data();
        let m = train(&d, None, &cfg(&["b"], &["a", "b"]), &mut |_| {}).unwrap();
        assert_eq!(m.feature_names(), &["b".to_string(), "a".to_string()]);
        assert_eq!(m.x_inputs(), &[0]);
        assert_eq!(m.z_inputs(), &[1, 0]);
    }

    #[test]
    fn bad_settings_are_named() {
        let d = line_data();
        let e = train(&d, None, &cfg(&["a"], &["nope"]), &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("unknown feature `nope`"), "{e}");
        let e = train(&d, None, &cfg(&["a"], &["c"]), &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("`c` is constant"), "{e}");
        let mut c = cfg(&["a"], &["a"]);
        c.max_models = 0;
        let e = train(&d, None, &c, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("max_models"), "{e}");
        let mut c = cfg(&["a"], &["a"]);
        c.smoothness = f64::NAN;
        let e = train(&d, None, &c, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("smoothness"), "{e}");
        let e = train(&d, None, &cfg(&["a", "a"], &["a"]), &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("listed twice"), "{e}");
    }

    #[test]
    fn progress_reports_every_step_and_history_matches() {
        let mut d = Dataset::new(vec!["u".into()], "y".into());
        for k in 0..300 {
            let u = k as f64 / 299.0;
            d.push(&[u], 1.0 / (0.1 + u)).unwrap();
        }
        let mut seen = Vec::new();
        let m = train(&d, None, &cfg(&["u"], &["u"]), &mut |p| {
            seen.push(p.clone())
        })
        .unwrap();
        assert_eq!(seen.len(), 5);
        assert_eq!(seen.last().unwrap().n_models, 5);
        assert!(seen.windows(2).all(|w| w[1].train_loss < w[0].train_loss));
        let h = &m.train_summary().history;
        assert_eq!(h.len(), 5);
        assert_eq!(h[4].train_nrmse, seen[4].train_loss);
    }

    #[test]
    fn bf16_rounds_to_nearest() {
        let back = |x: f64| f32::from_bits((to_bf16(x) as u32) << 16) as f64;
        for x in [1.0, 0.123456, 1e-30, 0.999] {
            assert!((back(x) - x).abs() <= x * 0.004, "{x} -> {}", back(x));
        }
        assert_eq!(dot_bf16(&[to_bf16(1.0); 70], &[2.0; 70]), 140.0);
    }
}
