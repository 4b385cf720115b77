//! `xcav planner`: the stack's TCP task → cylinder setpoints.
//!
//! On the first plant state the planner plans the task from the measured pose (approach, then
//! strokes). On every state of tick k it publishes the setpoint for tick k+1, so it is never on
//! the critical path; each setpoint also carries v_R and a_R `preview_s` ahead, for the
//! feed-forward to lead the plant's dead time.

#![warn(missing_docs)]

use std::time::Duration;

use anyhow::{Context, Result};
use excavator::{Kinematics, MachineConfig, Phase, Reference, Trajectory};
use shm_types::*;
use xcav_runtime::{CommonArgs, Domain, Lifecycle, Runtime, ServiceQos};
use xcav_stack::Stack;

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
    let kin = Kinematics::new(&machine);
    let period = stack.period_s();

    let domain = Domain::new(&args.common.domain)?;
    let rt = Runtime::new(&domain, "planner")?;
    let mut life = Lifecycle::new(&rt, args.common.lockstep)?;
    let mut states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut out = rt.publisher::<Setpoint>(SETPOINT, ServiceQos::SINGLE)?;
    life.ready()?;

    let mut plan: Option<(Trajectory, u64)> = None;
    while !rt.shutdown().requested() {
        let Some(st) = states.recv_timeout(Duration::from_millis(100))? else {
            continue;
        };
        let k = st.header.tick;
        if plan.is_none() {
            let traj = Trajectory::plan(&section.task, &kin, st.s).with_context(|| {
                format!("{}: planning [planner.task]", args.common.stack.display())
            })?;
            tracing::info!(
                duration_s = traj.duration(),
                "trajectory planned from the measured pose"
            );
            plan = Some((traj, k));
        }
        if let Some((traj, k0)) = &plan {
            let t = (k + 1 - k0) as f64 * period;
            let mut sp = setpoint(traj, k + 1, t, section.preview_s);
            sp.header.t_origin_ns = st.header.t_origin_ns;
            out.publish(sp)?;
        }
        life.ack(k, st.header.t_origin_ns)?;
    }
    life.done()?;
    Ok(())
}
