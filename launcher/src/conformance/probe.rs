//! The conformance kit's probe: stands in for one cylinder's controller, publishes a command
//! (0 %, the safe value) every tick except in a window where it drives the cylinder
//! (±[`DRIVE_PERCENT`] toward mid-stroke), then one where it withholds them (the plant must go
//! safe, flag it and stop the cylinder) and in a window of bad commands (the plant must refuse and flag them),
//! and in lockstep runs may leave the run at a tick (the plant must drop it from its barrier).
//!
//! With `--no-motion` it sends only commands a machine on its tracks can take: 0 and
//! ±[`NO_MOTION_MAX_PERCENT`], every tick, and of the bad commands only those for a future tick
//! (valid values for a wrong tick).

use anyhow::{bail, Result};
use shm_types::*;
use xcav_cli::CommonArgs;
use xcav_runtime::{Domain, Executor, Publisher, ServiceQos, Task, TaskError, TickInfo};
use xcav_stack::Stack;

/// `xcav conformance-probe` (started by `xcav conformance`, not by hand).
#[derive(Debug, Clone, clap::Args)]
pub struct ProbeArgs {
    /// Stack, domain, process name.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The cylinder it commands.
    #[arg(long, value_enum)]
    pub cylinder: xcav_controller::Cylinder,
    /// First tick without a command.
    #[arg(long)]
    pub withhold_from: u64,
    /// How many ticks it withholds.
    #[arg(long)]
    pub withhold_ticks: u64,
    /// Tick at which it leaves the run without a word (lockstep: the barrier must drop it).
    #[arg(long)]
    pub exit_at: Option<u64>,
    /// First tick of the bad commands: `BAD_TICKS` ticks each of u = NaN, of u = 250 % and of
    /// a command for a tick 50 ticks ahead after the real one.
    #[arg(long)]
    pub bad_from: Option<u64>,
    /// First tick of the drive: ±`DRIVE_PERCENT` toward mid-stroke, so that the cylinder moves
    /// when the commands are withheld (the plant must stop it).
    #[arg(long)]
    pub drive_from: Option<u64>,
    /// How many ticks it drives.
    #[arg(long, default_value_t = 0)]
    pub drive_ticks: u64,
    /// Only 0 and ±`NO_MOTION_MAX_PERCENT` commands, never NaN or out of range (the no-motion
    /// profile; `--withhold-ticks` must then be 0 and `--exit-at` absent).
    #[arg(long)]
    pub no_motion: bool,
}

/// The largest |command| the no-motion profile sends [%]. Below every dead band: the valves
/// of the shipped machines open beyond 6 % at the earliest (xcav14's retracting dead band in
/// power mode, 8 %, less its ±2 % tolerance; a unit test checks every machine file), and a
/// real machine's valve dead band is wider than that, so nothing moves; yet it is not 0, so
/// the plant is seen to take commands of both signs.
pub const NO_MOTION_MAX_PERCENT: f64 = 2.0;

/// Ticks of each step of the no-motion probe's command: 0, +max, 0, −max, …
const NO_MOTION_STEP_TICKS: u64 = 25;

/// The no-motion probe's command at tick `k`.
pub fn no_motion_u(k: u64) -> f64 {
    match (k / NO_MOTION_STEP_TICKS) % 4 {
        1 => NO_MOTION_MAX_PERCENT,
        3 => -NO_MOTION_MAX_PERCENT,
        _ => 0.0,
    }
}

/// The probe's command in its drive window [%]: beyond every dead band, toward mid-stroke.
pub const DRIVE_PERCENT: f64 = 60.0;
/// The longest drive before the withheld window [s]: the simulator's bucket starts to move
/// only after its 0.17 s dead time.
pub const DRIVE_S: f64 = 0.6;

/// Ticks of each kind of bad command.
pub const BAD_TICKS: u64 = 4;
/// How far ahead the probe's commands from the future are.
pub const FUTURE_TICKS: u64 = 50;

/// What the probe sends at a tick of its bad window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bad {
    /// u = NaN.
    NotFinite,
    /// u = 250 %.
    OutOfRange,
    /// The real command, then one for tick k + `FUTURE_TICKS`.
    FromTheFuture,
}

/// The bad command the probe sends at tick `k` when its bad window starts at `from`.
pub fn bad_at(from: u64, k: u64) -> Option<Bad> {
    match k.checked_sub(from)? / BAD_TICKS {
        0 => Some(Bad::NotFinite),
        1 => Some(Bad::OutOfRange),
        2 => Some(Bad::FromTheFuture),
        _ => None,
    }
}

