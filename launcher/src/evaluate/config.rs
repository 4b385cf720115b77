//! The evaluation file (`configs/evaluate.toml`): machines, noise seeds and held-out tasks.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use excavator::{LoadSegment, Mode, PlantParams, SimulatedMachine, TaskConfig};
use serde::Deserialize;

/// `configs/evaluate.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluateConfig {
    /// The base stack of every scenario.
    pub stack: PathBuf,
    /// Sensor-noise seeds.
    pub seeds: Vec<u64>,
    /// Position feedback gain of the feedback scenarios [% per m].
    pub feedback_gain: f64,
    /// The machines, in table order.
    pub machine: Vec<MachineSpec>,
    /// Held-out runs of the frozen adapted weights.
    #[serde(default)]
    pub held_out: Vec<HeldOutSpec>,
    /// Learning runs with bad data, each followed by a clean run that scores what the learner
    /// published.
    #[serde(default)]
    pub bad_data: Vec<BadDataSpec>,
}

/// A machine: its description and the simulator's parameters, one unit's tolerance draw and a
/// mode.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineSpec {
    /// Short name used in tables and file names.
    pub name: String,
    /// One line on what it is.
    pub about: String,
    /// Machine description.
    pub file: PathBuf,
    /// The simulator's parameters of that machine.
    pub simulator: PathBuf,
    /// Seed of the unit's production tolerances.
    pub tolerance_seed: u64,
    /// Hydraulic mode.
    pub mode: Mode,
    /// Kept out of every tuning decision: the targets report it apart, as the confirmation of
    /// what was decided on the others.
    #[serde(default)]
    pub held_out: bool,
}

/// A held-out run: another task, another noise seed, or both.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeldOutSpec {
    /// Short name used in tables.
    pub name: String,
    /// One line on what it is.
    pub about: String,
    /// The task (default: the base stack's).
    #[serde(default)]
    pub task: Option<TaskConfig>,
    /// Added to the run's noise seed.
    #[serde(default)]
    pub seed_offset: u64,
}

/// Bad data the learner must survive: a feed-forward learning run with external loads (and
/// perhaps another task), then the weights it published, frozen, on a clean run of the base task
/// that scores them against the golden and the cleanly adapted weights.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BadDataSpec {
    /// Short name used in tables.
    pub name: String,
    /// One line on what it is.
    pub about: String,
    /// Loads on the machine during the learning run (`[[plant.load]]` segments).
    #[serde(default)]
    pub load: Vec<LoadSegment>,
    /// The learning run's task (default: the base stack's).
    #[serde(default)]
    pub task: Option<TaskConfig>,
    /// Added to the noise seed of the clean scoring run.
    pub score_seed_offset: u64,
}

impl BadDataSpec {
    /// The loads of the clean scoring run: the lasting ones (a payload change stays), from the
    /// start.
    pub fn lasting_loads(&self) -> Vec<LoadSegment> {
        self.load
            .iter()
            .filter(|l| l.is_lasting())
            .map(|l| LoadSegment {
                start_s: 0.0,
                ..l.clone()
            })
            .collect()
    }
}

impl EvaluateConfig {
    /// Reads `path`, or the embedded default; relative paths are resolved against the file's
    /// directory (`configs/` for the embedded one) and every machine file is checked.
    pub fn load(path: Option<&Path>) -> Result<(Self, String)> {
        let (text, name, base) = match path {
            Some(p) => (
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
                p.display().to_string(),
                p.parent().unwrap_or(Path::new(".")).to_path_buf(),
            ),
            None => {
                let (text, base) = crate::embedded::evaluate_file()?;
                (
                    text.to_string(),
                    "embedded configs/evaluate.toml".to_string(),
                    base,
                )
            }
        };
        let mut cfg: EvaluateConfig = toml::from_str(&text).with_context(|| name.clone())?;
        let base = std::path::absolute(&base).unwrap_or(base);
        let abs = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        abs(&mut cfg.stack);
        for m in &mut cfg.machine {
            abs(&mut m.file);
            abs(&mut m.simulator);
        }
        cfg.check(&name)?;
        Ok((cfg, name))
    }

