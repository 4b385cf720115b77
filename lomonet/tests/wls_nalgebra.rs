//! The stack-array WLS against an independent solver: nalgebra SVD on the √Φ-weighted design.
use lomonet::wls::WlsAccumulator;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// Fits one random weighted problem with the accumulator and checks it is a least-squares minimiser.
fn check(seed: u64, nx: usize, n: usize, width: f64, perturb: f64) -> Result<(), String> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut acc = WlsAccumulator::new(nx, &vec![0.5; nx]);
    let mut a = DMatrix::<f64>::zeros(n, nx + 1);
    let mut b = DVector::<f64>::zeros(n);
    let mut xs: Vec<Vec<f64>> = Vec::with_capacity(n);
    for k in 0..n {
        // Narrow, off-centre clouds: the ill-conditioned case of small leaves.
        let x: Vec<f64> = (0..nx).map(|_| 0.9 + width * rnd()).collect();
        let w = 0.05 + rnd();
        let y = 1.0
            + x.iter()
                .enumerate()
                .map(|(j, v)| (j as f64 - 2.0) * v)
                .sum::<f64>()
            + 0.1 * (rnd() - 0.5);
        acc.add(w, &x, y);
        let sw = w.sqrt();
        a[(k, 0)] = sw;
        for j in 0..nx {
            a[(k, j + 1)] = sw * x[j];
        }
        xs.push(x);
        b[k] = sw * y;
    }
    let mut ours = acc.solve(0.0).unwrap();
    ours[1] += perturb;
    // Least squares minimises the weighted residual sum of squares, so no solver can beat the
    // true solution: ours must do at least as well as nalgebra's SVD, on the raw design and on
    // the design centred on the data mean (the SVD itself is sometimes the less accurate one).
    let means: Vec<f64> = (0..nx)
        .map(|j| xs.iter().map(|x| x[j]).sum::<f64>() / n as f64)
        .collect();
    let mut a_c = a.clone();
    for k in 0..n {
        for j in 0..nx {
            a_c[(k, j + 1)] = a[(k, 0)] * (xs[k][j] - means[j]);
        }
    }
    let rss = |m: &DMatrix<f64>, w: &[f64]| -> f64 {
        (0..n)
            .map(|k| (b[k] - (0..=nx).map(|j| m[(k, j)] * w[j]).sum::<f64>()).powi(2))
            .sum()
    };
    let ours_rss = rss(&a, &ours[..=nx]);
    for (name, m) in [("raw", &a), ("centred", &a_c)] {
        let theta = m.clone().svd(true, true).solve(&b, 1e-14).unwrap();
        let reference = rss(m, theta.as_slice());
        if ours_rss > reference * (1.0 + 1e-10) + 1e-300 {
            return Err(format!(
                "RSS {ours_rss:.17e} above the {name} SVD's {reference:.17e}"
            ));
        }
    }
    Ok(())
}

proptest! {
    #[test]
    fn wls_matches_weighted_svd_least_squares(
        seed in 0u64..1000,
        nx in 1usize..=8,
        n in 20usize..80,
        width in 0.01f64..1.0,
    ) {
        prop_assert!(check(seed, nx, n, width, 0.0).is_ok(), "{:?}", check(seed, nx, n, width, 0.0));
    }
}

/// A case where comparing against nalgebra's SVD solution element-wise failed: the SVD was off.
#[test]
fn narrow_off_centre_leaf_found_by_proptest() {
    check(554, 3, 60, 0.014225636885879099, 0.0).expect("a least-squares minimiser");
    check(87, 3, 64, 0.11978416894205227, 0.0).expect("a least-squares minimiser");
}

#[test]
fn a_slightly_wrong_solution_is_caught() {
    // A slope off by 1e-4 raises the residual sum of squares above the SVD's: the check bites.
    assert!(check(1, 2, 30, 0.5, 1e-4).is_err());
    assert!(check(554, 3, 60, 0.014225636885879099, 1e-4).is_err());
}
