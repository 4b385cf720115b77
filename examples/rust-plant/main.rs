//! A plant for xcav in Rust: made-up hydraulics behind the runtime's plant loop, the
//! "hardware" a new user writes. `PlantRunner` does the whole plant contract (the clock or the
//! lockstep barrier, choosing each tick's commands, staleness and bad commands, the status life
//! cycle, SIGTERM); this file is only the machine: `sample` reads its sensors, `actuate` drives
//! its valves, `safe` closes them.
//!
//! Started by the launcher from `examples/rust-plant/stack.toml` (see README.md).

use anyhow::{Context, Result};
use clap::Parser;
use excavator::Kinematics;
use shm_types::{PlantState, FAULT_END_STOP, MODE_UNKNOWN, N_CYLINDERS, PLANT_STATE, TICK_NONE};
use xcav_cli::CommonArgs;
use xcav_runtime::{Domain, PlantRunner, PlantTask, PlantTick, Publisher, ServiceQos, TaskError};
use xcav_stack::Stack;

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

/// The machine: three valve-driven cylinders (the model; hardware would read and write its
/// I/O here instead).
#[derive(Debug, Clone)]
struct Hydraulics {
    valves: [Valve; N_CYLINDERS],
    s: [f64; N_CYLINDERS],
    v: [f64; N_CYLINDERS],
    strokes: [(f64, f64); N_CYLINDERS],
    at_stop: bool,
    period_s: f64,
}

impl Hydraulics {
    /// At rest at mid-stroke, valves closed.
    fn new(strokes: [(f64, f64); N_CYLINDERS], period_s: f64) -> Self {
        Self {
            valves: [Valve::default(); N_CYLINDERS],
            s: strokes.map(|(lo, hi)| 0.5 * (lo + hi)),
            v: [0.0; N_CYLINDERS],
            strokes,
            at_stop: false,
            period_s,
        }
    }

    /// Sends the period's commands `u` [%] and integrates the period.
    fn step(&mut self, u: &[f64; N_CYLINDERS]) {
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
    }

    /// The safe state for cylinder `c`: its valve closed now, nothing in transit, zero flow.
    /// On real hardware this is where the valve driver is switched off.
    fn close(&mut self, c: usize) {
        self.valves[c] = Valve::default();
        self.v[c] = 0.0;
    }

    /// The safe state for every cylinder.
    fn safe(&mut self) {
        (0..N_CYLINDERS).for_each(|c| self.close(c));
    }

    /// The sensors: lengths, and pressures that follow the motion a little.
    fn measure(&self, state: &mut PlantState) {
        state.s = self.s;
        for c in 0..N_CYLINDERS {
            let load = self.v[c] / MAX_SPEED[c][0];
            state.p_a[c] = P_A_HOLD[c] + 40.0 * load.max(0.0);
            state.p_b[c] = P_B_HOLD[c] + 40.0 * (-load).max(0.0);
        }
        state.p_ls = state
            .p_a
            .iter()
            .chain(&state.p_b)
            .fold(0.0, |a, p| a.max(*p));
        state.dp_sys = DP_SYS;
        state.p_pump = state.p_ls + DP_SYS;
    }
}

/// The hydraulics behind the plant loop.
struct Plant {
    hw: Hydraulics,
    state_pub: Publisher<PlantState>,
}

impl PlantTask for Plant {
    fn sample(&mut self, tick: &PlantTick, faults: u32) -> Result<(), TaskError> {
        // A cylinder whose commands went stale got 0 from the loop (cmd_tick_applied = none):
        // close its valve at once rather than let the commands still in transit play out.
        for (c, applied) in tick.applied.tick.iter().enumerate() {
            if *applied == TICK_NONE {
                self.hw.close(c);
            }
        }
        let mut state = PlantState {
            time_s: tick.tick as f64 * self.hw.period_s,
            mode: MODE_UNKNOWN,
            faults: faults | if self.hw.at_stop { FAULT_END_STOP } else { 0 },
            ..PlantState::default()
        };
        self.hw.measure(&mut state);
        tick.stamp(&mut state);
        self.state_pub.publish(state)?;
        Ok(())
    }

