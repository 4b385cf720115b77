//! The learner process.

use std::time::Duration;

use anyhow::{Context, Result};
use shm_types::*;
use xcav_runtime::{CommonArgs, Domain, Lifecycle, Runtime, ServiceQos};
use xcav_stack::Stack;

use crate::CylinderLearner;

/// Command line of `xcav learner`.
#[derive(Debug, Clone, clap::Args)]
pub struct LearnerArgs {
    /// Stack, domain, lockstep.
    #[command(flatten)]
    pub common: CommonArgs,
}

fn checkpoint_path(dir: &std::path::Path, cylinder: usize) -> std::path::PathBuf {
    dir.join(format!("{}.weights.json", cylinder_name(cylinder)))
}

fn checkpoint(dir: &std::path::Path, l: &CylinderLearner) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = checkpoint_path(dir, l.cylinder());
    l.rls()
        .export_weights()
        .save(&path)
        .with_context(|| format!("checkpointing {}", path.display()))
}

/// Runs the learner until SIGINT/SIGTERM.
pub fn run(args: LearnerArgs) -> Result<()> {
    let stack = Stack::load(&args.common.stack)?;
    let file = args.common.stack.display().to_string();
    let section = stack.learner.clone();
    let mut learners = Vec::with_capacity(N_CYLINDERS);
    for c in 0..N_CYLINDERS {
        let ctrl = xcav_controller::load_model(&stack, &args.common.stack, c)?;
        let model = ctrl.model().clone();
        learners.push(
            CylinderLearner::new(
                c,
                model,
                section.rls,
                stack.period_s(),
                section.estimator_bandwidth_hz,
                section.min_speed,
                section.enabled,
            )
            .with_context(|| format!("{file}: [learner] for `{}`", cylinder_name(c)))?,
        );
    }

    if let (Some(dir), true) = (&section.checkpoint_dir, section.resume) {
        for l in learners.iter_mut() {
            let path = checkpoint_path(dir, l.cylinder());
            if !path.exists() {
                continue;
            }
            // A checkpoint of another partition (e.g. after retraining) is refused, not fatal.
            match lomonet::WeightsFile::load(&path).and_then(|w| l.restore(&w)) {
                Ok(()) => {
                    tracing::info!(file = %path.display(), updates = l.updates(), "resumed from checkpoint")
                }
                Err(e) => tracing::warn!(file = %path.display(), "checkpoint not used: {e}"),
            }
        }
    }

    let domain = Domain::new(&args.common.domain)?;
    let rt = Runtime::new(&domain, "learner")?;
    let mut life = Lifecycle::new(&rt, args.common.lockstep)?;
    let mut states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 64)?;
    let mut cmd_subs = Vec::with_capacity(N_CYLINDERS);
    let mut weight_pubs = Vec::with_capacity(N_CYLINDERS);
    for c in 0..N_CYLINDERS {
        cmd_subs.push(rt.subscriber::<Command>(&command_service(c), ServiceQos::SINGLE, 64)?);
        weight_pubs.push(rt.publisher::<Weights>(&weights_service(c), ServiceQos::SINGLE)?);
    }
    life.ready()?;

    let mut version = 0u64;
    // Resumed weights differ from the model file's: publish them on the first tick.
    let mut published_updates = [u64::MAX; N_CYLINDERS];
    for (p, l) in published_updates.iter_mut().zip(&learners) {
        if l.updates() == 0 {
            *p = 0;
        }
    }
    // One message buffer, reused: the weights are written in place, not rebuilt per publish.
    let mut msg = Weights::default();
    while !rt.shutdown().requested() {
        let Some(st) = states.recv_timeout(Duration::from_millis(100))? else {
            continue;
        };
        let k = st.header.tick;
        for (c, sub) in cmd_subs.iter_mut().enumerate() {
            while let Some(cmd) = sub.try_recv()? {
                learners[c].record_command(&cmd);
            }
        }
        for (c, l) in learners.iter_mut().enumerate() {
            l.step(k, st.s[c], st.dp_sys);
        }
        if section.enabled && k % section.publish_every_ticks == 0 {
            for (c, l) in learners.iter().enumerate() {
                if l.updates() == published_updates[c] {
                    continue;
                }
                version += 1;
                let w = l.weights();
                let m = l.model();
                msg.header = Header {
                    tick: k,
                    t_origin_ns: st.header.t_origin_ns,
                    ..Header::default()
                };
                msg.version = version;
                msg.fingerprint = m.fingerprint();
                msg.updates = l.updates();
                msg.cylinder = c as u32;
                msg.n_models = m.n_models() as u32;
                msg.n_params = m.n_params() as u32;
                msg.w[..w.len()].copy_from_slice(w);
                weight_pubs[c].publish(msg)?;
                published_updates[c] = l.updates();
            }
        }
        if let Some(dir) = &section.checkpoint_dir {
            if section.enabled && k > 0 && k % section.checkpoint_every_ticks == 0 {
                for l in &learners {
                    checkpoint(dir, l)?;
                }
            }
        }
        life.ack(k, st.header.t_origin_ns)?;
    }
    for l in &learners {
        let counts = l.counts();
        tracing::info!(
            cylinder = cylinder_name(l.cylinder()),
            learned = counts.learned,
            refused = counts.refused,
            updates = l.updates(),
            "learner stopped"
        );
        if let Some(dir) = &section.checkpoint_dir {
            checkpoint(dir, l)?;
        }
    }
    life.done()?;
    Ok(())
}
