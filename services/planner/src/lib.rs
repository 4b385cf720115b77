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

/// The setpoint tick and trajectory time for the state of tick `k`, the plan having started
/// at tick `k0`. A plant that restarted its tick count (`k < k0`) holds the plan's start
/// instead of underflowing.
pub fn next_reference(k: u64, k0: u64, period_s: f64) -> (u64, f64) {
    let next = k.saturating_add(1);
    (next, next.saturating_sub(k0) as f64 * period_s)
}

/// The pose to plan from: the measured lengths, when every one is finite and inside its
/// stroke (a plan from a bad reading would be wrong for the whole run).
pub fn plannable(kin: &Kinematics, s: [f64; N_CYLINDERS]) -> bool {
    kin.check_strokes(s).is_ok()
}

/// The planner's tick: plan on the first state, then the setpoint of the next tick.
struct PlannerTask {
    section: PlannerSection,
    kin: Kinematics,
    period_s: f64,
    stack_file: std::path::PathBuf,
    out: Publisher<Setpoint>,
    plan: Option<(Trajectory, u64)>,
    warned: bool,
}

impl Task for PlannerTask {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        let k = st.header.tick;
        if self.plan.is_none() && !plannable(&self.kin, st.s) {
            if !self.warned {
                self.warned = true;
                tracing::warn!(
                    tick = k,
                    s = ?st.s,
                    "the measured lengths are not a pose (non-finite or off the strokes): waiting for one to plan from"
                );
            }
            return Ok(());
        }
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
            let (next, t) = next_reference(k, *k0, self.period_s);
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
        warned: false,
    };
    exec.run(states, &mut task)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plant_restarting_its_count_holds_the_plan_start() {
        assert_eq!(next_reference(9, 5, 0.01), (10, 5.0 * 0.01));
        assert_eq!(
            next_reference(2, 100, 0.01),
            (3, 0.0),
            "k < k0 must not underflow"
        );
        assert_eq!(next_reference(u64::MAX, 0, 0.01).0, u64::MAX);
    }

    #[test]
    fn only_a_pose_inside_the_strokes_is_planned_from() {
        let m = MachineConfig::default_machine();
        let kin = Kinematics::new(&m);
        let mid: [f64; 3] = std::array::from_fn(|i| {
            let (lo, hi) = kin.stroke(i);
            0.5 * (lo + hi)
        });
        assert!(plannable(&kin, mid));
        assert!(!plannable(&kin, [f64::NAN, mid[1], mid[2]]));
        assert!(!plannable(&kin, [mid[0], 99.0, mid[2]]));
    }

    #[test]
    fn setpoints_stay_finite_at_any_time() {
        let m = MachineConfig::default_machine();
        let kin = Kinematics::new(&m);
        let start = kin.inverse(excavator::Pose::new(5.5, -0.5, -0.6)).unwrap();
        let traj = Trajectory::plan(&excavator::TaskConfig::default_leveling(), &kin, start)
            .expect("plan");
        for t in [
            -1e9,
            -1.0,
            0.0,
            1e-9,
            33.3,
            traj.duration(),
            1e9,
            f64::MAX,
            f64::NAN,
        ] {
            let sp = setpoint(&traj, 1, t, 0.17);
            let all = sp.s.iter().chain(&sp.v).chain(&sp.a).chain(&sp.v_preview);
            assert!(all.copied().all(f64::is_finite), "t = {t}: {sp:?}");
        }
    }
}
