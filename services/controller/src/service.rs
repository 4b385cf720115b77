//! The controller process.

use anyhow::{Context, Result};
use lomonet::Lmn;
use shm_types::*;
use xcav_cli::CommonArgs;
use xcav_envelope::Envelope;
use xcav_runtime::{
    Domain, Executor, Publisher, ServiceQos, Subscriber, Task, TaskError, TickInfo,
};
use xcav_stack::Stack;

use crate::{CylinderController, InputLimits};

/// Command line of `xcav controller`.
#[derive(Debug, Clone, clap::Args)]
pub struct ControllerArgs {
    /// Stack, domain, lockstep.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The cylinder this process drives.
    #[arg(long, value_enum)]
    pub cylinder: Cylinder,
}

/// A cylinder as named on the command line; clap refuses any other name, listing these.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Cylinder {
    /// The boom cylinder.
    Boom,
    /// The arm (stick) cylinder.
    Arm,
    /// The bucket cylinder.
    Bucket,
}

impl Cylinder {
    /// The cylinder's wire index (`shm_types::CYLINDER_NAMES` order).
    pub fn index(self) -> usize {
        match self {
            Cylinder::Boom => 0,
            Cylinder::Arm => 1,
            Cylinder::Bucket => 2,
        }
    }
}

/// Loads and checks the model of `cylinder` named by the stack.
pub fn load_model(
    stack: &Stack,
    stack_file: &std::path::Path,
    cylinder: usize,
) -> Result<CylinderController> {
    let section = stack.controller.as_ref().with_context(|| {
        format!(
            "{}: the stack has no [controller] section",
            stack_file.display()
        )
    })?;
    let path = section
        .models
        .get(cylinder)
        .context("cylinder index out of range")?;
    let name = cylinder_name(cylinder);
    let machine = stack
        .machine()
        .with_context(|| stack_file.display().to_string())?;
    let limits = InputLimits {
        ranges: excavator::SensorRanges::of(&machine),
        hold_ticks: stack.plant.stale_ticks,
    };
    let model = Lmn::load(path)
        .with_context(|| format!("{}: field `controller.models.{name}`", stack_file.display()))?;
    CylinderController::new(
        cylinder,
        model,
        section.feedback_gain[cylinder],
        stack.period_s(),
        limits,
    )
    .map(|c| {
        c.with_loop(crate::LoopSettings {
            speed_feedback: section.speed_feedback,
            phase_margin_deg: section.phase_margin_deg,
            dp_sys_fall_hz: section.dp_sys_fall_hz,
            dp_sys_rise_ahead: section.dp_sys_rise_ahead,
            time_warp_recovery_per_s: section
                .time_warp
                .then_some(section.time_warp_recovery_per_s),
        })
    })
    .with_context(|| {
        format!(
            "{}: model file {} (controller.models.{name})",
            stack_file.display(),
            path.display()
        )
    })
}

/// The command of one tick as the controller process computes it: the controller's step for
/// `state` and the newest setpoint, then the safety envelope (after taking in the newest
/// operator message, received at `now_ns`), its bits in `envelope`. Allocation free; what the
/// tick benchmark (`benches/tick.rs`) measures.
pub fn guarded_command(
    ctrl: &mut CylinderController,
    envelope: &mut Envelope,
    state: &PlantState,
    setpoint: Option<&Setpoint>,
    operator: Option<&Operator>,
    now_ns: u64,
) -> Command {
    let mut cmd = ctrl.step(state, setpoint);
    if let Some(op) = operator {
        envelope.offer_operator(op, now_ns);
    }
    let (u, flags) = envelope.apply(cmd.cylinder as usize, state.s, cmd.u, now_ns);
    if flags != 0 {
        cmd.u = u;
        cmd.envelope = flags;
    }
    cmd
}

/// The controller's tick: weights and setpoint between ticks, then the command, inside the
/// safety envelope.
struct ControllerTask {
    ctrl: CylinderController,
    envelope: Envelope,
    setpoints: Subscriber<Setpoint>,
    weights: Subscriber<Weights>,
    operator: Subscriber<Operator>,
    out: Publisher<Command>,
    setpoint: Option<Setpoint>,
    warned: bool,
    warned_envelope: bool,
}

