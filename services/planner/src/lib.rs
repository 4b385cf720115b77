//! `xcav planner`: the stack's TCP task → cylinder setpoints.
//!
//! On the first plant state the planner plans the task from the measured pose (approach, then
//! strokes). On every state of tick k it publishes the setpoint for tick k+1, so it is never on
//! the critical path; each setpoint also carries v_R and a_R `preview_s` ahead, for the
//! feed-forward to lead the plant's dead time.

#![warn(missing_docs)]

use anyhow::{Context, Result};
use excavator::{Kinematics, MachineConfig, Phase, Reference, Trajectory};
use shm_types::*;
use xcav_runtime::{
    CommonArgs, Domain, Executor, Publisher, ServiceQos, Task, TaskError, TickInfo,
};
use xcav_stack::{PlannerSection, Stack};

/// Command line of `xcav planner`.
#[derive(Debug, Clone, clap::Args)]
pub struct PlannerArgs {
    /// Stack, domain, lockstep.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Maps a trajectory phase onto the wire value.
pub fn phase_code(p: Phase) -> u32 {
    match p {
        Phase::Approach => PHASE_APPROACH,
        Phase::Tracking => PHASE_TRACKING,
        Phase::Pause => PHASE_PAUSE,
        Phase::Done => PHASE_DONE,
    }
}

/// The setpoint of `tick`, sampled at `t` with a preview of `preview_s`. Allocation free.
pub fn setpoint(traj: &Trajectory, tick: u64, t: f64, preview_s: f64) -> Setpoint {
    let r: Reference = traj.sample(t);
    let p: Reference = traj.sample(t + preview_s);
    Setpoint {
        header: Header {
            tick,
            ..Header::default()
        },
        s: r.s,
        v: r.v,
        a: r.a,
        v_preview: p.v,
        a_preview: p.a,
        tcp: [r.tcp.x, r.tcp.z, r.tcp.phi],
        preview_s,
        phase: phase_code(r.phase),
        reserved: 0,
    }
}

/// The planner's tick: plan on the first state, then the setpoint of the next tick.
struct PlannerTask {
    section: PlannerSection,
    kin: Kinematics,
    period_s: f64,
    stack_file: std::path::PathBuf,
    out: Publisher<Setpoint>,
    plan: Option<(Trajectory, u64)>,
}

impl Task for PlannerTask {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        let k = st.header.tick;
        if self.plan.is_none() {
            let traj =
                Trajectory::plan(&self.section.task, &self.kin, st.s).with_context(|| {
                    format!("{}: planning [planner.task]", self.stack_file.display())
                })?;
            tracing::info!(
                duration_s = traj.duration(),
                "trajectory planned from the measured pose"
            );
            self.plan = Some((traj, k));
        }
        if let Some((traj, k0)) = &self.plan {
            // A plant that restarts its tick count is a new run: hold at the plan's start.
            let next = k.saturating_add(1);
            let t = next.saturating_sub(*k0) as f64 * self.period_s;
            let mut sp = setpoint(traj, next, t, self.section.preview_s);
            sp.header = Header {
                tick: next,
                ..at.header()
            };
            self.out.publish(sp)?;
        }
        Ok(())
    }
}

/// Runs the planner until SIGINT/SIGTERM.
pub fn run(args: PlannerArgs) -> Result<()> {
    let stack = Stack::load(&args.common.stack)?;
    let section = stack.planner.clone().with_context(|| {
        format!(
            "{}: the stack has no [planner] section",
            args.common.stack.display()
        )
    })?;
    let machine = MachineConfig::load(&stack.plant.machine)
        .with_context(|| format!("loading machine file {}", stack.plant.machine.display()))?;
    let settings = stack.task_settings(args.common.process.as_deref(), args.common.lockstep)?;

    let domain = Domain::new(&args.common.domain)?;
    let exec = Executor::new(&domain, "planner", settings)?;
    let rt = exec.runtime();
    let states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut task = PlannerTask {
        kin: Kinematics::new(&machine),
        period_s: stack.period_s(),
        stack_file: args.common.stack.clone(),
        out: rt.publisher::<Setpoint>(SETPOINT, ServiceQos::SINGLE)?,
        section,
        plan: None,
    };
    exec.run(states, &mut task)?;
    Ok(())
}
