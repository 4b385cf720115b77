//! Realtime factor of the plant alone: `cargo run --release -p excavator --example plant_speed
//! -- <machine file> [simulated seconds]` runs APRBS through the workspace guard at 100 Hz and
//! prints simulated time / wall time (on a loaded machine, compare with `perf stat`'s task-clock).
use excavator::*;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let file = args
        .next()
        .ok_or("usage: plant_speed <machine file> [seconds]")?;
    let seconds: f64 = match args.next() {
        Some(s) => s.parse().map_err(|e| format!("seconds `{s}`: {e}"))?,
        None => 200.0,
    };
    let cfg = MachineConfig::load(std::path::Path::new(&file))?;
    let mut plant = Plant::new(&cfg, Mode::Normal, 1)?;
    let mut exc = Excitation::new(
        &ExcitationConfig::Aprbs {
            hold_min: 0.2,
            hold_max: 1.5,
            amplitude: 100.0,
            cylinders: vec![0, 1, 2],
            zero_probability: 0.0,
        },
        1,
        0.01,
    )?;
    let mut guard = WorkspaceGuard::new(plant.kinematics(), 0.1);
    let ticks = (seconds * 100.0).round() as u64;
    let start = Instant::now();
    for k in 0..ticks {
        let m = plant.measure();
        plant.apply(guard.filter(m.s, exc.sample(k as f64 * 0.01)));
        plant.advance(0.01);
    }
    let wall = start.elapsed().as_secs_f64();
    println!(
        "{}: {seconds} s simulated in {wall:.3} s wall: {:.0}x realtime (final z {:.3} m)",
        cfg.name,
        seconds / wall,
        plant.truth().tcp.z
    );
    Ok(())
}
