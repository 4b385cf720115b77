//! Realtime factor of the plant alone: `cargo run --release -p excavator --example plant_speed
//! -- <machine description> <simulator parameters> [simulated seconds]` runs APRBS through the workspace guard at 100 Hz and
//! prints simulated time / wall time (on a loaded machine, compare with `perf stat`'s task-clock).
use excavator::*;

mod common;
use common::drive::Drive;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: plant_speed <machine description> <simulator parameters> [seconds]";
    let file = args.next().ok_or(usage)?;
    let params = args.next().ok_or(usage)?;
    let seconds: f64 = match args.next() {
        Some(s) => s.parse().map_err(|e| format!("seconds `{s}`: {e}"))?,
        None => 200.0,
    };
    let cfg = SimulatedMachine::load(std::path::Path::new(&file), std::path::Path::new(&params))?;
    let mut drive = Drive::new(&cfg)?;
    let ticks = (seconds * 100.0).round() as u64;
    let start = Instant::now();
    for _ in 0..ticks {
        drive.tick();
    }
    let wall = start.elapsed().as_secs_f64();
    println!(
        "{}: {seconds} s simulated in {wall:.3} s wall: {:.0}x realtime (final z {:.3} m)",
        cfg.description.name,
        seconds / wall,
        drive.plant.truth().tcp.z
    );
    Ok(())
}
