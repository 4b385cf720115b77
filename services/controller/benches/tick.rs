//! Criterion benchmarks of the controller's tick, as the default stack (`configs/leveling.toml`)
//! runs it: the shipped models, the machine's safety envelope, the time warp and the Δp_sys
//! filter, on the states and setpoints of the whole leveling task (the simulated plant in
//! closed loop with the three controllers, computed once before measuring).
//!
//! - `controller_tick/<cylinder>`: [`guarded_command`], what the process computes per state
//!   (the step and the envelope);
//! - `controller_step/<cylinder>`: the step alone (the inverse model and the position loop);
//! - `envelope_apply/<cylinder>`: the envelope alone.
//!
//! `cargo bench -p xcav-controller --bench tick`; for instruction counts,
//! `valgrind --tool=callgrind target/release/deps/tick-* --bench --profile-time 2 controller_tick/boom`.
use std::path::Path;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use excavator::{Kinematics, Trajectory};
use shm_types::{Header, PlantState, Setpoint, CYLINDER_NAMES, N_CYLINDERS};
use xcav_controller::{guarded_command, load_model, CylinderController};
use xcav_envelope::Envelope;
use xcav_stack::Stack;

/// One tick's inputs as a controller receives them.
struct Input {
    state: PlantState,
    setpoint: Setpoint,
}

struct Fixture {
    stack: Stack,
    file: std::path::PathBuf,
    inputs: Vec<Input>,
}

impl Fixture {
    fn load() -> Fixture {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/leveling.toml");
        let stack = Stack::load(&file).expect("the default stack loads");
        let inputs = closed_loop(&stack, &file);
        Fixture {
            stack,
            file,
            inputs,
        }
    }

    fn controller(&self, c: usize) -> CylinderController {
        load_model(&self.stack, &self.file, c).expect("the shipped model loads")
    }

    fn envelope(&self) -> Envelope {
        let machine = self.stack.machine().expect("machine");
        Envelope::new(
            &machine,
            self.stack.period_s(),
            self.stack.operator.as_ref().map(|o| o.timeout_s()),
        )
    }
}

/// The whole leveling task on the simulated plant with the three controllers: every tick's
/// state and setpoint (the planner's setpoint of tick k is used at tick k, as in lockstep).
fn closed_loop(stack: &Stack, file: &Path) -> Vec<Input> {
    let mut plant = xcav_plant_sim::simulated_plant(stack).expect("the simulated plant");
    let machine = stack.machine().expect("machine");
    let kin = Kinematics::new(&machine);
    let planner = stack.planner.as_ref().expect("planner section");
    let period = stack.period_s();
    let mut ctrls: Vec<CylinderController> = (0..N_CYLINDERS)
        .map(|c| load_model(stack, file, c).expect("model"))
        .collect();
    let mut envelope = Envelope::new(&machine, period, None);
    let first = xcav_plant_sim::measured_state(&mut plant);
    let traj = Trajectory::plan(&planner.task, &kin, first.s).expect("the task plans");
    let ticks = (traj.duration() / period).ceil() as u64 + 100;
    let mut inputs = Vec::with_capacity(ticks as usize);
    for k in 0..ticks {
        let mut state = if k == 0 {
            first
        } else {
            xcav_plant_sim::measured_state(&mut plant)
        };
        state.header = Header {
            tick: k,
            ..Header::default()
        };
        let setpoint = xcav_planner::setpoint(&traj, k, k as f64 * period, planner.preview_s);
        let u: [f64; 3] = std::array::from_fn(|c| {
            guarded_command(
                &mut ctrls[c],
                &mut envelope,
                &state,
                Some(&setpoint),
                None,
                0,
            )
            .u
        });
        plant.apply(u);
        plant.advance(period);
        inputs.push(Input { state, setpoint });
    }
    inputs
}

/// The inputs in order, then backwards, then forwards again (the lengths stay continuous), with
/// ever increasing ticks: the controller sees one endless, plausible run.
struct Replay<'a> {
    inputs: &'a [Input],
    tick: u64,
}

impl<'a> Replay<'a> {
    fn new(inputs: &'a [Input]) -> Self {
        Replay { inputs, tick: 0 }
    }

    fn next_input(&mut self) -> (PlantState, &'a Setpoint) {
        let n = self.inputs.len() as u64;
        let phase = self.tick % (2 * n);
        let i = if phase < n { phase } else { 2 * n - 1 - phase } as usize;
        let mut state = self.inputs[i].state;
        state.header.tick = self.tick;
        self.tick += 1;
        (state, &self.inputs[i].setpoint)
    }
}

fn benches(c: &mut Criterion) {
    let f = Fixture::load();
    let mut g = c.benchmark_group("controller_tick");
    for (cyl, name) in CYLINDER_NAMES.iter().enumerate() {
        let mut ctrl = f.controller(cyl);
        let mut env = f.envelope();
        let mut replay = Replay::new(&f.inputs);
        g.bench_function(*name, |b| {
            b.iter(|| {
                let (st, sp) = replay.next_input();
                guarded_command(&mut ctrl, &mut env, black_box(&st), Some(sp), None, 0).u
            })
        });
    }
    g.finish();
    let mut g = c.benchmark_group("controller_step");
    for (cyl, name) in CYLINDER_NAMES.iter().enumerate() {
        let mut ctrl = f.controller(cyl);
        let mut replay = Replay::new(&f.inputs);
        g.bench_function(*name, |b| {
            b.iter(|| {
                let (st, sp) = replay.next_input();
                ctrl.step(black_box(&st), Some(sp)).u
            })
        });
    }
    g.finish();
    let mut g = c.benchmark_group("envelope_apply");
    for (cyl, name) in CYLINDER_NAMES.iter().enumerate() {
        let mut env = f.envelope();
        let mut replay = Replay::new(&f.inputs);
        g.bench_function(*name, |b| {
            b.iter(|| {
                let (st, sp) = replay.next_input();
                env.apply(cyl, black_box(st.s), sp.v_preview[cyl] * 100.0, 0)
            })
        });
    }
    g.finish();
}

criterion_group!(all, benches);
criterion_main!(all);