impl ControllerTask {
    /// Takes in the weights the learner stamped before tick `k` (checked against the
    /// partition) and the setpoint for tick `k`. Messages for later ticks wait, so a lockstep
    /// run does not depend on which process ran first; taking them in twice is harmless.
    fn take_inputs(&mut self, k: u64) -> Result<(), TaskError> {
        if let Some(w) = self.weights.latest_before(k)? {
            if !self.ctrl.offer_weights(&w) {
                tracing::warn!(
                    version = w.version,
                    "weights refused (fingerprint, size or version mismatch)"
                );
            }
        }
        if let Some(sp) = self.setpoints.latest_before(k.saturating_add(1))? {
            self.setpoint = Some(sp);
        }
        Ok(())
    }
}

impl Task for ControllerTask {
    type Trigger = PlantState;

    fn prepare(&mut self, next_tick: u64) -> Result<(), TaskError> {
        // Before the state arrives, so the tick itself has less to do.
        self.take_inputs(next_tick)
    }

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        self.take_inputs(st.header.tick)?;
        let now = xcav_runtime::clock::now_ns();
        let op = self.operator.latest()?;
        let mut cmd = guarded_command(
            &mut self.ctrl,
            &mut self.envelope,
            st,
            self.setpoint.as_ref(),
            op.as_ref(),
            now,
        );
        if cmd.envelope != 0 && !self.warned_envelope {
            // Once: every command carries its flags, and the stop message the counts.
            self.warned_envelope = true;
            tracing::warn!(
                tick = st.header.tick,
                flags = cmd.envelope,
                "the safety envelope changed a command"
            );
        }
        if cmd.input_faults != 0 && !self.warned {
            // Once: the counts are in every command's flags and in the stop message.
            self.warned = true;
            tracing::warn!(
                tick = st.header.tick,
                flags = cmd.input_faults,
                first = %self.ctrl.first_input_fault().map_or("tick sequence or setpoint".into(), |e| e.to_string()),
                "implausible input; holding the last plausible state or commanding 0"
            );
        }
        cmd.header = at.header();
        self.out.publish(cmd)?;
        Ok(())
    }
}

/// Runs one cylinder controller until SIGINT/SIGTERM.
pub fn run(args: ControllerArgs) -> Result<()> {
    let c = args.cylinder.index();
    let stack = Stack::load(&args.common.stack)?;
    let ctrl = load_model(&stack, &args.common.stack, c)?;
    let settings = stack.task_settings(args.common.process.as_deref(), args.common.lockstep)?;
    let machine = stack
        .machine()
        .with_context(|| args.common.stack.display().to_string())?;
    let envelope = Envelope::new(
        &machine,
        stack.period_s(),
        stack.operator.as_ref().map(|o| o.timeout_s()),
    );

    let domain = Domain::new(&args.common.domain)?;
    let role = format!("ctrl-{}", cylinder_name(c));
    let exec = Executor::new(&domain, &role, settings)?;
    let rt = exec.runtime();
    let states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut task = ControllerTask {
        setpoints: rt.polled_subscriber::<Setpoint>(SETPOINT, ServiceQos::SINGLE, 8)?,
        weights: rt.polled_subscriber::<Weights>(&weights_service(c), ServiceQos::WEIGHTS, 4)?,
        operator: rt.polled_subscriber::<Operator>(OPERATOR, ServiceQos::SHARED, 4)?,
        out: rt
            .publisher::<Command>(&command_service(c), ServiceQos::SINGLE)
            .with_context(|| {
                format!("is another controller for `{}` running?", cylinder_name(c))
            })?,
        ctrl,
        envelope,
        setpoint: None,
        warned: false,
        warned_envelope: false,
    };
    exec.run(states, &mut task)?;
    let f = task.ctrl.input_faults();
    tracing::info!(
        weights_version = task.ctrl.weights_version(),
        rejected = task.ctrl.rejected_weights(),
        implausible_states = f.states,
        zeroed_ticks = f.lost,
        refused_setpoints = f.setpoints,
        ticks_backwards = f.tick_backwards,
        tick_gaps = f.tick_gaps,
        envelope = %task.envelope.summary(),
        "controller stopped"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    #[test]
    fn cylinder_names_and_indices_are_the_wire_names() {
        let names: Vec<String> = Cylinder::value_variants()
            .iter()
            .map(|c| {
                let name = c.to_possible_value().unwrap().get_name().to_string();
                assert_eq!(cylinder_name(c.index()), name);
                name
            })
            .collect();
        assert_eq!(names, CYLINDER_NAMES);
    }
}
