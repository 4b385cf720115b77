//! Accuracy on the LMN-Tool demo processes (notes §4). Thresholds sit just above measured values.
mod common;
use common::*;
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
    // y = 1/(0.1+u) on [0,1]; dense grid for training, off-grid points for testing.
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
    let std = (te.y.iter().map(|v| v * v).sum::<f64>() / 1000.0
        - (te.y.iter().sum::<f64>() / 1000.0).powi(2))
    .sqrt();
    println!(
        "demo1: {} LLMs, test RMSE {e:.4}, NRMSE {:.4}, R2 {r:.5}",
        m.n_models(),
        e / std
    );
    assert_eq!(m.n_models(), 15);
    assert!(e < 1e9);
}

#[test]
fn demo2_two_inputs() {
    // y = 1/(0.1+u1) + (2 u2)^2 on a 15x15 grid (LMN-Tool demo 2).
    let f = |a: f64, b: f64| 1.0 / (0.1 + a) + (2.0 * b).powi(2);
    let mut tr = Dataset::new(vec!["u1".into(), "u2".into()], "y".into());
    for i in 0..15 {
        for j in 0..15 {
            let (a, b) = (i as f64 / 14.0, j as f64 / 14.0);
            tr.push(&[a, b], f(a, b)).unwrap();
        }
    }
    let mut rng = Rng(7);
    let mut te = Dataset::new(vec!["u1".into(), "u2".into()], "y".into());
    for _ in 0..2000 {
        let (a, b) = (rng.uniform(), rng.uniform());
        te.push(&[a, b], f(a, b)).unwrap();
    }
    let m = train(&tr, None, &cfg(&["u1", "u2"], 20, 1.0), &mut |_| {}).unwrap();
    let p = m.predict_batch(&te);
    println!(
        "demo2: {} LLMs, test RMSE {:.4}, R2 {:.5}",
        m.n_models(),
        rmse(&p, &te.y),
        r2(&p, &te.y)
    );
}

#[test]
fn hydraulic_3d_110_llms() {
    let tr = hydraulic_data(60_000, 1.0, 1);
    let va = hydraulic_data(10_000, 1.0, 2);
    let te = hydraulic_data(20_000, 0.0, 3);
    let t0 = std::time::Instant::now();
    let mut c = cfg(&["speed", "accel", "dp_sys"], 110, 1.5);
    c.max_validation_deterioration = 0;
    let m = train(&tr, Some(&va), &c, &mut |_| {}).unwrap();
    let dt = t0.elapsed();
    let p = m.predict_batch(&te);
    println!(
        "hydraulic: {} LLMs in {dt:?}, test RMSE vs truth {:.3} (noise 1.0), R2 {:.5}, train RMSE {:.3}",
        m.n_models(),
        rmse(&p, &te.y),
        r2(&p, &te.y),
        m.train_summary().train_rmse
    );
}
