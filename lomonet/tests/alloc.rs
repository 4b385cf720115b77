//! A counting global allocator proves that `predict`, `validities`, `gradient_x`,
//! `set_weights` and `LocalRls::update` never touch the heap.
use lomonet::{train, Dataset, LocalRls, RlsConfig, TrainConfig};

#[global_allocator]
static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

// The only test in this binary, so no other test thread allocates meanwhile.
#[test]
fn hot_paths_do_not_allocate() {
    let mut d = Dataset::new(vec!["v".into(), "a".into(), "dp".into()], "u".into());
    let mut s = 1u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..6000 {
        let (v, a, p) = (rnd() * 2.0 - 1.0, rnd() * 2.0 - 1.0, 20.0 + 200.0 * rnd());
        d.push(&[v, a, p], 50.0 * v / (p / 100.0).sqrt() + 3.0 * a)
            .unwrap();
    }
    let names = vec!["v".to_string(), "a".to_string(), "dp".to_string()];
    let cfg = TrainConfig {
        x_inputs: names.clone(),
        z_inputs: names,
        max_models: 110,
        smoothness: 1.5,
        ..Default::default()
    };
    let mut m = train(&d, None, &cfg, &mut |_| {}).unwrap();
    assert_eq!(m.n_models(), 110);
    let mut rls = LocalRls::new(&m, RlsConfig::default()).unwrap();
    let mut phi = vec![0.0; m.n_models()];
    let mut grad = [0.0; 3];
    let w = m.weights().to_vec();
    let f = [0.3, -0.2, 120.0];
    let (acc, allocations) = testkit::count_allocations(|| {
        let mut acc = 0.0;
        for k in 0..1000 {
            let x = [f[0] + 1e-3 * k as f64, f[1], f[2]];
            acc += m.predict(&x);
            acc += m.validities(&x, &mut phi) as f64;
            m.gradient_x(&x, &mut grad);
            let u = rls.update(&x, 20.0);
            acc += u.prediction + rls.predict(&x);
            assert!(!u.rejected);
            let _ = rls.update(&[f64::NAN, 0.0, 0.0], 1.0);
        }
        m.set_weights(&w).unwrap();
        acc
    });
    assert!(acc.is_finite());
    assert_eq!(allocations, 0, "hot paths allocated {allocations} times");
}
