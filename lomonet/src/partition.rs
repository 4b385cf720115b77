//! Axis-orthogonal partition of the (scaled) z space and its normalised Gaussian validities.
//!
//! Leaf `i` has a hyper-rectangle `[lower_i, upper_i]`, a centre `c_i` and standard
//! deviations `σ_i` (LoLiMoT: `c = (lower+upper)/2`, `σ = k_σ·(upper−lower)`).
//! `μ_i(z) = exp(−½ Σ_d (z_d − c_id)²/σ_id²)` and `Φ_i = μ_i / Σ_j μ_j`.
//!
//! An optional crisp [`Cut`] splits the partition in one z dimension: a leaf on one side of it
//! has no validity on the other, so a jump of the modelled function there (a dead band's
//! inverse at v = 0) is kept instead of being blurred by the Gaussians.

use crate::fastexp::exp_nonpos;
use crate::{LmnError, MAX_MODELS};

/// A crisp cut at scaled value `at` of z dimension `dim`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cut {
    /// z dimension (index into the z inputs).
    pub dim: usize,
    /// Scaled position of the cut.
    pub at: f64,
}

/// Leaves of a partition in scaled z coordinates, stored flat (`n_leaves × nz`, row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct Partition {
    /// The crisp cut, if any, and for each leaf whether it lies at or above it.
    pub(crate) cut: Option<Cut>,
    above: Vec<bool>,
    pub(crate) nz: usize,
    pub(crate) lower: Vec<f64>,
    pub(crate) upper: Vec<f64>,
    pub(crate) centre: Vec<f64>,
    pub(crate) sigma: Vec<f64>,
    /// Derived: `1/σ²`, so evaluation multiplies instead of divides.
    pub(crate) inv_var: Vec<f64>,
    /// Derived, dimension-major (`nz × n_leaves`) copies of centre and `1/σ²`: the
    /// evaluation loop then runs over leaves and vectorises.
    centre_t: Vec<f64>,
    inv_var_t: Vec<f64>,
}

impl Partition {
    /// Builds a partition from explicit leaves; checks shapes, finiteness and `σ > 0`.
    pub fn new(
        nz: usize,
        lower: Vec<f64>,
        upper: Vec<f64>,
        centre: Vec<f64>,
        sigma: Vec<f64>,
    ) -> Result<Partition, LmnError> {
        let m = centre.len().checked_div(nz).unwrap_or(1);
        let fields = [
            ("lower", &lower),
            ("upper", &upper),
            ("centre", &centre),
            ("sigma", &sigma),
        ];
        for (name, v) in fields {
            if v.len() != m * nz || (nz > 0 && centre.len() % nz != 0) {
                return Err(LmnError::field(
                    format!("partition.{name}"),
                    format!(
                        "length {} does not match {m} leaves × {nz} z inputs",
                        v.len()
                    ),
                ));
            }
            for (k, x) in v.iter().enumerate() {
                if !x.is_finite() {
                    return Err(LmnError::field(
                        format!("partition.leaves[{}].{name}[{}]", k / nz, k % nz),
                        format!("must be finite, got {x}"),
                    ));
                }
            }
        }
        for (k, s) in sigma.iter().enumerate() {
            // Not just > 0: a σ whose square underflows makes 1/σ² infinite and Φ NaN.
            if !(*s > 0.0 && (1.0 / (s * s)).is_finite()) {
                return Err(LmnError::field(
                    format!("partition.leaves[{}].sigma[{}]", k / nz, k % nz),
                    format!("must be > 0 with a finite 1/σ², got {s}"),
                ));
            }
        }
        for (k, (l, u)) in lower.iter().zip(&upper).enumerate() {
            if l > u {
                return Err(LmnError::field(
                    format!("partition.leaves[{}].lower[{}]", k / nz, k % nz),
                    format!("lower bound {l} exceeds upper bound {u}"),
                ));
            }
        }
        if m > MAX_MODELS {
            return Err(LmnError::field(
                "partition.leaves",
                format!("{m} leaves exceed the capacity MAX_MODELS = {MAX_MODELS}"),
            ));
        }
        let inv_var: Vec<f64> = sigma.iter().map(|s| 1.0 / (s * s)).collect();
        let transpose = |v: &[f64]| -> Vec<f64> {
            (0..nz)
                .flat_map(|d| (0..m).map(move |i| v[i * nz + d]))
                .collect()
        };
        Ok(Partition {
            cut: None,
            above: Vec::new(),
            nz,
            centre_t: transpose(&centre),
            inv_var_t: transpose(&inv_var),
            lower,
            upper,
            centre,
            sigma,
            inv_var,
        })
    }

