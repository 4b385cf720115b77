//! Accuracy on the LMN-Tool demo processes (`lomonet/README.md`). Thresholds sit just above the
//! measured values (see README); the printed numbers are the measurements.
use crate::common::*;
use lomonet::{train, Dataset, TrainConfig};

fn cfg(x: &[&str], max_models: usize, smoothness: f64) -> TrainConfig {
    TrainConfig {
        x_inputs: x.iter().map(|s| s.to_string()).collect(),
        z_inputs: x.iter().map(|s| s.to_string()).collect(),
        max_models,
        smoothness,
        ..Default::default()
    }
}

#[test]
fn demo1_hyperbola_15_llms() {
    // y = 1/(0.1+u) on [0,1]; 201 grid points for training, 1000 off-grid points for testing.
    let f = |u: f64| 1.0 / (0.1 + u);
    let mut tr = Dataset::new(vec!["u".into()], "y".into());
    for k in 0..=200 {
        let u = k as f64 / 200.0;
        tr.push(&[u], f(u)).unwrap();
    }
    let mut te = Dataset::new(vec!["u".into()], "y".into());
    for k in 0..1000 {
        let u = (k as f64 + 0.5) / 1000.0;
        te.push(&[u], f(u)).unwrap();
    }
    let m = train(&tr, None, &cfg(&["u"], 15, 1.0), &mut |_| {}).unwrap();
    let p = m.predict_batch(&te);
    let (e, r) = (rmse(&p, &te.y), r2(&p, &te.y));
    // Extrapolation on [-0.05, 1.2] as in the LMN-Tool demo: linear continuation, no blow-up.
    let ex: Vec<f64> = [-0.05, 1.1, 1.2]
        .iter()
        .map(|&u| m.predict(&[u]) - f(u))
        .collect();
    println!(
        "demo1: {} LLMs, test RMSE {e:.5}, R2 {r:.6}, extrapolation errors {ex:?}",
        m.n_models()
    );
    assert_eq!(m.n_models(), 15);
    assert!(e < 0.0085, "RMSE {e}");
    assert!(r > 0.99997, "R2 {r}");
    // Linear continuation of the edge models (measured -0.057 at 1.1, -0.108 at 1.2).
    assert!(ex[1].abs() < 0.07 && ex[2].abs() < 0.12, "{ex:?}");
    // At -0.05 the true y is 20 and still steepening; the edge model continues linearly
    // (measured 14.2, error -5.76): bounded, not exploding.
    assert!(ex[0].abs() < 6.5, "{ex:?}");
}

#[test]
fn demo2_two_inputs() {
    // y = 1/(0.1+u1) + (2 u2)^2 on a 15x15 grid (LMN-Tool demo 2).
    let mut tr = Dataset::new(vec!["u1".into(), "u2".into()], "y".into());
    for i in 0..15 {
        for j in 0..15 {
            let (a, b) = (i as f64 / 14.0, j as f64 / 14.0);
            tr.push(&[a, b], f2(a, b)).unwrap();
        }
    }
    let te = data2(2000, 7, f2);
    let m = train(&tr, None, &cfg(&["u1", "u2"], 20, 1.0), &mut |_| {}).unwrap();
    let p = m.predict_batch(&te);
    let (e, r) = (rmse(&p, &te.y), r2(&p, &te.y));
    println!("demo2: {} LLMs, test RMSE {e:.4}, R2 {r:.5}", m.n_models());
    assert_eq!(m.n_models(), 20);
    assert!(e < 0.11, "RMSE {e}");
    assert!(r > 0.9977, "R2 {r}");
}

#[test]
fn validation_returns_best_network_of_history() {
    // Few noisy samples: more local models eventually overfit.
    let mut rng = Rng(17);
    let noisy = |n: usize, rng: &mut Rng| {
        let mut d = Dataset::new(vec!["u1".into(), "u2".into()], "y".into());
        for _ in 0..n {
            let (a, b) = (rng.uniform(), rng.uniform());
            d.push(&[a, b], f2(a, b) + 0.5 * rng.normal()).unwrap();
        }
        d
    };
    let tr = noisy(300, &mut rng);
    let va = noisy(300, &mut rng);
    let mut c = cfg(&["u1", "u2"], 60, 1.0);
    c.max_validation_deterioration = 5;
    let m = train(&tr, Some(&va), &c, &mut |_| {}).unwrap();
    let h = &m.train_summary().history;
    let best = h
        .iter()
        .min_by(|a, b| {
            a.validation_nrmse
                .unwrap()
                .total_cmp(&b.validation_nrmse.unwrap())
        })
        .unwrap();
    println!(
        "validation: history up to {} LLMs, best {} (val NRMSE {:.4}); stop: {}",
        h.last().unwrap().n_models,
        best.n_models,
        best.validation_nrmse.unwrap(),
        m.train_summary().stop_reason
    );
    assert_eq!(m.n_models(), best.n_models);
    assert!(
        h.last().unwrap().n_models > best.n_models,
        "no deterioration seen"
    );
    assert!(m.train_summary().stop_reason.contains("validation"));
    let vr = m.train_summary().validation_rmse.unwrap();
    assert!((vr / va_std(&va) - best.validation_nrmse.unwrap()).abs() < 1e-9);
}

