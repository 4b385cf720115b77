//! The learner process.

use anyhow::{Context, Result};
use shm_types::*;
use xcav_cli::CommonArgs;
use xcav_runtime::{
    Domain, Executor, Publisher, ServiceQos, Subscriber, Task, TaskError, TaskReport, TickInfo,
};
use xcav_stack::{LearnerSection, Stack};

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
                ctrl.limits().ranges,
                section.enabled,
                section.rollback_guard,
            )
            .with_context(|| {
                let model = stack
                    .controller
                    .as_ref()
                    .and_then(|s| s.models.get(c))
                    .map_or("?".into(), |p| p.display().to_string());
                format!(
                    "{file}: [learner] for `{}` (model file {model})",
                    cylinder_name(c)
                )
            })?,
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

    let settings = stack.task_settings(args.common.process.as_deref(), args.common.lockstep)?;
    let domain = Domain::new(&args.common.domain)?;
    let exec = Executor::new(&domain, "learner", settings)?;
    let rt = exec.runtime();
    let states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 64)?;
    let mut cmd_subs = Vec::with_capacity(N_CYLINDERS);
    let mut weight_pubs = Vec::with_capacity(N_CYLINDERS);
    for c in 0..N_CYLINDERS {
        cmd_subs.push(rt.polled_subscriber::<Command>(
            &command_service(c),
            ServiceQos::SINGLE,
            64,
        )?);
        weight_pubs.push(rt.publisher::<Weights>(&weights_service(c), ServiceQos::WEIGHTS)?);
    }
    // Resumed weights differ from the model file's: publish them on the first tick.
    let mut published_updates = [u64::MAX; N_CYLINDERS];
    for (p, l) in published_updates.iter_mut().zip(&learners) {
        if l.updates() == 0 {
            *p = 0;
        }
    }
    let mut task = LearnerTask {
        section,
        learners,
        cmd_subs,
        weight_pubs,
        version: 0,
        resumed: published_updates.map(|p| p == u64::MAX),
        published_updates,
        msg: Weights::default(),
    };
    exec.run(states, &mut task)?;
    Ok(())
}

/// The learner's tick: align commands, estimate, update, publish and checkpoint.
struct LearnerTask {
    section: LearnerSection,
    learners: Vec<CylinderLearner>,
    cmd_subs: Vec<Subscriber<Command>>,
    weight_pubs: Vec<Publisher<Weights>>,
    version: u64,
    published_updates: [u64; N_CYLINDERS],
    /// Cylinders whose resumed checkpoint is still to be published.
    resumed: [bool; N_CYLINDERS],
    /// One message buffer, reused: the weights are written in place, not rebuilt per publish.
    msg: Weights,
}

impl Task for LearnerTask {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        let k = st.header.tick;
        for (c, sub) in self.cmd_subs.iter_mut().enumerate() {
            while let Some(cmd) = sub.try_recv()? {
                self.learners[c].record_command(&cmd);
            }
        }
        for (c, l) in self.learners.iter_mut().enumerate() {
            l.step(k, st.s[c], st.dp_sys);
        }
        let section = &self.section;
        if section.enabled {
            for (c, l) in self.learners.iter_mut().enumerate() {
                // Staggered: cylinder c on ticks ≡ c (mod publish_every_ticks), so the guard's
                // scoring of the three never lands on one tick; a resumed calibration goes out
                // on the first tick.
                let every = section.publish_every_ticks;
                let due = self.resumed[c] || k % every == c as u64 % every;
                if !due || l.updates() == self.published_updates[c] {
                    continue;
                }
                self.published_updates[c] = l.updates();
                let (fingerprint, n_models, n_params) = {
                    let m = l.model();
                    (m.fingerprint(), m.n_models(), m.n_params())
                };
                let updates = l.updates();
                // Resumed weights (marked u64::MAX) were judged in the run that made them.
                let resumed = std::mem::replace(&mut self.resumed[c], false);
                let w = if resumed {
                    l.published_weights()
                } else {
                    match l.publishable() {
                        Some(w) => w,
                        None => continue,
                    }
                };
                self.version += 1;
                self.msg.header = at.header();
                self.msg.version = self.version;
                self.msg.fingerprint = fingerprint;
                self.msg.updates = updates;
                self.msg.cylinder = c as u32;
                self.msg.n_models = n_models as u32;
                self.msg.n_params = n_params as u32;
                // In bounds: a model has at most lomonet::MAX_MODELS local models (asserted
                // below to fit the message) and the learner refuses more than
                // MAX_WEIGHT_PARAMS parameters per local model (`CylinderLearner::new`).
                const _: () = assert!(
                    lomonet::MAX_MODELS <= shm_types::MAX_WEIGHT_MODELS,
                    "the weights message must hold every local model lomonet allows"
                );
                self.msg.w[..w.len()].copy_from_slice(w);
                self.weight_pubs[c].publish(self.msg)?;
            }
        }
        if let Some(dir) = &section.checkpoint_dir {
            if section.enabled && k > 0 && k.is_multiple_of(section.checkpoint_every_ticks) {
                for l in &self.learners {
                    checkpoint(dir, l)?;
                }
            }
        }
        Ok(())
    }

    fn stop(&mut self, _: &TaskReport) -> Result<(), TaskError> {
        for l in &self.learners {
            let counts = l.counts();
            tracing::info!(
                cylinder = cylinder_name(l.cylinder()),
                learned = counts.learned,
                refused = counts.refused,
                updates = l.updates(),
                "learner stopped"
            );
            // Only a guard has these: without one, no zeros that read like measurements.
            if let Some(g) = l.guard() {
                let (n, scores) = (g.counts(), g.scores());
                tracing::info!(
                    cylinder = cylinder_name(l.cylinder()),
                    published = n.published,
                    kept = n.kept,
                    fallbacks = n.fallbacks,
                    held_out_rms_candidate = scores.candidate,
                    held_out_rms_golden = scores.golden,
                    "rollback guard"
                );
            }
            if let Some(dir) = &self.section.checkpoint_dir {
                checkpoint(dir, l)?;
            }
        }
        Ok(())
    }
}
