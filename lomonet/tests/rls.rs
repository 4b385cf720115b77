//! Online adaptation: convergence to batch WLS, tracking a changed process, no drift of
//! unvisited models, bounded covariance under low excitation, rejection of bad samples.
#![allow(clippy::needless_range_loop)]
use crate::common::*;
use lomonet::wls::WlsAccumulator;
use lomonet::{LocalRls, RlsConfig};

fn scaled(m: &lomonet::Lmn, f: &[f64]) -> Vec<f64> {
    let (lo, up) = m.training_box();
    m.x_inputs()
        .iter()
        .map(|&j| (f[j] - lo[j]) / (up[j] - lo[j]))
        .collect()
}

#[test]
fn lambda_one_converges_to_batch_wls() {
    let m = model2(6);
    let cfg = RlsConfig {
        forgetting: 1.0,
        activity_threshold: 0.0,
        p0: 1e8,
        trace_cap: f64::INFINITY,
        activity_scaled_forgetting: true,
    };
    let mut rls = LocalRls::new(&m, cfg).unwrap();
    // A different process, so RLS must move far from the initial weights.
    let g = |a: f64, b: f64| 3.0 * a - 2.0 * b * b + 0.5 + (5.0 * a).sin();
    let stream = data2(4000, 99, g);
    let (n_m, p) = (m.n_models(), m.n_params());
    let mut accs: Vec<WlsAccumulator> = (0..n_m)
        .map(|_| WlsAccumulator::new(p - 1, &[0.5, 0.5]))
        .collect();
    let mut phi = vec![0.0; n_m];
    for k in 0..stream.len() {
        let f = stream.row(k);
        let u = rls.update(f, stream.y[k]);
        assert!(!u.rejected);
        assert_eq!(m.validities(f, &mut phi), n_m);
        let xs = scaled(&m, f);
        for i in 0..n_m {
            accs[i].add(phi[i], &xs, stream.y[k]);
        }
    }
    let mut worst: f64 = 0.0;
    for i in 0..n_m {
        let w = accs[i].solve(0.0).unwrap();
        for a in 0..p {
            let r = rls.weights()[i * p + a];
            worst = worst.max((r - w[a]).abs() / (1.0 + w[a].abs()));
        }
    }
    println!("max relative deviation RLS vs WLS: {worst:.3e}");
    assert!(worst < 1e-6, "RLS deviates from WLS by {worst}");
    assert_eq!(rls.updates(), 4000);
}

fn grid_rmse(
    rls: &LocalRls,
    g: &dyn Fn(f64, f64) -> f64,
    region: &dyn Fn(f64, f64) -> bool,
) -> f64 {
    let mut se = 0.0;
    let mut n = 0;
    for i in 0..=40 {
        for j in 0..=40 {
            let (a, b) = (i as f64 / 40.0, j as f64 / 40.0);
            if region(a, b) {
                se += (rls.predict(&[a, b]) - g(a, b)).powi(2);
                n += 1;
            }
        }
    }
    (se / n as f64).sqrt()
}

#[test]
fn adapts_to_gain_and_offset_change() {
    let m = model2(30);
    let changed = |a: f64, b: f64| 1.3 * f2(a, b) + 1.5;
    let mut rls = LocalRls::new(&m, RlsConfig::default()).unwrap();
    let all = |_: f64, _: f64| true;
    let e0 = grid_rmse(&rls, &changed, &all);
    let mut rng = Rng(5);
    let mut reached = None;
    let mut trace = Vec::new();
    for k in 1..=20_000u32 {
        let (a, b) = (rng.uniform(), rng.uniform());
        rls.update(&[a, b], changed(a, b) + 0.05 * rng.normal());
        if k % 100 == 0 {
            let e = grid_rmse(&rls, &changed, &all);
            trace.push((k, e));
            if reached.is_none() && e <= e0 / 5.0 {
                reached = Some(k);
            }
        }
    }
    println!(
        "initial RMSE {e0:.4}; 5x reached after {reached:?} samples; RMSE after 500: {:.4}, 20000: {:.4}",
        trace[4].1,
        trace.last().unwrap().1
    );
    let e_at = trace.iter().find(|(k, _)| *k == 500).map(|t| t.1).unwrap();
    assert!(
        e_at <= e0 / 5.0,
        "after 500 samples RMSE {e_at} vs initial {e0}"
    );
    let e_end = trace.last().unwrap().1;
    assert!(
        e_end <= e0 / 20.0,
        "after 20000 samples RMSE {e_end} vs initial {e0}"
    );
}