    fn check(&self, name: &str) -> Result<()> {
        if self.seeds.is_empty() {
            bail!("{name}: field `seeds` is empty");
        }
        if self.machine.is_empty() {
            bail!("{name}: no [[machine]]");
        }
        if !(self.feedback_gain.is_finite() && self.feedback_gain > 0.0) {
            bail!("{name}: field `feedback_gain` must be > 0");
        }
        let mut names = std::collections::BTreeSet::new();
        for (i, m) in self.machine.iter().enumerate() {
            if !names.insert(&m.name) || m.name.is_empty() {
                bail!(
                    "{name}: machine[{i}].name `{}` is empty or repeated",
                    m.name
                );
            }
            m.machine()
                .with_context(|| format!("{name}: machine[{i}] (file, simulator)"))?;
        }
        for (i, b) in self.bad_data.iter().enumerate() {
            excavator::load::validate(&b.load)
                .with_context(|| format!("{name}: bad_data[{i}] `{}`", b.name))?;
        }
        // Before any run: a task that would plan for ages (or is invalid) is named here.
        let held_out = self.held_out.iter().map(|h| (&h.name, &h.task));
        let bad_data = self.bad_data.iter().map(|b| (&b.name, &b.task));
        for (table, tasks) in [
            ("held_out", held_out.collect::<Vec<_>>()),
            ("bad_data", bad_data.collect()),
        ] {
            for (i, (run, task)) in tasks.into_iter().enumerate() {
                if let Some(t) = task {
                    t.validate()
                        .with_context(|| format!("{name}: {table}[{i}] `{run}`: task"))?;
                }
            }
        }
        Ok(())
    }

    /// The machines selected by `only` (all when empty); unknown names are an error.
    pub fn machines(&self, only: &[String]) -> Result<Vec<&MachineSpec>> {
        for o in only {
            if !self.machine.iter().any(|m| &m.name == o) {
                bail!(
                    "--machine {o}: no such machine (known: {})",
                    self.machine
                        .iter()
                        .map(|m| m.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
        Ok(self
            .machine
            .iter()
            .filter(|m| only.is_empty() || only.contains(&m.name))
            .collect())
    }
}

impl MachineSpec {
    /// The simulated machine: its description and the simulator's parameters.
    pub fn machine(&self) -> Result<SimulatedMachine> {
        Ok(SimulatedMachine::load(&self.file, &self.simulator)?)
    }

    /// The unit's drawn parameters (dead bands, flows, payload), for the machines table.
    pub fn params(&self) -> Result<PlantParams> {
        let cfg = self.machine()?;
        Ok(PlantParams::new(&cfg, self.mode, self.tolerance_seed, true))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_evaluation_loads_and_names_its_six_machines() {
        let (cfg, _) = EvaluateConfig::load(None).expect("embedded evaluate.toml");
        let names: Vec<_> = cfg.machine.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "golden",
                "similar",
                "similar-normal",
                "xcav12",
                "xcav14",
                "xcav11-aged"
            ]
        );
        // The golden sample is the unit the golden data was collected on.
        let collect = crate::embedded::EmbeddedStack::Collect
            .load()
            .expect("collect stack");
        let golden = &cfg.machine[0];
        let sim = collect.simulator().expect("collect runs the simulator");
        assert_eq!(golden.tolerance_seed, sim.tolerance_seed);
        assert_eq!(golden.mode, sim.mode);
        assert_eq!(golden.file, collect.plant.machine);
        assert_eq!(golden.simulator, sim.parameters);
        assert!(cfg.machines(&["nope".into()]).is_err());
    }

    /// `speed = 1e-9` in a held-out task once hung `xcav evaluate` in planning; it is refused
    /// at load, naming the run and the key.
    #[test]
    fn a_task_that_would_plan_for_ages_is_refused_at_load() {
        let (text, base) = crate::embedded::evaluate_file().expect("embedded");
        let dir = std::env::temp_dir().join(format!("xcav-eval-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let stack = base.join("leveling.toml");
        let mut text = text.replace("speed = 0.2", "speed = 1e-9");
        assert!(
            text.contains("speed = 1e-9"),
            "a held-out task sets a speed"
        );
        // Absolute paths, as the file moves to a temporary directory.
        text = text.replace("\"machines/", &format!("\"{}/machines/", base.display()));
        text = text.replace(
            "\"leveling.toml\"",
            &format!("{:?}", stack.display().to_string()),
        );
        let path = dir.join("evaluate.toml");
        std::fs::write(&path, text).expect("write");
        let e = EvaluateConfig::load(Some(&path)).expect_err("refused");
        let e = format!("{e:#}");
        let _ = std::fs::remove_dir_all(&dir);
        assert!(e.contains("held_out") && e.contains("`speed`"), "{e}");
    }
}
