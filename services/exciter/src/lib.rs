//! `xcav exciter`: plays the stack's excitation programme on the three command topics, in place
//! of the controllers, with the workspace guard keeping the cylinders off their end stops.

#![warn(missing_docs)]

use anyhow::{Context, Result};
use excavator::{Excitation, Kinematics, MachineConfig, WorkspaceGuard};
use shm_types::*;
use xcav_runtime::{
    CommonArgs, Domain, Executor, Publisher, ServiceQos, Task, TaskError, TickInfo,
};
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
    let guard = WorkspaceGuard::new(&kin, section.guard_margin_m);

    let settings = stack.task_settings(args.common.process.as_deref(), args.common.lockstep)?;
    let domain = Domain::new(&args.common.domain)?;
    let exec = Executor::new(&domain, "exciter", settings)?;
    let rt = exec.runtime();
    let states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut outs = Vec::with_capacity(N_CYLINDERS);
    for c in 0..N_CYLINDERS {
        outs.push(
            rt.publisher::<Command>(&command_service(c), ServiceQos::SINGLE)
                .with_context(|| format!("is a controller for `{}` running?", cylinder_name(c)))?,
        );
    }
    let mut task = ExciterTask {
        period,
        segments,
        guard,
        outs,
    };
    exec.run(states, &mut task)?;
    Ok(())
}

/// The exciter's tick: the programme's command for this instant, guarded, on all three topics.
struct ExciterTask {
    period: f64,
    /// (end [s], start [s], signal) per segment.
    segments: Vec<(f64, f64, Excitation)>,
    guard: WorkspaceGuard,
    outs: Vec<Publisher<Command>>,
}

impl Task for ExciterTask {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        let t = st.header.tick as f64 * self.period;
        let raw = match self.segments.iter_mut().find(|(end, _, _)| t < *end) {
            Some((_, start, exc)) => exc.sample(t - *start),
            None => [0.0; N_CYLINDERS],
        };
        let u = self.guard.filter(st.s, raw);
        for (c, out) in self.outs.iter_mut().enumerate() {
            out.publish(Command {
                header: at.header(),
                u: u[c],
                u_ff: raw[c],
                u_fb: u[c] - raw[c],
                cylinder: c as u32,
                setpoint_tick: TICK_NONE,
                ..Command::default()
            })?;
        }
        Ok(())
    }
}
