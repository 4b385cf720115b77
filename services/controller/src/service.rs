//! The controller process.

use std::time::Duration;

use anyhow::{Context, Result};
use lomonet::Lmn;
use shm_types::*;
use xcav_runtime::{CommonArgs, Domain, Lifecycle, Runtime, ServiceQos};
use xcav_stack::Stack;

use crate::CylinderController;

/// Command line of `xcav controller`.
#[derive(Debug, Clone, clap::Args)]
pub struct ControllerArgs {
    /// Stack, domain, lockstep.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The cylinder this process drives: boom, arm or bucket.
    #[arg(long)]
    pub cylinder: String,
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
    let model = Lmn::load(path)
        .with_context(|| format!("{}: field `controller.models.{name}`", stack_file.display()))?;
    CylinderController::new(cylinder, model, section.feedback_gain[cylinder]).with_context(|| {
        format!(
            "{}: model file {} (controller.models.{name})",
            stack_file.display(),
            path.display()
        )
    })
}

/// Runs one cylinder controller until SIGINT/SIGTERM.
pub fn run(args: ControllerArgs) -> Result<()> {
    let c = cylinder_index(&args.cylinder).with_context(|| {
        format!(
            "--cylinder `{}`: expected boom, arm or bucket",
            args.cylinder
        )
    })?;
    let stack = Stack::load(&args.common.stack)?;
    let mut ctrl = load_model(&stack, &args.common.stack, c)?;

    let domain = Domain::new(&args.common.domain)?;
    let role = format!("ctrl-{}", cylinder_name(c));
    let rt = Runtime::new(&domain, &role)?;
    let mut life = Lifecycle::new(&rt, args.common.lockstep)?;
    let mut states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut setpoints = rt.subscriber::<Setpoint>(SETPOINT, ServiceQos::SINGLE, 8)?;
    let mut weights = rt.subscriber::<Weights>(&weights_service(c), ServiceQos::SINGLE, 4)?;
    let mut out = rt
        .publisher::<Command>(&command_service(c), ServiceQos::SINGLE)
        .with_context(|| format!("is another controller for `{}` running?", cylinder_name(c)))?;
    life.ready()?;

    let mut setpoint: Option<Setpoint> = None;
    while !rt.shutdown().requested() {
        let Some(st) = states.recv_timeout(Duration::from_millis(100))? else {
            continue;
        };
        let k = st.header.tick;
        // Between ticks: weights the learner stamped before this tick (checked against the
        // partition), and the setpoint for this tick. Messages for later ticks wait, so a
        // lockstep run does not depend on which process ran first.
        if let Some(w) = weights.latest_before(k)? {
            if !ctrl.offer_weights(&w) {
                tracing::warn!(
                    version = w.version,
                    "weights refused (fingerprint, size or version mismatch)"
                );
            }
        }
        if let Some(sp) = setpoints.latest_before(k + 1)? {
            setpoint = Some(sp);
        }
        out.publish(ctrl.step(&st, setpoint.as_ref()))?;
        life.ack(st.header.tick, st.header.t_origin_ns)?;
    }
    tracing::info!(
        weights_version = ctrl.weights_version(),
        rejected = ctrl.rejected_weights(),
        "controller stopped"
    );
    life.done()?;
    Ok(())
}
