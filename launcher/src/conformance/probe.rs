//! The conformance kit's probe: stands in for one cylinder's controller, publishes a command
//! (0 %, the safe value) every tick except in a window where it withholds them (the plant must
//! go safe and flag it) and in a window of bad commands (the plant must refuse and flag them),
//! and in lockstep runs may leave the run at a tick (the plant must drop it from its barrier).

use anyhow::{Context, Result};
use shm_types::*;
use xcav_runtime::{
    CommonArgs, Domain, Executor, Publisher, ServiceQos, Task, TaskError, TickInfo,
};
use xcav_stack::Stack;

/// `xcav conformance-probe` (started by `xcav conformance`, not by hand).
#[derive(Debug, Clone, clap::Args)]
pub struct ProbeArgs {
    /// Stack, domain, process name.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The cylinder it commands.
    #[arg(long)]
    pub cylinder: String,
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
}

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
        let command = Command {
            header: at.header(),
            u: 0.0,
            cylinder: self.cylinder,
            setpoint_tick: TICK_NONE,
            ..Command::default()
        };
        let bad = self.bad_from.and_then(|from| bad_at(from, k));
        let u = match bad {
            Some(Bad::NotFinite) => f64::NAN,
            Some(Bad::OutOfRange) => 250.0,
            _ => 0.0,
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
    let c = cylinder_index(&a.cylinder)
        .with_context(|| format!("--cylinder `{}`: expected boom, arm or bucket", a.cylinder))?;
    let stack = Stack::load(&a.common.stack)?;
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
    };
    exec.run(states, &mut task)?;
    Ok(())
}
