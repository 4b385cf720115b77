//! Plant speed: one simulated second (1000 steps of h = 1 ms, 100 control ticks with a new
//! command and a sensor sample each). Realtime factor = 1 s / reported time.
#![allow(clippy::needless_range_loop)]
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use excavator::*;

#[path = "../examples/common/drive.rs"]
mod drive;
use drive::Drive;

fn plant_second(c: &mut Criterion) {
    let xcav14 = SimulatedMachine::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/machines/xcav14.toml"),
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs/machines/xcav14.sim.toml"),
    )
    .unwrap();
    // The lag model (xcav11) and the compressible one with friction (xcav14).
    for (name, cfg) in [
        ("xcav11", SimulatedMachine::default_machine()),
        ("xcav14", xcav14),
    ] {
        let mut drive = Drive::new(&cfg).unwrap();
        c.bench_function(
            &format!("plant {name}: 1 simulated second (1000 x 1 ms, 100 ticks)"),
            |b| {
                b.iter(|| {
                    for _ in 0..100 {
                        drive.tick();
                    }
                    black_box(drive.plant.truth())
                })
            },
        );
    }
}

fn estimator_and_reference(c: &mut Criterion) {
    let cfg = SimulatedMachine::default_machine();
    let kin = Kinematics::new(&cfg.description);
    let start = kin.inverse(Pose::new(5.5, -0.5, -0.6)).unwrap();
    let traj = Trajectory::plan(&TaskConfig::default_leveling(), &kin, start).unwrap();
    let mut k = 0u64;
    c.bench_function("trajectory: sample", |b| {
        b.iter(|| {
            k = (k + 1) % 5000;
            black_box(traj.sample(k as f64 * 0.01))
        })
    });
    let mut est = CausalEstimator::new(0.01, 5.0);
    let mut x = 0.0;
    c.bench_function("estimator: update", |b| {
        b.iter(|| {
            x += 1e-4;
            black_box(est.update(black_box(x)))
        })
    });
}

criterion_group!(benches, plant_second, estimator_and_reference);
criterion_main!(benches);
