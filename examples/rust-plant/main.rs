//! A plant for xcav in Rust: made-up hydraulics behind the runtime's plant loop, the
//! "hardware" a new user writes. `PlantRunner` does the whole plant contract (the clock or the
//! lockstep barrier, choosing each tick's commands, staleness and bad commands, the status life
//! cycle, SIGTERM); this file is only the machine: `sample` reads its sensors, `actuate` drives
//! its valves, `safe` closes them.
//!
//! Started by the launcher from `examples/rust-plant/stack.toml` (see README.md).

use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use excavator::{Kinematics, MachineConfig};
use shm_types::{PlantState, FAULT_END_STOP, MODE_UNKNOWN, N_CYLINDERS, PLANT_STATE, TICK_NONE};
use xcav_runtime::{
    CommonArgs, Domain, PlantRunner, PlantSettings, PlantTask, PlantTick, Publisher, ServiceQos,
    TaskError,
};
use xcav_stack::{Clock, Stack};

/// Ticks from a command to its valve (ECU, CAN bus, pilot stage): a transport delay.
const DELAY_TICKS: usize = 4;
/// Valve dead band per cylinder (boom, arm, bucket) [% of full command].
const DEAD_BAND: [f64; N_CYLINDERS] = [9.0, 7.0, 11.0];
/// Time constant of each valve's opening (a first-order lag) [s].
const VALVE_TAU_S: f64 = 0.06;
/// Cylinder speed at full opening, extending and retracting [m/s]: the speed limits.
const MAX_SPEED: [[f64; 2]; N_CYLINDERS] = [[0.12, 0.09], [0.16, 0.16], [0.13, 0.13]];
/// Piston- and rod-side pressures holding the load [bar], and the pump's margin over it.
const P_A_HOLD: [f64; N_CYLINDERS] = [120.0, 90.0, 60.0];
const P_B_HOLD: [f64; N_CYLINDERS] = [40.0, 35.0, 30.0];
const DP_SYS: f64 = 25.0;
/// Realtime: the fraction of the period after which the loop applies the commands it has.
const COMMAND_DEADLINE: f64 = 0.9;

/// One proportional valve: the commands in transit, and its opening (−1 … 1).
#[derive(Debug, Clone, Copy, Default)]
struct Valve {
    in_transit: [f64; DELAY_TICKS],
    next: usize,
    opening: f64,
}

impl Valve {
    /// Sends command `u` [%]; returns the one sent `DELAY_TICKS` ago, which reaches the valve now.
    fn send(&mut self, u: f64) -> f64 {
        let arrived = std::mem::replace(&mut self.in_transit[self.next], u);
        self.next = (self.next + 1) % DELAY_TICKS;
        arrived
    }
}

/// The machine: three valve-driven cylinders.
struct Hydraulics {
    valves: [Valve; N_CYLINDERS],
    s: [f64; N_CYLINDERS],
    v: [f64; N_CYLINDERS],
    strokes: [(f64, f64); N_CYLINDERS],
    at_stop: bool,
    period_s: f64,
    state_pub: Publisher<PlantState>,
}

impl Hydraulics {
    /// The safe state: every valve closed now, nothing in transit, zero flow. On real hardware
    /// this is where the valve drivers are switched off.
    fn safe(&mut self) {
        self.valves = [Valve::default(); N_CYLINDERS];
        self.v = [0.0; N_CYLINDERS];
    }
}

