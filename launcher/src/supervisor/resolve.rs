//! The stack a launch runs: the file (or the embedded default) with the command line's
//! overrides applied to the typed stack and checked as a file's fields are, and the checks of
//! everything the processes will load.

use std::path::Path;

use anyhow::{Context, Result};
use xcav_stack::{ProcessSpec, Role, Stack};

use super::LaunchOptions;
use crate::embedded::EmbeddedStack;

/// Reads a stack file (or the embedded one) and applies the command-line overrides; returns the
/// stack and the name to use for it in messages.
pub(crate) fn load(
    path: Option<&Path>,
    embedded: EmbeddedStack,
    o: &LaunchOptions,
) -> Result<(Stack, String)> {
    let (mut stack, source) = match path {
        Some(p) => (Stack::load(p)?, p.display().to_string()),
        None => (embedded.load()?, embedded.name()),
    };
    if let Some(d) = o.duration {
        stack.run.duration_s = d;
    }
    if let Some(c) = o.clock {
        stack.run.clock = c.clock();
    }
    if let Some(s) = o.seed {
        stack.run.seed = s;
    }
    if let Some(p) = o.period_ms {
        stack.run.period_ms = p;
    }
    if let Some(r) = &o.record {
        stack.record.path = Some(Stack::output_path(r));
    }
    if let Some(w) = o.wait {
        let wait = w.strategy();
        for p in &mut stack.processes {
            p.wait = wait;
        }
    }
    if o.no_realtime {
        for p in &mut stack.processes {
            p.realtime = Default::default();
        }
    }
    if let Some(addr) = &o.foxglove {
        stack.processes.push(foxglove_process(addr));
    }
    // The overridden values, checked as a file's.
    stack.validate(&source)?;
    Ok((stack, source))
}

/// The live view's bridge (`--foxglove=ADDR`): off the control path, so neither critical nor a
/// lockstep participant.
fn foxglove_process(addr: &str) -> ProcessSpec {
    ProcessSpec {
        name: "foxglove".into(),
        command: ["{xcav}", "foxglove-bridge", "--listen", addr]
            .map(String::from)
            .to_vec(),
        env: Default::default(),
        critical: false,
        role: Role::Participant,
        lockstep: false,
        wait: Default::default(),
        realtime: Default::default(),
    }
}

/// Checks everything the processes will load, before any of them starts (also `xcav check`).
pub(crate) fn preflight(stack: &Stack, file: &Path) -> Result<()> {
    preflight_machine(stack, file)?;
    if stack.controller.is_some() {
        for c in 0..shm_types::N_CYLINDERS {
            xcav_controller::load_model(stack, file, c)?;
        }
    }
    for w in stack.cpu_contention() {
        tracing::warn!("{}: {w}", file.display());
    }
    Ok(())
}

/// Checks the machine description the stack names (and the excitation against it) and, for a
/// simulated plant, the simulator's parameters with it.
pub(crate) fn preflight_machine(stack: &Stack, file: &Path) -> Result<()> {
    let name = file.display().to_string();
    let machine = stack.machine().with_context(|| name.clone())?;
    // The excitation against the machine it drives (its amplitudes within the command limit).
    stack.check_exciter(&machine, &name)?;
    if stack.plant.kind == xcav_stack::PlantKind::Simulator {
        stack.simulated_machine().with_context(|| name.clone())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::{ClockArg, WaitArg};

    /// The overrides land in the typed stack, checked as a file's, with no TOML in between.
    #[test]
    fn overrides_change_the_typed_stack_and_are_checked() {
        let o = LaunchOptions {
            duration: Some(3.0),
            clock: Some(ClockArg::Lockstep),
            seed: Some(9),
            period_ms: Some(20.0),
            record: Some("x/../r.mcap".into()),
            wait: Some(WaitArg::Block),
            no_realtime: true,
            foxglove: Some("0.0.0.0:9000".into()),
            ..Default::default()
        };
        let (s, source) = load(None, EmbeddedStack::Leveling, &o).unwrap();
        assert_eq!(source, EmbeddedStack::Leveling.name());
        assert_eq!(s.run.duration_s, 3.0);
        assert_eq!(s.run.clock, xcav_stack::Clock::Lockstep);
        assert_eq!(s.run.seed, 9);
        assert_eq!(s.run.period_ms, 20.0);
        assert_eq!(s.record.path, Some(Stack::output_path(Path::new("r.mcap"))));
        assert!(s.processes.iter().all(|p| p.wait == Default::default()));
        assert!(s.processes.iter().all(|p| p.realtime.cpus.is_empty()));
        let fox = s.processes.iter().find(|p| p.name == "foxglove").unwrap();
        assert_eq!(fox.command[3], "0.0.0.0:9000");
        assert!(!fox.critical && !fox.lockstep);
        // What the processes are given reads back as the same stack.
        let again = Stack::from_toml(&s.to_toml().unwrap(), "again", Path::new("/")).unwrap();
        assert_eq!(again.to_toml().unwrap(), s.to_toml().unwrap());

        let bad = LaunchOptions {
            period_ms: Some(0.25),
            ..Default::default()
        };
        let e = load(None, EmbeddedStack::Leveling, &bad).unwrap_err();
        assert!(format!("{e:#}").contains("run.period_ms"), "{e:#}");
    }
}