#[test]
fn unvisited_models_do_not_drift() {
    let m = model2(30);
    let cfg = RlsConfig::default();
    let mut rls = LocalRls::new(&m, cfg).unwrap();
    let changed = |a: f64, b: f64| 1.3 * f2(a, b) + 1.5;
    let mut rng = Rng(8);
    let n_m = m.n_models();
    let mut max_phi = vec![0.0f64; n_m];
    let mut phi = vec![0.0; n_m];
    // Excite only u1 < 0.3, for a long time.
    for _ in 0..50_000 {
        let (a, b) = (0.3 * rng.uniform(), rng.uniform());
        m.validities(&[a, b], &mut phi);
        for i in 0..n_m {
            max_phi[i] = max_phi[i].max(phi[i]);
        }
        rls.update(&[a, b], changed(a, b));
    }
    let p = m.n_params();
    let mut untouched = 0;
    for i in 0..n_m {
        if max_phi[i] <= cfg.activity_threshold {
            untouched += 1;
            assert_eq!(
                &rls.weights()[i * p..(i + 1) * p],
                &m.weights()[i * p..(i + 1) * p]
            );
        }
    }
    // Far from the excited region the adapted network still models the *old* process.
    let far = |a: f64, _: f64| a >= 0.75;
    let far_old = grid_rmse(&rls, &f2, &far);
    let near = |a: f64, _: f64| a <= 0.25;
    let near_new = grid_rmse(&rls, &changed, &near);
    println!("untouched models {untouched}/{n_m}; far RMSE vs old f {far_old:.4}; near RMSE vs new f {near_new:.4}");
    assert!(
        untouched >= n_m / 3,
        "only {untouched} of {n_m} models were out of reach"
    );
    let rls0 = LocalRls::new(&m, cfg).unwrap();
    let far_before = grid_rmse(&rls0, &f2, &far);
    assert!(
        far_old <= far_before + 0.02,
        "far region drifted: {far_before} -> {far_old}"
    );
    let near_before = grid_rmse(&rls0, &changed, &near);
    assert!(
        near_new < near_before / 5.0,
        "near region did not adapt: {near_before} -> {near_new}"
    );
}

#[test]
fn covariance_bounded_under_low_excitation() {
    let m = model2(4);
    let cfg = RlsConfig {
        forgetting: 0.98,
        ..RlsConfig::default()
    };
    // The same sample a million times: no excitation in any slope direction.
    let run = |cfg: RlsConfig, n: u32| {
        let mut rls = LocalRls::new(&m, cfg).unwrap();
        let mut max_tr: f64 = 0.0;
        for _ in 0..n {
            let u = rls.update(&[0.4, 0.6], 3.0);
            assert!(!u.rejected);
            max_tr = max_tr.max(rls.max_covariance_trace());
        }
        (rls, max_tr)
    };
    let (rls, max_tr) = run(cfg, 1_000_000);
    println!(
        "capped: max trace over 1e6 updates {max_tr:.1} (cap {})",
        cfg.trace_cap
    );
    assert!(max_tr <= cfg.trace_cap * (1.0 + 1e-12) && max_tr.is_finite());
    assert!(rls.weights().iter().all(|w| w.is_finite()));
    // Models above the threshold fit the sample; the rest keep their offline weights.
    let before = (m.predict(&[0.4, 0.6]) - 3.0).abs();
    let after = (rls.predict(&[0.4, 0.6]) - 3.0).abs();
    println!("error at the sample: before {before:.4}, after {after:.4}");
    assert!(after < before);
    // Without the cap the same stream winds up: the test above could fail.
    let (_, wound) = run(
        RlsConfig {
            trace_cap: f64::INFINITY,
            ..cfg
        },
        2_000,
    );
    println!("uncapped: max trace after 2000 updates {wound:.3e}");
    assert!(wound > 1e6 * cfg.trace_cap || !wound.is_finite());
}

#[test]
fn bad_samples_are_rejected_without_change() {
    let m = model2(4);
    let mut rls = LocalRls::new(&m, RlsConfig::default()).unwrap();
    for bad in [[f64::NAN, 0.5], [0.5, f64::INFINITY]] {
        let u = rls.update(&bad, 1.0);
        assert!(u.rejected && u.models_updated == 0);
    }
    assert!(rls.update(&[0.5, 0.5], f64::NAN).rejected);
    assert!(rls.update(&[0.5], 1.0).rejected);
    assert_eq!(rls.weights(), m.weights());
    assert_eq!(rls.updates(), 0);
    let u = rls.update(&[0.5, 0.5], 1.0);
    assert!(!u.rejected && u.models_updated > 0);
    assert!((u.prediction - m.predict(&[0.5, 0.5])).abs() < 1e-12);
    rls.reset(&m);
    assert_eq!(rls.weights(), m.weights());
    assert_eq!(rls.updates(), 0);
    assert!(LocalRls::new(
        &m,
        RlsConfig {
            forgetting: 1.5,
            ..RlsConfig::default()
        }
    )
    .unwrap_err()
    .to_string()
    .contains("forgetting"));
}
