//! `xcav exciter`: plays the stack's excitation programme on the three command topics, in place
//! of the controllers, with the workspace guard keeping the cylinders off their end stops and
//! the safety envelope (its workspace shrunk by the guard margin, so the exciter stays inside
//! it) on every command.

#![warn(missing_docs)]

use anyhow::{Context, Result};
use excavator::{Excitation, Kinematics, WorkspaceGuard};
use shm_types::*;
use xcav_envelope::Envelope;
use xcav_runtime::{
    CommonArgs, Domain, Executor, Publisher, ServiceQos, Subscriber, Task, TaskError, TickInfo,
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
    let machine = stack.machine().with_context(|| file.clone())?;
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
    let envelope = Envelope::new(
        &machine,
        period,
        stack.operator.as_ref().map(|o| o.timeout_s()),
    )
    .with_margin(section.guard_margin_m);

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
        envelope,
        operator: rt.polled_subscriber::<Operator>(OPERATOR, ServiceQos::SHARED, 4)?,
        outs,
    };
    exec.run(states, &mut task)?;
    tracing::info!(
        envelope = %task.envelope.summary(),
        "exciter stopped"
    );
    Ok(())
}

/// The exciter's tick: the programme's command for this instant, guarded, on all three topics.
struct ExciterTask {
    period: f64,
    /// (end [s], start [s], signal) per segment.
    segments: Vec<(f64, f64, Excitation)>,
    guard: WorkspaceGuard,
    envelope: Envelope,
    operator: Subscriber<Operator>,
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
        let now = xcav_runtime::clock::now_ns();
        if let Some(op) = self.operator.latest()? {
            self.envelope.offer_operator(&op, now);
        }
        for (c, out) in self.outs.iter_mut().enumerate() {
            let (applied, envelope) = self.envelope.apply(c, st.s, u[c], now);
            out.publish(Command {
                header: at.header(),
                // The guard's command unless the envelope changed it (then flagged).
                u: if envelope != 0 { applied } else { u[c] },
                u_ff: raw[c],
                u_fb: u[c] - raw[c],
                cylinder: c as u32,
                setpoint_tick: TICK_NONE,
                envelope,
                ..Command::default()
            })?;
        }
        Ok(())
    }
}
