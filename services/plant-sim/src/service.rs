//! The plant process: the model behind the runtime's plant loop.

use anyhow::{bail, Context, Result};
use excavator::{Kinematics, LoadSegment, Mode, Plant};
use shm_types::*;
use xcav_cli::CommonArgs;
use xcav_runtime::{Domain, PlantRunner, PlantTask, PlantTick, Publisher, ServiceQos, TaskError};
use xcav_stack::{SensorFault, Stack};

/// Command line of `xcav plant-sim`.
#[derive(Debug, Clone, clap::Args)]
pub struct PlantArgs {
    /// Stack, domain, process name.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Fraction of the period after which missing commands are given up for the tick.
const COMMAND_DEADLINE: f64 = 0.9;

/// The simulated machine: sense = sample the sensor model, act = integrate one period.
struct SimPlant {
    plant: Plant,
    mode: u32,
    period_s: f64,
    loads: Vec<LoadSegment>,
    sensor_faults: Vec<SensorFault>,
    state_pub: Publisher<PlantState>,
    truth_pub: Publisher<PlantTruth>,
}

impl PlantTask for SimPlant {
    fn sample(&mut self, tick: &PlantTick, faults: u32) -> Result<(), TaskError> {
        let mut state = PlantState {
            mode: self.mode,
            faults,
            ..measured_state(&mut self.plant)
        };
        tick.stamp(&mut state);
        for f in self.sensor_faults.iter().filter(|f| f.active(tick.tick)) {
            inject(&mut state, f);
        }
        self.state_pub.publish(state)?;
        let truth = self.plant.truth();
        self.truth_pub.publish(PlantTruth {
            header: state.header,
            s: truth.s,
            v: truth.v,
            a: truth.a,
            tcp: [truth.tcp.x, truth.tcp.z, truth.tcp.phi],
            dp_sys: truth.dp_sys,
            pump_flow_lpm: truth.pump_flow / excavator::hydraulics::LPM,
            saturated: u32::from(truth.saturated),
            reserved: 0,
        })?;
        Ok(())
    }

    fn actuate(&mut self, _tick: u64, u: &[f64; N_CYLINDERS]) -> Result<(), TaskError> {
        self.plant.apply(*u);
        self.plant
            .set_load(excavator::load::load_at(&self.loads, self.plant.time()));
        self.plant.advance(self.period_s);
        Ok(())
    }
}

/// The stack's simulated plant (`[plant.simulator]`: machine, mode, tolerance draw; the run's
/// noise seed) at its initial pose: `[plant] initial`, or mid-stroke.
pub fn simulated_plant(stack: &Stack) -> Result<Plant> {
    let machine = stack.simulated_machine()?;
    let sim = stack.simulator()?;
    let mut plant = Plant::with_seeds(&machine, sim.mode, sim.tolerance_seed, stack.run.seed, true)
        .context("building the plant model")?;
    let kin = Kinematics::new(&machine.description);
    plant.set_initial_lengths(stack.plant.initial.unwrap_or_else(|| kin.mid_strokes()));
    Ok(plant)
}

/// The plant's sensor readings now as a `PlantState` (header, mode and faults left default).
pub fn measured_state(plant: &mut Plant) -> PlantState {
    let m = plant.measure();
    PlantState {
        s: m.s,
        p_a: m.p_a,
        p_b: m.p_b,
        p_pump: m.p_pump,
        p_ls: m.p_ls,
        dp_sys: m.dp_sys,
        time_s: plant.time(),
        ..PlantState::default()
    }
}

/// Overwrites the faulty reading (field names checked when the stack was loaded).
fn inject(state: &mut PlantState, f: &SensorFault) {
    let slot = match f.field.as_bytes() {
        [b's', b'[', i, b']'] => state.s.get_mut(i.wrapping_sub(b'0') as usize),
        [b'p', b'_', b'a', b'[', i, b']'] => state.p_a.get_mut(i.wrapping_sub(b'0') as usize),
        [b'p', b'_', b'b', b'[', i, b']'] => state.p_b.get_mut(i.wrapping_sub(b'0') as usize),
        b"p_pump" => Some(&mut state.p_pump),
        b"p_ls" => Some(&mut state.p_ls),
        b"dp_sys" => Some(&mut state.dp_sys),
        _ => None,
    };
    if let Some(v) = slot {
        *v = f.value;
    }
}

/// Runs the simulated plant for the stack's duration (or until SIGINT/SIGTERM).
pub fn run(args: PlantArgs) -> Result<()> {
    let stack = Stack::load(&args.common.stack)?;
    let file = args.common.stack.display().to_string();
    let plant = simulated_plant(&stack).with_context(|| file.clone())?;
    let sim = stack.simulator().with_context(|| file.clone())?;
    let mode = match sim.mode {
        Mode::Normal => MODE_NORMAL,
        Mode::Power => MODE_POWER,
    };
    let settings = stack.plant_settings(args.common.process.as_deref(), COMMAND_DEADLINE)?;
    let lockstep = settings.task.lockstep;

    let domain = Domain::new(&args.common.domain)?;
    let runner = PlantRunner::new(&domain, "plant", settings)?;
    let rt = runner.runtime();
    let mut sim = SimPlant {
        plant,
        mode,
        period_s: stack.period_s(),
        loads: stack.plant.loads.clone(),
        sensor_faults: stack.plant.sensor_faults.clone(),
        state_pub: rt.publisher::<PlantState>(PLANT_STATE, ServiceQos::SINGLE)?,
        truth_pub: rt.publisher::<PlantTruth>(PLANT_TRUTH, ServiceQos::SINGLE)?,
    };
    let report = runner.run(&mut sim)?;
    if !lockstep && report.overruns > report.ticks / 2 {
        bail!(
            "the plant missed {} of {} deadlines",
            report.overruns,
            report.ticks
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sensor_fault_field_reaches_its_reading() {
        for (i, name) in xcav_stack::SENSOR_FAULT_FIELDS.iter().enumerate() {
            let mut st = PlantState::default();
            let f = SensorFault {
                field: name.to_string(),
                from_tick: 0,
                ticks: 1,
                value: 1.0 + i as f64,
            };
            inject(&mut st, &f);
            let mut readings = st.s.to_vec();
            readings.extend(st.p_a);
            readings.extend(st.p_b);
            readings.extend([st.p_pump, st.p_ls, st.dp_sys]);
            assert_eq!(readings[i], 1.0 + i as f64, "{name}");
            assert_eq!(readings.iter().filter(|v| **v != 0.0).count(), 1, "{name}");
        }
    }
}