    /// LoLiMoT leaves from boxes: centre = box middle, `σ = k_sigma·extent`.
    pub fn from_boxes(
        nz: usize,
        lower: Vec<f64>,
        upper: Vec<f64>,
        k_sigma: f64,
    ) -> Result<Partition, LmnError> {
        let centre = lower
            .iter()
            .zip(&upper)
            .map(|(l, u)| 0.5 * (l + u))
            .collect();
        let sigma = lower
            .iter()
            .zip(&upper)
            .map(|(l, u)| k_sigma * (u - l))
            .collect();
        Partition::new(nz, lower, upper, centre, sigma)
    }

    /// The same leaves with a crisp cut: every leaf must lie wholly on one side of it, and both
    /// sides need a leaf.
    pub fn with_cut(mut self, cut: Cut) -> Result<Partition, LmnError> {
        if cut.dim >= self.nz || !cut.at.is_finite() {
            return Err(LmnError::field(
                "partition.cut",
                format!(
                    "dimension {} / position {} is not in the partition",
                    cut.dim, cut.at
                ),
            ));
        }
        let nz = self.nz;
        let mut above = Vec::with_capacity(self.n_leaves());
        for i in 0..self.n_leaves() {
            let (lo, up) = (self.lower[i * nz + cut.dim], self.upper[i * nz + cut.dim]);
            let tol = 1e-9;
            if lo >= cut.at - tol {
                above.push(true);
            } else if up <= cut.at + tol {
                above.push(false);
            } else {
                return Err(LmnError::field(
                    format!("partition.leaves[{i}]"),
                    format!("spans the cut at {} ([{lo}, {up}])", cut.at),
                ));
            }
        }
        if above.iter().all(|&a| a) || above.iter().all(|&a| !a) {
            return Err(LmnError::field(
                "partition.cut",
                "every leaf lies on one side of the cut",
            ));
        }
        self.cut = Some(cut);
        self.above = above;
        Ok(self)
    }

    /// The crisp cut, if any.
    pub fn cut(&self) -> Option<Cut> {
        self.cut
    }

    /// Number of z dimensions.
    pub fn nz(&self) -> usize {
        self.nz
    }

    /// Leaf centres, row-major `n_leaves × nz` (scaled z).
    pub fn centres(&self) -> &[f64] {
        &self.centre
    }

    /// Leaf standard deviations, row-major `n_leaves × nz` (scaled z).
    pub fn sigmas(&self) -> &[f64] {
        &self.sigma
    }

    /// Leaf box lower corners, row-major `n_leaves × nz` (scaled z).
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// Leaf box upper corners, row-major `n_leaves × nz` (scaled z).
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// Number of leaves (local models).
    pub fn n_leaves(&self) -> usize {
        self.centre.len().checked_div(self.nz).unwrap_or(1)
    }

    /// Writes the exponents `q_i = Σ_d (zs_d − c_id)²/σ_id²` into `q[..n_leaves]` and returns
    /// their minimum. Allocation-free; monomorphised on the z count so the inner loop unrolls.
    #[inline]
    pub(crate) fn exponents(&self, zs: &[f64], q: &mut [f64; MAX_MODELS]) -> f64 {
        match self.nz {
            0 => {
                q[0] = 0.0;
                0.0
            }
            1 => self.exponents_n::<1>(zs, q),
            2 => self.exponents_n::<2>(zs, q),
            3 => self.exponents_n::<3>(zs, q),
            4 => self.exponents_n::<4>(zs, q),
            5 => self.exponents_n::<5>(zs, q),
            6 => self.exponents_n::<6>(zs, q),
            7 => self.exponents_n::<7>(zs, q),
            _ => self.exponents_n::<8>(zs, q),
        }
    }

    #[inline]
    fn exponents_n<const NZ: usize>(&self, zs: &[f64], q: &mut [f64; MAX_MODELS]) -> f64 {
        let m = self.n_leaves();
        let q = &mut q[..m];
        q.iter_mut().for_each(|v| *v = 0.0);
        for d in 0..NZ {
            let z = zs[d];
            let c = &self.centre_t[d * m..(d + 1) * m];
            let h = &self.inv_var_t[d * m..(d + 1) * m];
            for ((qi, ci), hi) in q.iter_mut().zip(c).zip(h) {
                let t = z - ci;
                *qi += t * t * hi;
            }
        }
        // A select, not `f64::min`, so the loop vectorises; the exponents are sums of squares
        // (never −0), and a NaN is passed over as `min` does.
        let smaller = |a: f64, b: f64| if b < a { b } else { a };
        let Some(cut) = self.cut else {
            return q.iter().fold(f64::INFINITY, |a, &b| smaller(a, b));
        };
        // Leaves across the cut get no validity: an infinite exponent (e^−708 after the shift,
        // negligible against the own side's largest term e^0).
        let above = zs[cut.dim] >= cut.at;
        let mut min = f64::INFINITY;
        for (qi, &a) in q.iter_mut().zip(&self.above) {
            if a != above {
                *qi = f64::INFINITY;
            }
            min = smaller(min, *qi);
        }
        min
    }