impl PlantTask for Hydraulics {
    fn sample(&mut self, tick: &PlantTick, faults: u32) -> Result<(), TaskError> {
        // A cylinder whose commands went stale got 0 from the loop (cmd_tick_applied = none):
        // close its valve at once rather than let the commands still in transit play out.
        for (valve, applied) in self.valves.iter_mut().zip(tick.applied.tick) {
            if applied == TICK_NONE {
                *valve = Valve::default();
            }
        }
        let mut state = PlantState {
            s: self.s,
            time_s: tick.tick as f64 * self.period_s,
            mode: MODE_UNKNOWN,
            faults: faults | if self.at_stop { FAULT_END_STOP } else { 0 },
            ..PlantState::default()
        };
        for c in 0..N_CYLINDERS {
            let load = self.v[c] / MAX_SPEED[c][0];
            state.p_a[c] = P_A_HOLD[c] + 40.0 * load.max(0.0);
            state.p_b[c] = P_B_HOLD[c] + 40.0 * (-load).max(0.0);
        }
        state.p_ls = state.p_a.iter().chain(&state.p_b).fold(0.0, |a, p| a.max(*p));
        state.dp_sys = DP_SYS;
        state.p_pump = state.p_ls + DP_SYS;
        tick.stamp(&mut state);
        self.state_pub.publish(state)?;
        Ok(())
    }

    fn actuate(&mut self, _tick: u64, u: &[f64; N_CYLINDERS]) -> Result<(), TaskError> {
        // The model integrates the whole period now; hardware would write `u` to its drivers.
        let lag = 1.0 - (-self.period_s / VALVE_TAU_S).exp();
        self.at_stop = false;
        for c in 0..N_CYLINDERS {
            let valve = &mut self.valves[c];
            let u = valve.send(u[c]);
            let beyond = (u.abs() - DEAD_BAND[c]).max(0.0) / (100.0 - DEAD_BAND[c]);
            valve.opening += (beyond.copysign(u) - valve.opening) * lag;
            let limit = MAX_SPEED[c][usize::from(valve.opening < 0.0)];
            self.v[c] = valve.opening.clamp(-1.0, 1.0) * limit;
            let (lo, hi) = self.strokes[c];
            let s = self.s[c] + self.v[c] * self.period_s;
            if s <= lo || s >= hi {
                self.at_stop = true;
                self.v[c] = 0.0;
            }
            self.s[c] = s.clamp(lo, hi);
        }
        Ok(())
    }
}

impl Drop for Hydraulics {
    /// Whatever ends the process (the run's end, SIGTERM, an error): zero flow.
    fn drop(&mut self) {
        self.safe();
    }
}

/// `xcav-example-plant`: the stack, domain and process name come from the launcher.
#[derive(Parser)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let stack = Stack::load(&args.common.stack)?;
    let machine = MachineConfig::load(&stack.plant.machine)
        .with_context(|| format!("machine file {}", stack.plant.machine.display()))?;
    let kin = Kinematics::new(&machine);
    let strokes = [kin.stroke(0), kin.stroke(1), kin.stroke(2)];
    let lockstep = stack.run.clock == Clock::Lockstep;
    let settings = PlantSettings {
        task: stack.task_settings(args.common.process.as_deref(), lockstep)?,
        ticks: stack.ticks(),
        stale_ticks: stack.plant.stale_ticks,
        command_deadline: COMMAND_DEADLINE,
        barrier_timeout: Duration::from_secs_f64(stack.run.barrier_timeout_s),
    };
    let runner = PlantRunner::new(&Domain::new(&args.common.domain)?, "plant", settings)?;
    let mut plant = Hydraulics {
        valves: [Valve::default(); N_CYLINDERS],
        // The stack's initial lengths, else mid-stroke.
        s: stack
            .plant
            .initial
            .unwrap_or(strokes.map(|(lo, hi)| 0.5 * (lo + hi))),
        v: [0.0; N_CYLINDERS],
        strokes,
        at_stop: false,
        period_s: stack.period_s(),
        state_pub: runner
            .runtime()
            .publisher::<PlantState>(PLANT_STATE, ServiceQos::SINGLE)?,
    };
    // Returns at the run's end, or early on SIGTERM / SIGINT (the loop checks every tick).
    let report = runner.run(&mut plant);
    plant.safe();
    let report = report?;
    eprintln!(
        "xcav-example-plant: {} ticks{}; valves closed",
        report.ticks,
        if report.interrupted {
            ", stopped by signal"
        } else {
            ""
        }
    );
    Ok(())
}
