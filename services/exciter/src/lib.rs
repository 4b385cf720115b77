//! `xcav exciter`: plays the stack's excitation programme on the three command topics, in place
//! of the controllers, with the workspace guard keeping the cylinders off their end stops.

#![warn(missing_docs)]

use std::time::Duration;

use anyhow::{Context, Result};
use excavator::{Excitation, Kinematics, MachineConfig, WorkspaceGuard};
use shm_types::*;
use xcav_runtime::{CommonArgs, Domain, Lifecycle, Runtime, ServiceQos};
use xcav_stack::Stack;

/// Command line of `xcav exciter`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExciterArgs {
    /// Stack, domain, lockstep.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Runs the exciter until SIGINT/SIGTERM.
pub fn run(args: ExciterArgs) -> Result<()> {
    let stack = Stack::load(&args.common.stack)?;
    let file = args.common.stack.display().to_string();
    let section = stack
        .exciter
        .clone()
        .with_context(|| format!("{file}: the stack has no [exciter] section"))?;
    let machine = MachineConfig::load(&stack.plant.machine)
        .with_context(|| format!("loading machine file {}", stack.plant.machine.display()))?;
    let kin = Kinematics::new(&machine);
    let period = stack.period_s();
    let mut segments = Vec::with_capacity(section.segments.len());
    let mut end = 0.0;
    for (i, seg) in section.segments.iter().enumerate() {
        let exc = Excitation::new(
            &seg.signal,
            stack.run.seed.wrapping_add(i as u64 * 7919),
            period,
        )
        .with_context(|| format!("{file}: field `exciter.segments[{i}].signal`"))?;
        end += seg.duration_s;
        segments.push((end, end - seg.duration_s, exc));
    }
    let mut guard = WorkspaceGuard::new(&kin, section.guard_margin_m);

    let domain = Domain::new(&args.common.domain)?;
    let rt = Runtime::new(&domain, "exciter")?;
    let mut life = Lifecycle::new(&rt, args.common.lockstep)?;
    let mut states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut outs = Vec::with_capacity(N_CYLINDERS);
    for c in 0..N_CYLINDERS {
        outs.push(
            rt.publisher::<Command>(&command_service(c), ServiceQos::SINGLE)
                .with_context(|| format!("is a controller for `{}` running?", cylinder_name(c)))?,
        );
    }
    life.ready()?;

    while !rt.shutdown().requested() {
        let Some(st) = states.recv_timeout(Duration::from_millis(100))? else {
            continue;
        };
        let t = st.header.tick as f64 * period;
        let raw = match segments.iter_mut().find(|(end, _, _)| t < *end) {
            Some((_, start, exc)) => exc.sample(t - *start),
            None => [0.0; N_CYLINDERS],
        };
        let u = guard.filter(st.s, raw);
        for (c, out) in outs.iter_mut().enumerate() {
            out.publish(Command {
                header: Header {
                    tick: st.header.tick,
                    t_origin_ns: st.header.t_origin_ns,
                    ..Header::default()
                },
                u: u[c],
                u_ff: raw[c],
                u_fb: u[c] - raw[c],
                cylinder: c as u32,
                ..Command::default()
            })?;
        }
        life.ack(st.header.tick, st.header.t_origin_ns)?;
    }
    life.done()?;
    Ok(())
}
