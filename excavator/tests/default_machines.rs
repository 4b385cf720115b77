//! The shipped machine files that predate the optional plant dynamics (capacitance, friction,
//! per-direction dead bands, valve hysteresis) must simulate bit for bit as before: a checksum of
//! a short run's truth and measurements, recorded on the code before those dynamics existed
//! (commit 5498b97), per machine, mode and unit.

use excavator::*;

/// FNV-1a over 64-bit words.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn f(&mut self, x: f64) {
        self.word(x.to_bits());
    }
    fn all(&mut self, xs: &[f64]) {
        xs.iter().for_each(|x| self.f(*x));
    }
}

/// Every field `Truth` had at commit 5498b97 (fields added later are not part of the contract).
fn hash_truth(h: &mut Fnv, t: &Truth) {
    h.f(t.time);
    h.all(&t.s);
    h.all(&t.v);
    h.all(&t.a);
    h.all(&[t.tcp.x, t.tcp.z, t.tcp.phi]);
    h.f(t.dp_sys);
    h.f(t.pump_flow);
    h.word(t.saturated as u64);
    h.f(t.share);
    h.all(&t.spool);
    h.all(&t.gravity_force);
    h.all(&t.p_a);
    h.all(&t.p_b);
    h.f(t.p_pump);
    h.f(t.p_ls);
}

fn hash_measurement(h: &mut Fnv, m: &Measurement) {
    h.f(m.time);
    h.all(&m.s);
    h.all(&m.p_a);
    h.all(&m.p_b);
    h.all(&[m.p_pump, m.p_ls, m.dp_sys]);
}

/// The shipped machine `name` (its description and simulator parameters).
fn machine(name: &str) -> SimulatedMachine {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/machines");
    SimulatedMachine::load(
        &dir.join(format!("{name}.toml")),
        &dir.join(format!("{name}.sim.toml")),
    )
    .unwrap()
}

/// 16 s at 100 Hz: APRBS on all three cylinders through the workspace guard (every mode of
/// motion, flow sharing, meter-out), soil resistance and a payload for 3 s of it, then 4 s of
/// full commands into the end stops (dead-heading, relief).
fn run_checksum(cfg: &SimulatedMachine, mode: Mode, machine_seed: u64, randomise: bool) -> u64 {
    let mut plant = Plant::with_seeds(cfg, mode, machine_seed, machine_seed + 100, randomise)
        .expect("shipped machine builds a plant");
    let mut exc = Excitation::new(
        &ExcitationConfig::Aprbs {
            hold_min: 0.2,
            hold_max: 1.2,
            amplitude: 100.0,
            cylinders: vec![0, 1, 2],
            zero_probability: 0.15,
        },
        machine_seed,
        0.01,
    )
    .unwrap();
    let mut guard = WorkspaceGuard::new(plant.kinematics(), 0.1);
    let kin = plant.kinematics().clone();
    let mut h = Fnv::new();
    let mut dead_headed = 0;
    for k in 0..1600 {
        let t = k as f64 * 0.01;
        let m = plant.measure();
        hash_measurement(&mut h, &m);
        if k == 500 {
            plant.set_load(ExternalLoad {
                resist_n: [20e3, 60e3, 15e3],
                payload_kg: Some(600.0),
            });
        } else if k == 800 {
            plant.set_load(ExternalLoad::default());
        }
        let u = if k < 1200 {
            guard.filter(m.s, exc.sample(t))
        } else {
            [100.0, -100.0, 100.0]
        };
        plant.apply(u);
        plant.advance(0.01);
        let tr = plant.truth();
        hash_truth(&mut h, &tr);
        dead_headed +=
            (0..3).any(|i| tr.s[i] == kin.stroke(i).0 || tr.s[i] == kin.stroke(i).1) as u32;
    }
    assert!(
        dead_headed > 50,
        "the run must reach an end stop ({dead_headed} ticks)"
    );
    h.0
}

/// (file, mode, machine seed, randomised, checksum recorded at commit 5498b97).
const RECORDED: [(&str, Mode, u64, bool, u64); 8] = [
    ("xcav11", Mode::Normal, 1, true, 0xe00785b20eca1b75),
    ("xcav11", Mode::Power, 7, true, 0xeb7c98e1e24820c1),
    ("xcav11", Mode::Normal, 0, false, 0x840a387e7d760bbe),
    ("xcav11", Mode::Power, 0, false, 0x3f367af5ec67097f),
    ("xcav12", Mode::Normal, 3, true, 0xd6d3bf6d06494d5c),
    ("xcav12", Mode::Power, 3, true, 0xa3ea639e9feaf238),
    ("xcav12", Mode::Normal, 0, false, 0xbef613d057c2d07f),
    ("xcav12", Mode::Power, 0, false, 0x6b04602fe2513e93),
];

#[test]
fn shipped_machines_simulate_bit_for_bit_as_before() {
    let mut failures = Vec::new();
    for (file, mode, seed, randomise, recorded) in RECORDED {
        let got = run_checksum(&machine(file), mode, seed, randomise);
        println!("(\"{file}\", Mode::{mode:?}, {seed}, {randomise}, {got:#018x}),");
        if got != recorded {
            failures.push(format!(
                "{file} {mode} seed {seed} randomise {randomise}: {got:#018x} != {recorded:#018x}"
            ));
        }
    }
    assert!(failures.is_empty(), "changed: {failures:#?}");
}