fn va_std(d: &Dataset) -> f64 {
    let n = d.len() as f64;
    let m = d.y.iter().sum::<f64>() / n;
    (d.y.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt()
}

#[test]
fn hydraulic_3d_110_llms_60000_samples() {
    // Noise std 1 % on u; the network is scored against the noise-free truth.
    let tr = hydraulic_data(60_000, 1.0, 1);
    let va = hydraulic_data(10_000, 1.0, 2);
    let te = hydraulic_data(20_000, 0.0, 3);
    let mut c = cfg(&["speed", "accel", "dp_sys"], 110, 1.5);
    c.max_validation_deterioration = 0;
    let mut steps = 0;
    let m = train(&tr, Some(&va), &c, &mut |_| steps += 1).unwrap();
    let p = m.predict_batch(&te);
    let (e, r) = (rmse(&p, &te.y), r2(&p, &te.y));
    let s = m.train_summary();
    println!(
        "hydraulic: {} LLMs, test RMSE vs truth {e:.4}, R2 {r:.6}, train RMSE {:.4}, validation RMSE {:.4}",
        m.n_models(),
        s.train_rmse,
        s.validation_rmse.unwrap()
    );
    assert_eq!(steps, 110);
    assert!(m.n_models() >= 100, "{}", m.n_models());
    assert!(e < 0.85, "RMSE vs truth {e}");
    assert!(r > 0.99965, "R2 {r}");
    // Noisy data cannot be fitted below the noise floor (std 1): no overfitting to noise.
    assert!(s.train_rmse > 1.0 && s.validation_rmse.unwrap() < 1.35);
}

#[test]
fn paper_table1_settings_are_reachable() {
    // Arm: speed, accel, 90 LLMs, smoothness 1.2. Bucket: speed, dp_sys, 51 LLMs, 1.2.
    let tr = hydraulic_data(20_000, 1.0, 5);
    let te = hydraulic_data(5_000, 0.0, 6);
    // Measured R² vs truth: 0.9464 (arm), 0.9742 (bucket).
    let cases = [
        (["speed", "accel"], 90, 1.2, 0.94),
        (["speed", "dp_sys"], 51, 1.2, 0.97),
    ];
    for (inputs, n, s, r2_min) in cases {
        let m = train(&tr, None, &cfg(&inputs, n, s), &mut |_| {}).unwrap();
        let p = m.predict_batch(&te);
        let r = r2(&p, &te.y);
        println!(
            "{inputs:?}: {} LLMs, k_sigma {:.2}, R2 vs truth {r:.4}",
            m.n_models(),
            m.k_sigma()
        );
        assert_eq!(m.n_models(), n);
        assert!((m.k_sigma() - 0.48).abs() < 1e-12);
        // Each omits one physical input, so the fit is limited, but still informative.
        assert!(r > r2_min, "{inputs:?}: R2 {r}");
    }
}

#[test]
fn local_loss_variants() {
    let tr = data2(2000, 31, f2);
    let mut c = cfg(&["u1", "u2"], 15, 1.0);
    let rse = train(&tr, None, &c, &mut |_| {}).unwrap();
    c.local_loss = lomonet::LocalLoss::Se;
    let se = train(&tr, None, &c, &mut |_| {}).unwrap();
    c.local_loss = lomonet::LocalLoss::Drse;
    let drse = train(&tr, None, &c, &mut |_| {}).unwrap();
    // SE and RSE rank leaves identically (√ is monotone), so the networks coincide.
    assert_eq!(se.weights(), rse.weights());
    assert_eq!(drse.n_models(), 15);
    println!(
        "local loss: RSE train RMSE {:.4}, DRSE {:.4}",
        rse.train_summary().train_rmse,
        drse.train_summary().train_rmse
    );
}

#[test]
fn lmn_tool_demo_noisy_100_points() {
    // y = (1 + sin(4πu − π/8))·0.1/(0.1+u), 100 random points, 5 % noise (of the output range).
    let f = |u: f64| {
        (1.0 + (4.0 * std::f64::consts::PI * u - std::f64::consts::PI / 8.0).sin()) * 0.1
            / (0.1 + u)
    };
    let mut rng = Rng(23);
    let mut sample = |n: usize, noise: f64| {
        let mut d = Dataset::new(vec!["u".into()], "y".into());
        for _ in 0..n {
            let u = rng.uniform();
            d.push(&[u], f(u) + noise * rng.normal()).unwrap();
        }
        d
    };
    // Output range is about [0, 1.4]; 5 % of it as noise std.
    let tr = sample(100, 0.07);
    let va = sample(100, 0.07);
    let mut te = Dataset::new(vec!["u".into()], "y".into());
    for k in 0..1000 {
        let u = (k as f64 + 0.5) / 1000.0;
        te.push(&[u], f(u)).unwrap();
    }
    let mut c = cfg(&["u"], 30, 1.0);
    c.max_validation_deterioration = 4;
    let m = train(&tr, Some(&va), &c, &mut |_| {}).unwrap();
    let p = m.predict_batch(&te);
    let e = rmse(&p, &te.y);
    println!(
        "lmn-tool demo: {} LLMs chosen by validation (history to {}), RMSE vs truth {e:.4} (noise 0.07)",
        m.n_models(),
        m.train_summary().history.last().unwrap().n_models
    );
    // Below the noise level: the network averages the noise out instead of fitting it.
    assert!(e < 0.035, "RMSE {e}"); // measured 0.0298
    assert!((4..=15).contains(&m.n_models()), "{}", m.n_models());
}
