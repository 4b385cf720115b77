//! A test-only plant built on nothing but the wire contract (`shm-types`) and the runtime ports:
//! three cylinders as first-order velocity lags, v̇ = (k·u − v)/τ, no hydraulics, no `excavator`.
//! It stands in for a hardware process in the end-to-end test of the plant swap.
//!
//! Usage: `xcav-contract-plant --domain D --ticks N [--lockstep]` (domain also from XCAV_DOMAIN).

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
    let rt = Runtime::new(&Domain::new(&domain)?, "plant")?;
    let mut life = Lifecycle::new(&rt, false)?;
    let mut state_pub = rt.publisher::<PlantState>(PLANT_STATE, ServiceQos::SINGLE)?;
    let mut cmds: Vec<_> = (0..N_CYLINDERS)
        .map(|c| rt.subscriber::<Command>(&command_service(c), ServiceQos::SINGLE, 8))
        .collect::<Result<_, _>>()?;
    let mut acks = rt.subscriber::<TickDone>(TICK_DONE, ServiceQos::SHARED, 64)?;
    let mut control = rt.subscriber::<RunControl>(RUN_CONTROL, ServiceQos::SINGLE, 4)?;
    life.ready(WAIT_NONE, &Granted::current())?;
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
    for tick in 0..ticks {
        if rt.shutdown().requested() {
            break;
        }
        if participants == 0 {
            periodic.wait_for(tick);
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
            cmd_tick_applied: [u64::MAX; N_CYLINDERS],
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
        for (c, sub) in cmds.iter_mut().enumerate() {
            if let Some(cmd) = sub.latest()? {
                u[c] = if cmd.u.is_finite() {
                    cmd.u.clamp(-100.0, 100.0)
                } else {
                    0.0
                };
            }
            v[c] += dt / tau * (gain * u[c] - v[c]);
            s[c] += dt * v[c];
        }
    }
    life.done()?;
    Ok(())
}