struct Probe {
    cylinder: u32,
    out: Publisher<Command>,
    withhold: std::ops::Range<u64>,
    exit_at: Option<u64>,
    bad_from: Option<u64>,
    no_motion: bool,
    drive: std::ops::Range<u64>,
    /// Mid-stroke of the cylinder [m], and the drive's direction once chosen.
    mid: f64,
    drive_sign: Option<f64>,
}

impl Task for Probe {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        let k = st.header.tick;
        if self.exit_at.is_some_and(|x| k >= x) {
            // A participant that dies: no ack, no status, no goodbye.
            std::process::exit(0);
        }
        if self.withhold.contains(&k) {
            return Ok(());
        }
        let safe = if self.no_motion {
            no_motion_u(k)
        } else if self.drive.contains(&k) {
            let s = st.s[self.cylinder as usize];
            let mid = self.mid;
            *self
                .drive_sign
                .get_or_insert(if s < mid { 1.0 } else { -1.0 })
                * DRIVE_PERCENT
        } else {
            0.0
        };
        let command = Command {
            header: at.header(),
            u: safe,
            cylinder: self.cylinder,
            setpoint_tick: TICK_NONE,
            ..Command::default()
        };
        let bad = self.bad_from.and_then(|from| bad_at(from, k));
        let u = match bad {
            _ if self.no_motion => safe,
            Some(Bad::NotFinite) => f64::NAN,
            Some(Bad::OutOfRange) => 250.0,
            _ => safe,
        };
        self.out.publish(Command { u, ..command })?;
        if bad == Some(Bad::FromTheFuture) {
            let mut future = command;
            future.header.tick = k + FUTURE_TICKS;
            self.out.publish(future)?;
        }
        Ok(())
    }
}

/// Runs the probe until the stack ends.
pub fn run(a: ProbeArgs) -> Result<()> {
    let c = a.cylinder.index();
    if a.no_motion && (a.withhold_ticks > 0 || a.exit_at.is_some() || a.drive_ticks > 0) {
        bail!(
            "--no-motion: the probe withholds no commands and drives nothing (--withhold-ticks \
             0, --drive-ticks 0, no --exit-at)"
        );
    }
    let stack = Stack::load(&a.common.stack)?;
    let (lo, hi) = excavator::Kinematics::new(&stack.machine()?).stroke(c);
    let settings = stack.task_settings(a.common.process.as_deref(), a.common.lockstep)?;
    let domain = Domain::new(&a.common.domain)?;
    let exec = Executor::new(&domain, &format!("probe-{}", cylinder_name(c)), settings)?;
    let rt = exec.runtime();
    let states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut task = Probe {
        cylinder: c as u32,
        out: rt.publisher::<Command>(&command_service(c), ServiceQos::SINGLE)?,
        withhold: a.withhold_from..a.withhold_from.saturating_add(a.withhold_ticks),
        exit_at: a.exit_at,
        bad_from: a.bad_from,
        no_motion: a.no_motion,
        drive: a
            .drive_from
            .map_or(0..0, |d| d..d.saturating_add(a.drive_ticks)),
        mid: 0.5 * (lo + hi),
        drive_sign: None,
    };
    exec.run(states, &mut task)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_no_motion_commands_are_tiny_of_both_signs() {
        let u: Vec<f64> = (0..200).map(no_motion_u).collect();
        assert!(u.iter().all(|u| u.abs() <= NO_MOTION_MAX_PERCENT));
        assert!(u.contains(&NO_MOTION_MAX_PERCENT) && u.contains(&-NO_MOTION_MAX_PERCENT));
        assert!(u.contains(&0.0));
    }

    /// The claim of [`NO_MOTION_MAX_PERCENT`]'s doc comment, on every shipped machine file.
    #[test]
    fn no_motion_commands_are_below_every_shipped_dead_band() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/machines");
        let mut smallest = f64::INFINITY;
        let mut files = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            // The simulator's parameters hold the dead bands.
            if !path.to_string_lossy().ends_with(".sim.toml") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            let m = excavator::SimulatorParams::from_toml_str(&text, "").unwrap();
            files += 1;
            for mode in [&m.modes.normal, &m.modes.power] {
                let db = mode
                    .deadband
                    .min(mode.deadband_retract.unwrap_or(mode.deadband));
                smallest = smallest.min(db - m.randomisation.deadband_abs);
            }
        }
        assert!(files >= 3, "{files} machine files in {}", dir.display());
        // Dead bands are fractions of full deflection, commands percent.
        assert!(
            (smallest * 100.0 - 6.0).abs() < 1e-9,
            "the doc comment says 6 %, the files {:.1} %",
            smallest * 100.0
        );
        assert!(NO_MOTION_MAX_PERCENT < smallest * 100.0);
    }
}