    fn actuate(&mut self, _tick: u64, u: &[f64; N_CYLINDERS]) -> Result<(), TaskError> {
        // The model integrates the whole period now; hardware would write `u` to its drivers.
        self.hw.step(u);
        Ok(())
    }
}

impl Drop for Plant {
    /// Whatever ends the process (the run's end, SIGTERM, an error): zero flow.
    fn drop(&mut self) {
        self.hw.safe();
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
    let machine = stack
        .machine()
        .with_context(|| args.common.stack.display().to_string())?;
    let kin = Kinematics::new(&machine);
    let strokes = [kin.stroke(0), kin.stroke(1), kin.stroke(2)];
    let settings = stack.plant_settings(args.common.process.as_deref(), COMMAND_DEADLINE)?;
    let runner = PlantRunner::new(&Domain::new(&args.common.domain)?, "plant", settings)?;
    let mut plant = Plant {
        // Mid-stroke: a real machine starts wherever it stands.
        hw: Hydraulics::new(strokes, stack.period_s()),
        state_pub: runner
            .runtime()
            .publisher::<PlantState>(PLANT_STATE, ServiceQos::SINGLE)?,
    };
    // Returns at the run's end, or early on SIGTERM / SIGINT (the loop checks every tick).
    let report = runner.run(&mut plant);
    plant.hw.safe();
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

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

    /// The plant's work inside the loop, which must not allocate (the loop itself does not).
    #[test]
    fn the_model_allocates_nothing() {
        let mut hw = machine();
        let mut state = PlantState::default();
        let ((), n) = testkit::count_allocations(|| {
            for k in 0..1000 {
                hw.step(&[60.0, -30.0, (k % 200) as f64 - 100.0]);
                hw.measure(&mut state);
                if k % 300 == 0 {
                    hw.close(k % N_CYLINDERS);
                }
            }
            hw.safe();
        });
        assert_eq!(n, 0);
        assert!(state.s.iter().all(|s| s.is_finite()));
        // The counter counts.
        assert_eq!(testkit::count_allocations(|| vec![0u8; 8]).1, 1);
    }

    fn machine() -> Hydraulics {
        Hydraulics::new([(1.0, 2.0); N_CYLINDERS], 0.01)
    }

    #[test]
    fn commands_arrive_after_the_transport_delay_and_not_within_the_dead_band() {
        let mut hw = machine();
        for _ in 0..DELAY_TICKS {
            hw.step(&[50.0, -50.0, DEAD_BAND[2]]);
            assert_eq!(hw.v, [0.0; N_CYLINDERS], "still in transit");
        }
        hw.step(&[50.0, -50.0, DEAD_BAND[2]]);
        assert!(hw.v[0] > 0.0 && hw.v[1] < 0.0, "{:?}", hw.v);
        assert_eq!(hw.v[2], 0.0, "a command at the dead band moves nothing");
        // The first-order valve approaches its opening; the speed stays within the limit.
        for _ in 0..100 {
            hw.step(&[100.0, -100.0, 0.0]);
        }
        assert!((hw.v[0] - MAX_SPEED[0][0]).abs() < 1e-3 * MAX_SPEED[0][0]);
        assert!((hw.v[1] + MAX_SPEED[1][1]).abs() < 1e-3 * MAX_SPEED[1][1]);
    }

    #[test]
    fn closing_stops_the_flow_at_once_with_commands_in_transit() {
        let mut hw = machine();
        for _ in 0..20 {
            hw.step(&[80.0; N_CYLINDERS]);
        }
        assert!(hw.v.iter().all(|v| *v > 0.0));
        hw.safe();
        let s = hw.s;
        // The loop sends 0 from now on; nothing sent earlier may still move a cylinder.
        hw.step(&[0.0; N_CYLINDERS]);
        assert_eq!((hw.s, hw.v), (s, [0.0; N_CYLINDERS]));
    }

    #[test]
    fn the_cylinders_stop_at_their_stroke_ends() {
        let mut hw = machine();
        for _ in 0..2000 {
            hw.step(&[100.0, -100.0, 0.0]);
        }
        assert_eq!([hw.s[0], hw.s[1]], [2.0, 1.0]);
        assert!(hw.at_stop && hw.v == [0.0; N_CYLINDERS]);
    }
}
