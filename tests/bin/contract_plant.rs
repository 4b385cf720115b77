//! A deliberately non-conforming test plant, for the conformance kit's tests: three cylinders as
//! first-order velocity lags, v̇ = (k·u − v)/τ, on the runtime's ports. It keeps every cylinder's
//! last command forever (no staleness handling), reports no applied command ticks and never
//! flags a lost participant; `--break gap` also skips tick 100, `--break ready` never reports
//! READY. `--break coast` reports what it applied and goes "safe" by the book (no command
//! within 5 ticks: `cmd_tick_applied` none, `FAULT_STALE_COMMANDS`) but its cylinders coast on
//! at the last command: a plant that keeps moving after stop. `xcav conformance` must reject
//! each, naming the contract point.
//!
//! Usage: `xcav-contract-plant --ticks N [--break gap|ready|coast]` (domain from XCAV_DOMAIN).

use std::time::Duration;

use shm_types::*;
use xcav_runtime::{
    clock, Barrier, Domain, Granted, Lifecycle, PeriodicClock, Runtime, ServiceQos,
};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let domain = arg("--domain")
        .or_else(|| std::env::var("XCAV_DOMAIN").ok())
        .ok_or("--domain missing")?;
    let ticks: u64 = arg("--ticks").ok_or("--ticks missing")?.parse()?;
    let broken = arg("--break").unwrap_or_default();
    let rt = Runtime::new(&Domain::new(&domain)?, "plant")?;
    let mut life = Lifecycle::new(&rt, false)?;
    let mut state_pub = rt.publisher::<PlantState>(PLANT_STATE, ServiceQos::SINGLE)?;
    let mut cmds: Vec<_> = (0..N_CYLINDERS)
        .map(|c| rt.subscriber::<Command>(&command_service(c), ServiceQos::SINGLE, 8))
        .collect::<Result<_, _>>()?;
    let mut acks = rt.subscriber::<TickDone>(TICK_DONE, ServiceQos::SHARED, 64)?;
    let mut control = rt.subscriber::<RunControl>(RUN_CONTROL, ServiceQos::SINGLE, 4)?;
    if broken != "ready" {
        life.ready(WAIT_NONE, &Granted::current())?;
    }
    let participants = loop {
        if rt.shutdown().requested() {
            return Ok(());
        }
        if let Some(c) = control.recv_timeout(Duration::from_millis(100))? {
            break c.participants as usize;
        }
    };
    let (dt, tau, gain) = (0.01, 0.15, 0.002); // 100 % → 0.2 m/s
    let mut barrier = Barrier::new(participants);
    let periodic = PeriodicClock::start(10_000_000);
    let mut s = [1.9, 2.3, 1.7];
    let mut v = [0.0; N_CYLINDERS];
    let mut u = [0.0; N_CYLINDERS];
    // `--break coast`: the newest command's tick per cylinder, what the next state reports
    // applied, and its faults.
    const STALE: u64 = 5;
    let coast = broken == "coast";
    let mut newest: [Option<u64>; N_CYLINDERS] = [None; N_CYLINDERS];
    let mut applied = [TICK_NONE; N_CYLINDERS];
    let mut faults = 0;
    for tick in 0..ticks {
        if rt.shutdown().requested() {
            break;
        }
        if participants == 0 {
            periodic.wait_for(tick);
        }
        if broken == "gap" && tick == 100 {
            continue;
        }
        state_pub.publish(PlantState {
            header: Header {
                tick,
                t_origin_ns: clock::now_ns(),
                ..Header::default()
            },
            s,
            dp_sys: 25.0,
            time_s: tick as f64 * dt,
            mode: MODE_UNKNOWN,
            cmd_tick_applied: applied,
            faults,
            ..PlantState::default()
        })?;
        if participants > 0 {
            barrier.begin(tick);
            let start = std::time::Instant::now();
            while !barrier.complete() && !rt.shutdown().requested() {
                if start.elapsed() > Duration::from_secs(2) {
                    barrier.time_out();
                    break;
                }
                if let Some(a) = acks.recv_timeout(Duration::from_millis(100))? {
                    barrier.offer(&a);
                }
            }
        } else {
            periodic.wait_within(tick, 0.9);
        }
        faults = 0;
        for (c, sub) in cmds.iter_mut().enumerate() {
            let cmd = if coast {
                // The newest command that answers a published state.
                let mut found = None;
                while let Some(cmd) = sub.try_recv()? {
                    if cmd.header.tick <= tick {
                        found = Some(cmd);
                    }
                }
                found
            } else {
                sub.latest()?
            };
            if let Some(cmd) = cmd {
                u[c] = if cmd.u.is_finite() {
                    cmd.u.clamp(-100.0, 100.0)
                } else {
                    0.0
                };
                newest[c] = Some(cmd.header.tick);
            }
            if coast {
                // Reported by the book; the valve, though, keeps the last opening (`u`).
                match newest[c] {
                    Some(j) if j + STALE >= tick => applied[c] = j,
                    _ => {
                        applied[c] = TICK_NONE;
                        if tick >= STALE {
                            faults |= FAULT_STALE_COMMANDS;
                        }
                    }
                }
            }
            v[c] += dt / tau * (gain * u[c] - v[c]);
            s[c] += dt * v[c];
        }
    }
    life.done()?;
    Ok(())
}
