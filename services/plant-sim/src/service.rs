//! The plant process: ports, clock modes, run control.

use std::time::Duration;

use anyhow::{bail, Context, Result};
use excavator::{Kinematics, MachineConfig, Mode, Plant};
use shm_types::*;
use xcav_runtime::{
    clock, Barrier, BarrierOutcome, CommonArgs, Domain, Lifecycle, PeriodicClock, Runtime,
    ServiceQos,
};
use xcav_stack::{Clock, Stack};

use crate::CommandGate;

/// Command line of `xcav plant-sim`.
#[derive(Debug, Clone, clap::Args)]
pub struct PlantArgs {
    /// Stack, domain, lockstep.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Runs the simulated plant for the stack's duration (or until SIGINT/SIGTERM).
pub fn run(args: PlantArgs) -> Result<()> {
    let stack = Stack::load(&args.common.stack)?;
    let machine = MachineConfig::load(&stack.plant.machine)
        .with_context(|| format!("loading machine file {}", stack.plant.machine.display()))?;
    let mut plant = Plant::new(&machine, stack.plant.mode, stack.run.seed)
        .context("building the plant model")?;
    let kin = Kinematics::new(&machine);
    let initial = stack.plant.initial.unwrap_or_else(|| {
        let mid = |i| {
            let (lo, hi) = kin.stroke(i);
            0.5 * (lo + hi)
        };
        [mid(0), mid(1), mid(2)]
    });
    plant.set_initial_lengths(initial);
    let mode = match stack.plant.mode {
        Mode::Normal => MODE_NORMAL,
        Mode::Power => MODE_POWER,
    };

    let domain = Domain::new(&args.common.domain)?;
    let rt = Runtime::new(&domain, "plant")?;
    let mut life = Lifecycle::new(&rt, false)?;
    let mut state_pub = rt.publisher::<PlantState>(PLANT_STATE, ServiceQos::SINGLE)?;
    let mut truth_pub = rt.publisher::<PlantTruth>(PLANT_TRUTH, ServiceQos::SINGLE)?;
    let mut cmd_subs = Vec::with_capacity(N_CYLINDERS);
    for c in 0..N_CYLINDERS {
        cmd_subs.push(rt.subscriber::<Command>(&command_service(c), ServiceQos::SINGLE, 8)?);
    }
    let mut acks = rt.subscriber::<TickDone>(TICK_DONE, ServiceQos::SHARED, 64)?;
    let mut control = rt.subscriber::<RunControl>(RUN_CONTROL, ServiceQos::SINGLE, 4)?;
    life.ready()?;

    // Wait for the launcher's start: by then every participant's subscribers exist.
    let start = loop {
        if rt.shutdown().requested() {
            return Ok(());
        }
        if let Some(c) = control.recv_timeout(Duration::from_millis(100))? {
            if c.command == RUN_START {
                break c;
            }
        }
    };
    let lockstep = stack.run.clock == Clock::Lockstep;
    let mut barrier = Barrier::new(start.participants as usize);
    let mut gate = CommandGate::new(stack.plant.stale_ticks);
    let period_s = stack.period_s();
    let period_ns = (stack.run.period_ms * 1e6) as u64;
    let barrier_timeout = Duration::from_secs_f64(stack.run.barrier_timeout_s);
    let ticks = stack.ticks();
    let mut overruns = 0u64;
    let mut faults = 0u32;
    let mut applied = [u64::MAX; N_CYLINDERS];
    let periodic = PeriodicClock::start(period_ns);
    tracing::info!(
        ticks,
        lockstep,
        participants = start.participants,
        "plant running"
    );

    for tick in 0..ticks {
        if rt.shutdown().requested() {
            break;
        }
        if !lockstep && periodic.wait_for(tick) {
            overruns += 1;
        }
        let t_origin = clock::now_ns();
        let m = plant.measure();
        let header = Header {
            tick,
            t_origin_ns: t_origin,
            ..Header::default()
        };
        let truth = plant.truth();
        state_pub.publish(PlantState {
            header,
            s: m.s,
            p_a: m.p_a,
            p_b: m.p_b,
            p_pump: m.p_pump,
            p_ls: m.p_ls,
            dp_sys: m.dp_sys,
            time_s: plant.time(),
            cmd_tick_applied: applied,
            late_commands: gate.late(),
            overruns,
            mode,
            faults,
        })?;
        truth_pub.publish(PlantTruth {
            header,
            s: truth.s,
            v: truth.v,
            a: truth.a,
            tcp: [truth.tcp.x, truth.tcp.z, truth.tcp.phi],
            dp_sys: truth.dp_sys,
            pump_flow_lpm: truth.pump_flow,
            saturated: u32::from(truth.saturated),
            reserved: 0,
        })?;
        faults = 0;

        if lockstep {
            barrier.begin(tick);
            let wait_start = std::time::Instant::now();
            while !barrier.complete() {
                if rt.shutdown().requested() {
                    break;
                }
                let left = barrier_timeout.saturating_sub(wait_start.elapsed());
                match acks.recv_timeout(left)? {
                    Some(ack) => {
                        barrier.offer(&ack);
                    }
                    None if wait_start.elapsed() >= barrier_timeout => {
                        if let BarrierOutcome::Dropped(who) = barrier.time_out() {
                            tracing::warn!(
                                tick,
                                ?who,
                                "lockstep participants stopped acknowledging; dropped"
                            );
                        }
                        faults |= FAULT_PARTICIPANT_LOST;
                    }
                    None => {}
                }
            }
        } else {
            // Realtime: commands for this tick arrive during the period; take them at its end.
            periodic.wait_within(tick, 0.9);
        }
        for (c, sub) in cmd_subs.iter_mut().enumerate() {
            while let Some(cmd) = sub.try_recv()? {
                gate.offer(c, cmd);
            }
        }
        let (u, used, f) = gate.select(tick);
        faults |= f;
        applied = used;
        plant.apply(u);
        plant.advance(period_s);
    }
    if rt.shutdown().requested() {
        tracing::info!("plant stopped by signal");
    } else {
        tracing::info!(
            ticks,
            late = gate.late(),
            overruns,
            "plant finished its run"
        );
    }
    life.done()?;
    if !lockstep && overruns > ticks / 2 {
        bail!("the plant missed {overruns} of {ticks} deadlines");
    }
    Ok(())
}
