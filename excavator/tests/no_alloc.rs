//! The per-tick paths must not allocate: plant step/advance/apply/measure/truth (the lag model
//! and the compressible one of xcav14, with its linearised modes), the causal
//! estimator, the Δp low-pass, trajectory sampling, excitation sampling and the workspace guard.
#![allow(clippy::needless_range_loop)]
use excavator::*;

#[global_allocator]
static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

use testkit::count_allocations as counted;

#[test]
fn tick_paths_do_not_allocate() {
    let cfg = SimulatedMachine::default_machine();
    let mut plant = Plant::new(&cfg, Mode::Normal, 1).unwrap();
    // The held-out machine steps compressible cylinders with friction, hysteresis and substeps.
    let held_out = SimulatedMachine::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/machines/xcav14.toml"),
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs/machines/xcav14.sim.toml"),
    )
    .unwrap();
    let mut plant14 = Plant::new(&held_out, Mode::Power, 1).unwrap();
    let kin = Kinematics::new(&cfg.description);
    let start = plant.truth().s;
    let traj = Trajectory::plan(&TaskConfig::default_leveling(), &kin, start).unwrap();
    let mut est = [
        CausalEstimator::new(0.01, 5.0),
        CausalEstimator::new(0.01, 5.0),
        CausalEstimator::new(0.01, 5.0),
    ];
    let mut lp = LowPass::new(0.01, 5.0);
    let mut aprbs = Excitation::new(
        &ExcitationConfig::Aprbs {
            hold_min: 0.2,
            hold_max: 1.5,
            amplitude: 100.0,
            cylinders: vec![0, 1, 2],
            zero_probability: 0.1,
        },
        3,
        0.01,
    )
    .unwrap();
    let mut ms = Excitation::new(
        &ExcitationConfig::Multisine {
            f_min: 0.05,
            f_max: 3.0,
            period: 20.0,
            amplitude: 80.0,
            cylinders: vec![0, 1, 2],
        },
        3,
        0.01,
    )
    .unwrap();
    let mut guard = WorkspaceGuard::new(&kin, 0.1);

    // Sanity check that the counter works at all.
    let (_, n) = counted(|| vec![1u8; 16]);
    assert!(n >= 1);

    let (checksum, n) = counted(|| {
        let mut acc = 0.0;
        for k in 0..3000 {
            let t = k as f64 * 0.01;
            let m = plant.measure();
            let r = traj.sample(t);
            let r2 = traj.sample_preview(t, 0.05);
            let u = guard.filter(m.s, aprbs.sample(t));
            let u2 = ms.sample(t);
            plant.apply([u[0] + 0.0 * u2[0], u[1], u[2]]);
            plant.advance(0.01);
            plant.step();
            let m14 = plant14.measure();
            plant14.apply(guard.filter(m14.s, aprbs.sample(t)));
            plant14.advance(0.01);
            let modes = plant14.cylinder_modes();
            acc += modes[0].map_or(0.0, |m| m.frequency_hz) + plant14.truth().p_a[0];
            let tr = plant.truth();
            for (i, e) in est.iter_mut().enumerate() {
                let (v, a) = e.update(m.s[i]);
                acc += v + a;
            }
            acc += lp.update(m.dp_sys) + r.s[0] + r2.v[1] + tr.tcp.z;
        }
        acc
    });
    assert!(checksum.is_finite());
    assert_eq!(n, 0, "{n} allocations on the tick path");
}
