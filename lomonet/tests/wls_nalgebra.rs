//! The stack-array WLS against an independent solver: nalgebra SVD on the √Φ-weighted design.
use lomonet::wls::WlsAccumulator;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

proptest! {
    #[test]
    fn wls_matches_weighted_svd_least_squares(
        seed in 0u64..1000,
        nx in 1usize..=8,
        n in 20usize..80,
        width in 0.01f64..1.0,
    ) {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut rnd = || { s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); (s >> 11) as f64 / (1u64 << 53) as f64 };
        let mut acc = WlsAccumulator::new(nx, &vec![0.5; nx]);
        let mut a = DMatrix::<f64>::zeros(n, nx + 1);
        let mut b = DVector::<f64>::zeros(n);
        for k in 0..n {
            // Narrow, off-centre clouds: the ill-conditioned case of small leaves.
            let x: Vec<f64> = (0..nx).map(|_| 0.9 + width * rnd()).collect();
            let w = 0.05 + rnd();
            let y = 1.0 + x.iter().enumerate().map(|(j, v)| (j as f64 - 2.0) * v).sum::<f64>() + 0.1 * (rnd() - 0.5);
            acc.add(w, &x, y);
            let sw = w.sqrt();
            a[(k, 0)] = sw;
            for j in 0..nx { a[(k, j + 1)] = sw * x[j]; }
            b[k] = sw * y;
        }
        let ours = acc.solve(0.0).unwrap();
        let svd = a.clone().svd(true, true);
        let theirs = svd.solve(&b, 1e-14).unwrap();
        // Compare fitted values (well-defined even when the parameters are poorly determined).
        let fit_ours: Vec<f64> = (0..n).map(|k| (0..=nx).map(|j| a[(k, j)] * ours[j]).sum()).collect();
        for k in 0..n {
            let t: f64 = (0..=nx).map(|j| a[(k, j)] * theirs[j]).sum();
            prop_assert!((fit_ours[k] - t).abs() < 1e-7 * (1.0 + t.abs()), "row {}: {} vs {}", k, fit_ours[k], t);
        }
    }
}