    /// Writes `Φ_i(zs)` for all leaves into `out[..n_leaves]`; `zs` are scaled, clamped z values.
    ///
    /// Uses the minimum exponent as a shift, so the sum never underflows to 0 even for
    /// narrow Gaussians. Allocation-free.
    pub(crate) fn validities_scaled(&self, zs: &[f64], out: &mut [f64; MAX_MODELS]) {
        let m = self.n_leaves();
        let qmin = self.exponents(zs, out);
        let mut sum = 0.0;
        for o in out[..m].iter_mut() {
            let mu = exp_nonpos(-0.5 * (*o - qmin));
            *o = mu;
            sum += mu;
        }
        let inv = 1.0 / sum;
        for o in out[..m].iter_mut() {
            *o *= inv;
        }
    }

    /// Centres and `1/σ²` of all leaves in z dimension `d` (contiguous over leaves), for
    /// `∂ ln μ_i / ∂ zs_d = −(zs_d − c_id)/σ_id²`.
    pub(crate) fn dim_row(&self, d: usize) -> (&[f64], &[f64]) {
        let m = self.n_leaves();
        (
            &self.centre_t[d * m..(d + 1) * m],
            &self.inv_var_t[d * m..(d + 1) * m],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validities_sum_to_one_and_peak_at_own_centre() {
        let p = Partition::from_boxes(2, vec![0.0, 0.0, 0.5, 0.0], vec![0.5, 1.0, 1.0, 1.0], 0.4)
            .unwrap();
        let mut out = [0.0; MAX_MODELS];
        p.validities_scaled(&[0.25, 0.5], &mut out);
        assert!((out[0] + out[1] - 1.0).abs() < 1e-15);
        assert!(out[0] > 0.9);
        p.validities_scaled(&[0.5, 0.5], &mut out);
        assert!((out[0] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_sigma_and_shapes() {
        let e = Partition::new(1, vec![0.0], vec![1.0], vec![0.5], vec![0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("partition.leaves[0].sigma[0]"), "{e}");
        let e = Partition::new(1, vec![0.0], vec![1.0, 2.0], vec![0.5], vec![0.1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("partition.upper"), "{e}");
        let e = Partition::new(1, vec![0.0], vec![1.0], vec![f64::NAN], vec![0.1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("centre") && e.contains("finite"), "{e}");
    }

    /// Fuzz finding (`model_mutations`): σ = 1e-320 in a model file was accepted (> 0), its
    /// 1/σ² is infinite and the model predicted NaN.
    #[test]
    fn sigma_with_infinite_inverse_variance_is_refused() {
        let e = Partition::new(1, vec![0.0], vec![1.0], vec![0.5], vec![1e-320])
            .unwrap_err()
            .to_string();
        assert!(e.contains("partition.leaves[0].sigma[0]"), "{e}");
        assert!(Partition::new(1, vec![0.0], vec![1.0], vec![0.5], vec![1e-150]).is_ok());
    }

    #[test]
    fn a_cut_keeps_each_side_to_its_own_leaves() {
        // Two leaves left of 0.5, one right of it.
        let p = Partition::from_boxes(1, vec![0.0, 0.25, 0.5], vec![0.25, 0.5, 1.0], 0.6)
            .unwrap()
            .with_cut(Cut { dim: 0, at: 0.5 })
            .unwrap();
        let mut out = [0.0; MAX_MODELS];
        p.validities_scaled(&[0.49], &mut out);
        assert!(
            (out[0] + out[1] - 1.0).abs() < 1e-12 && out[2] < 1e-300,
            "{:?}",
            &out[..3]
        );
        p.validities_scaled(&[0.51], &mut out);
        assert!((out[2] - 1.0).abs() < 1e-12, "{:?}", &out[..3]);
        // Without the cut, the right leaf reaches well across.
        let smooth =
            Partition::from_boxes(1, vec![0.0, 0.25, 0.5], vec![0.25, 0.5, 1.0], 0.6).unwrap();
        smooth.validities_scaled(&[0.49], &mut out);
        assert!(out[2] > 0.3, "{:?}", &out[..3]);
        // A leaf across the cut, or all leaves on one side, are refused.
        let straddle = Partition::from_boxes(1, vec![0.0, 0.4], vec![0.4, 1.0], 0.6).unwrap();
        let e = straddle
            .with_cut(Cut { dim: 0, at: 0.5 })
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("partition.leaves[1]") && e.contains("spans"),
            "{e}"
        );
        let one_side = Partition::from_boxes(1, vec![0.6], vec![1.0], 0.6).unwrap();
        assert!(one_side.with_cut(Cut { dim: 0, at: 0.5 }).is_err());
    }

    #[test]
    fn narrow_gaussians_do_not_underflow() {
        let p = Partition::from_boxes(1, vec![0.0, 0.5], vec![0.5, 1.0], 1e-4).unwrap();
        let mut out = [0.0; MAX_MODELS];
        p.validities_scaled(&[0.0], &mut out);
        assert!(out.iter().all(|v| v.is_finite()));
        assert!((out[0] - 1.0).abs() < 1e-12);
    }
}
