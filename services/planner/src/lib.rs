//! `xcav planner`: the stack's TCP task → cylinder setpoints.
//!
//! On the first plant state the planner plans the task from the measured pose (approach, then
//! strokes). On every state of tick k it publishes the setpoint for tick k+1, so it is never on
//! the critical path; each setpoint also carries v_R and a_R `preview_s` ahead, for the
//! feed-forward to lead the plant's dead time.

#![warn(missing_docs)]

use anyhow::{Context, Result};
use excavator::{Kinematics, Phase, Reference, Trajectory};
use shm_types::*;
use xcav_cli::CommonArgs;
use xcav_envelope::{Violation, WorkspaceCheck};
use xcav_runtime::{Domain, Executor, Publisher, ServiceQos, Task, TaskError, TickInfo};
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

/// Where a plan leaves the machine's workspace.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the plan leaves the workspace at t = {t:.2} s ({phase:?}): {violation}")]
pub struct PlanOutside {
    /// Plan time [s].
    pub t: f64,
    /// The plan's phase there (the approach from the measured pose, or the task).
    pub phase: Phase,
    /// What it violates.
    pub violation: Violation,
}

/// Checks every `period_s` of the plan, approach and task, against the workspace (strokes with
/// their margin, ground, cab, reach): a plan that leaves it is refused before it starts.
pub fn check_plan(
    traj: &Trajectory,
    ws: &WorkspaceCheck,
    period_s: f64,
) -> Result<(), PlanOutside> {
    let n = (traj.duration() / period_s).ceil() as u64;
    for k in 0..=n {
        let t = (k as f64 * period_s).min(traj.duration());
        let r = traj.sample(t);
        ws.check_pose(r.s).map_err(|violation| PlanOutside {
            t,
            phase: r.phase,
            violation,
        })?;
    }
    Ok(())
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
    workspace: WorkspaceCheck,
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
            let traj = Trajectory::plan(&self.section.task, &self.kin, st.s).map_err(|e| {
                anyhow::anyhow!(
                    "{}: planning [planner.task]: {e}",
                    self.stack_file.display()
                )
            })?;
            // The violation in the message itself: a task's error shows only its outermost text.
            check_plan(&traj, &self.workspace, self.period_s).map_err(|e| {
                anyhow::anyhow!(
                    "{}: [planner.task] from the measured pose {:?} m (plant.machine's \
                     [workspace]): {e}",
                    self.stack_file.display(),
                    st.s
                )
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
    let machine = stack
        .machine()
        .with_context(|| args.common.stack.display().to_string())?;
    let settings = stack.task_settings(args.common.process.as_deref(), args.common.lockstep)?;

    let domain = Domain::new(&args.common.domain)?;
    let exec = Executor::new(&domain, "planner", settings)?;
    let rt = exec.runtime();
    let states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut task = PlannerTask {
        kin: Kinematics::new(&machine),
        workspace: WorkspaceCheck::new(&machine),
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
        let m = excavator::MachineDescription::default_machine();
        let kin = Kinematics::new(&m);
        let mid: [f64; 3] = std::array::from_fn(|i| {
            let (lo, hi) = kin.stroke(i);
            0.5 * (lo + hi)
        });
        assert!(plannable(&kin, mid));
        assert!(!plannable(&kin, [f64::NAN, mid[1], mid[2]]));
        assert!(!plannable(&kin, [mid[0], 99.0, mid[2]]));
    }

    /// The default leveling task with the workspace of a machine on the ground.
    fn tight() -> excavator::MachineDescription {
        let mut m = excavator::MachineDescription::default_machine();
        m.workspace.ground_z_m = -1.9;
        m.workspace.cab_x_m = [-3.0, 1.0];
        m.workspace.cab_z_m = [-1.2, 2.5];
        m
    }

    fn plan(
        m: &excavator::MachineDescription,
        task: &excavator::TaskConfig,
        from: excavator::Pose,
    ) -> Trajectory {
        let kin = Kinematics::new(m);
        Trajectory::plan(task, &kin, kin.inverse(from).unwrap()).expect("plans")
    }

    #[test]
    fn a_plan_inside_the_workspace_passes() {
        let m = tight();
        let traj = plan(
            &m,
            &excavator::TaskConfig::default_leveling(),
            excavator::Pose::new(5.5, -0.5, -0.6),
        );
        assert_eq!(check_plan(&traj, &WorkspaceCheck::new(&m), 0.01), Ok(()));
    }

    #[test]
    fn a_setpoint_below_the_ground_plane_is_refused() {
        let m = tight();
        let mut task = excavator::TaskConfig::default_leveling();
        // Level 10 cm below the ground plane.
        let excavator::TaskConfig::Leveling { ref mut z, .. } = task else {
            panic!("the default task levels")
        };
        *z = -2.0;
        let traj = plan(&m, &task, excavator::Pose::new(5.5, -0.5, -0.6));
        let e = check_plan(&traj, &WorkspaceCheck::new(&m), 0.01).unwrap_err();
        assert!(matches!(e.violation, Violation::Ground { .. }), "{e}");
        assert!(e.to_string().contains("workspace.ground_z_m"), "{e}");
        // The approach from a pose below the ground is refused too, at its first instant.
        let traj = plan(
            &m,
            &excavator::TaskConfig::default_leveling(),
            excavator::Pose::new(5.5, -2.3, -0.6),
        );
        let e = check_plan(&traj, &WorkspaceCheck::new(&m), 0.01).unwrap_err();
        assert_eq!((e.t, e.phase), (0.0, Phase::Approach), "{e}");
    }

    #[test]
    fn a_plan_through_the_cab_is_refused() {
        let mut m = tight();
        let kin = Kinematics::new(&m);
        // Start folded in (boom high, arm in): the approach to the task sweeps the bucket out.
        // A cab box around the TCP's path a third into the approach (not at its start) is
        // crossed by it.
        let end = |i: usize, f: f64| {
            let (lo, hi) = kin.stroke(i);
            lo + f * (hi - lo)
        };
        let from = [end(0, 0.8), end(1, 0.9), end(2, 0.5)];
        let traj = Trajectory::plan(&excavator::TaskConfig::default_leveling(), &kin, from)
            .expect("plans");
        assert_eq!(check_plan(&traj, &WorkspaceCheck::new(&m), 0.01), Ok(()));
        let approach_end = traj.tracking_windows().next().expect("a stroke").0;
        let start = traj.sample(0.0).tcp;
        let later = traj.sample(approach_end / 3.0).tcp;
        assert!(
            (later.x - start.x).hypot(later.z - start.z) > 0.3,
            "the approach moves"
        );
        m.workspace.cab_x_m = [later.x - 0.05, later.x + 0.05];
        m.workspace.cab_z_m = [later.z - 0.05, later.z + 0.05];
        let e = check_plan(&traj, &WorkspaceCheck::new(&m), 0.01).unwrap_err();
        assert!(
            matches!(e.violation, Violation::Cab { point: "TCP", .. }),
            "{e}"
        );
        assert_eq!(e.phase, Phase::Approach);
        assert!(e.t > 0.0 && e.t < approach_end, "{e}");
    }

    #[test]
    fn setpoints_stay_finite_at_any_time() {
        let m = excavator::MachineDescription::default_machine();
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
