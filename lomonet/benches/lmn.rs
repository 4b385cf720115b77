//! Criterion benchmarks: training 110 LLMs on 60 000 samples × 3 inputs, `predict` with
//! 110 LLMs, one RLS update with 110 LLMs.
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use lomonet::{train, Dataset, LocalRls, RlsConfig, TrainConfig};
use std::time::Duration;

fn data(n: usize, seed: u64) -> Dataset {
    let mut s = seed;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut d = Dataset::new(
        vec!["speed".into(), "accel".into(), "dp_sys".into()],
        "u".into(),
    );
    for _ in 0..n {
        let (v, a, p) = (2.4 * rnd() - 1.2, 8.0 * rnd() - 4.0, 20.0 + 230.0 * rnd());
        let q = (v + 0.05 * a) / (p / 100.0).sqrt().max(0.2);
        let u = (60.0 * q.signum() * q.abs().powf(0.7)).clamp(-100.0, 100.0) + (rnd() - 0.5);
        d.push(&[v, a, p], u).unwrap();
    }
    d
}

fn cfg() -> TrainConfig {
    let n: Vec<String> = ["speed", "accel", "dp_sys"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    TrainConfig {
        x_inputs: n.clone(),
        z_inputs: n,
        max_models: 110,
        smoothness: 1.5,
        ..Default::default()
    }
}

fn benches(c: &mut Criterion) {
    let d = data(60_000, 1);
    let mut g = c.benchmark_group("train");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("train_110_llms_60000x3", |b| {
        b.iter(|| train(black_box(&d), None, &cfg(), &mut |_| {}).unwrap())
    });
    g.finish();

    let m = train(&d, None, &cfg(), &mut |_| {}).unwrap();
    assert_eq!(m.n_models(), 110);
    let probe = data(1024, 2);
    let mut k = 0;
    c.bench_function("predict_110_llms", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            m.predict(black_box(probe.row(k)))
        })
    });
    let mut grad = [0.0; 3];
    c.bench_function("gradient_110_llms", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            m.gradient_x(black_box(probe.row(k)), &mut grad);
            grad[0]
        })
    });
    let mut rls = LocalRls::new(&m, RlsConfig::default()).unwrap();
    c.bench_function("rls_update_110_llms", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            rls.update(black_box(probe.row(k)), probe.y[k]).prediction
        })
    });
}

criterion_group!(all, benches);
criterion_main!(all);
