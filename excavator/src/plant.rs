//! The simulated machine: joystick → ECU shaping → transport delay → spool → flow sharing with an
//! LS pump → cylinder velocity (meter-in, or meter-out for overrunning gravity loads) → lag →
//! position with end stops, integrated at a fixed h = 1 ms. Sensors via [`crate::sensors`].
//! A machine file with `[capacitance]` replaces the velocity lag by compressible chambers, a
//! mass and friction per cylinder ([`crate::dynamics`]).
//!
//! `step`/`advance`/`measure`/`truth` never allocate: all buffers are sized in [`Plant::new`].

use crate::dynamics::{CylinderDynamics, CylinderState, Drive, FrictionParams, Oscillation};
use crate::hydraulics::{self, BAR, LPM};
use crate::kinematics::{Kinematics, Pose};
use crate::load::ExternalLoad;
use crate::machine::{MachineError, Mode, SimulatedMachine};
use crate::sensors::{Measurement, SensorModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Internal integration step [s].
pub const STEP: f64 = 0.001;

/// Ground truth for evaluation (never for control).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Truth {
    /// Plant time [s].
    pub time: f64,
    /// Cylinder lengths [m].
    pub s: [f64; 3],
    /// Cylinder velocities [m/s].
    pub v: [f64; 3],
    /// Cylinder accelerations [m/s²].
    pub a: [f64; 3],
    /// TCP pose.
    pub tcp: Pose,
    /// Δp_sys = p_pump − p_LS [bar].
    pub dp_sys: f64,
    /// Pump flow [m³/s].
    pub pump_flow: f64,
    /// Flow sharing active (demand exceeds the pump).
    pub saturated: bool,
    /// Share factor s = min(1, Q_P / ΣQ_dem).
    pub share: f64,
    /// Spool positions (−1..1).
    pub spool: [f64; 3],
    /// Holding forces of the cylinders [N] (positive = push): gravity and any external load.
    pub gravity_force: [f64; 3],
    /// Compensated meter-in flow each section delivers to its inlet chamber [m³/s].
    pub meter_in: [f64; 3],
    /// Piston-side pressures [bar].
    pub p_a: [f64; 3],
    /// Rod-side pressures [bar].
    pub p_b: [f64; 3],
    /// Pump pressure [bar].
    pub p_pump: f64,
    /// Load-sensing pressure [bar].
    pub p_ls: f64,
}

/// How the cylinder velocity follows the static speed the valve sets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
// One per plant, read every step: inline beats a box.
#[allow(clippy::large_enum_variant)]
pub enum CylinderModel {
    /// First-order lag with time constant `tau_s` [s] (oil compressibility and inertia lumped).
    Lag {
        /// Time constant [s].
        tau_s: f64,
    },
    /// Compressible chambers, a mass and friction per cylinder (boom, arm, bucket).
    Compressible([CylinderDynamics; 3]),
}

/// Parameters of one section after mode selection and per-run randomisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SectionParams {
    /// Joystick dead band (fraction), extending.
    pub deadband: f64,
    /// Joystick dead band (fraction), retracting.
    pub deadband_retract: f64,
    /// Flow at full opening, extending [m³/s].
    pub q_extend: f64,
    /// Flow at full opening, retracting [m³/s].
    pub q_retract: f64,
    /// Piston area [m²].
    pub area_a: f64,
    /// Rod area [m²].
    pub area_b: f64,
    /// Meter-out coefficient [m³/s at full opening and 100 bar].
    pub k_out: f64,
    /// Spool time constant [s].
    pub tau_spool: f64,
}

/// Everything the plant integrates with, after randomisation (for reports and tests).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantParams {
    /// Mode in use.
    pub mode: Mode,
    /// Per-section parameters.
    pub sections: [SectionParams; 3],
    /// Spool command at the dead band edge.
    pub spool_start: f64,
    /// Joystick curve exponent.
    pub curve_exponent: f64,
    /// Spool command at full deflection.
    pub k_max: f64,
    /// Spool overlap.
    pub overlap: f64,
    /// Opening exponent κ.
    pub kappa: f64,
    /// Spool rate limit [1/s].
    pub spool_rate: f64,
    /// Delay in steps of h.
    pub delay_steps: usize,
    /// Pump time constant [s].
    pub tau_pump: f64,
    /// How the cylinder velocity follows the valve.
    pub cylinder: CylinderModel,
    /// Width of the valve's hysteresis band in spool travel (0 = none).
    pub spool_hysteresis: f64,
    /// Displacement flow limit [m³/s].
    pub pump_max: f64,
    /// Power limit [W].
    pub power_limit: f64,
    /// LS margin [bar].
    pub dp_margin: f64,
    /// Relief [bar].
    pub relief: f64,
    /// Back pressure [bar].
    pub back_pressure: f64,
    /// Stall band [bar].
    pub stall_band: f64,
    /// Payload in the bucket [kg].
    pub payload_kg: f64,
}

impl PlantParams {
    /// Resolve mode parameters and draw this run's tolerances from `machine_seed`
    /// (`randomise = false` gives the nominal machine).
    pub fn new(cfg: &SimulatedMachine, mode: Mode, machine_seed: u64, randomise: bool) -> Self {
        let mp = cfg.mode(mode);
        let h = &cfg.params.hydraulics;
        let r = &cfg.params.randomisation;
        let mut rng = ChaCha8Rng::seed_from_u64(machine_seed);
        let mut sym = |w: f64| -> f64 {
            let x: f64 = rng.gen_range(-1.0..=1.0);
            if randomise {
                x * w
            } else {
                0.0
            }
        };
        let mut sections = [SectionParams {
            deadband: 0.0,
            deadband_retract: 0.0,
            q_extend: 0.0,
            q_retract: 0.0,
            area_a: 1.0,
            area_b: 1.0,
            k_out: 0.0,
            tau_spool: 0.1,
        }; 3];
        for (i, sec) in sections.iter_mut().enumerate() {
            let c = cfg.params.cylinders.get(i);
            let gain = 1.0 + sym(r.gain_rel);
            // One tolerance draw shifts both directions' dead bands alike.
            let deadband_shift = sym(r.deadband_abs);
            *sec = SectionParams {
                deadband: (mp.deadband + deadband_shift).clamp(0.0, 0.99),
                deadband_retract: (mp.deadband_retract.unwrap_or(mp.deadband) + deadband_shift)
                    .clamp(0.0, 0.99),
                q_extend: mp.extend_lpm[i] * LPM * gain,
                q_retract: mp.retract_lpm[i] * LPM * gain,
                area_a: c.area_a,
                area_b: c.area_b,
                k_out: c.meter_out_lpm * LPM * gain,
                tau_spool: h.spool_time_constant_s * (1.0 + sym(r.time_constant_rel)),
            };
        }
        let u: f64 = sym(1.0);
        let payload = if randomise {
            r.payload_kg[0] + 0.5 * (u + 1.0) * (r.payload_kg[1] - r.payload_kg[0])
        } else {
            r.payload_kg[0]
        };
        let cylinder = match (&cfg.params.capacitance, h.cylinder_time_constant_s) {
            (Some(cap), _) => CylinderModel::Compressible([0, 1, 2].map(|i| {
                let c = cfg.params.cylinders.get(i);
                let t = if i < 2 {
                    let g = &cfg.description.geometry;
                    let t = if i == 0 {
                        &g.boom_cylinder
                    } else {
                        &g.arm_cylinder
                    };
                    (t.stroke_min_m, t.stroke_max_m)
                } else {
                    let b = &cfg.description.geometry.bucket_linkage;
                    (b.stroke_min_m, b.stroke_max_m)
                };
                let friction =
                    cfg.params
                        .friction
                        .as_ref()
                        .map_or(FrictionParams::default(), |f| FrictionParams {
                            coulomb: f.coulomb_kn[i] * 1e3,
                            stiction: f.stiction_kn[i] * 1e3,
                            viscous: f.viscous_kn_s_per_m[i] * 1e3,
                            stribeck: f.stribeck_m_s,
                        });
                CylinderDynamics {
                    bulk_modulus: cap.bulk_modulus_bar * BAR,
                    area_a: c.area_a,
                    area_b: c.area_b,
                    hose_a: cap.hose_volume_a_l[i] * 1e-3,
                    hose_b: cap.hose_volume_b_l[i] * 1e-3,
                    stroke: t,
                    p_tank: h.back_pressure_bar * BAR,
                    p_relief: h.relief_bar * BAR,
                    friction,
                }
            })),
            // Validation guarantees one of the two; a missing lag means none.
            (None, tau) => CylinderModel::Lag {
                tau_s: tau.unwrap_or(STEP),
            },
        };
        PlantParams {
            mode,
            sections,
            spool_start: mp.spool_start,
            curve_exponent: mp.curve_exponent,
            k_max: mp.k_max,
            overlap: h.spool_overlap,
            kappa: h.opening_exponent,
            spool_rate: h.spool_rate_limit,
            delay_steps: (h.delay_s / STEP).round() as usize,
            tau_pump: h.pump_time_constant_s,
            cylinder,
            spool_hysteresis: h.spool_hysteresis.unwrap_or(0.0),
            pump_max: mp.pump_max_lpm() * LPM,
            power_limit: mp.power_limit_kw * 1000.0,
            dp_margin: h.dp_margin_bar,
            relief: h.relief_bar,
            back_pressure: h.back_pressure_bar,
            stall_band: h.stall_band_bar,
            payload_kg: payload,
        }
    }

    /// Flow demand of section `i` at spool position `x` against holding force `force` [N]:
    /// meter-in through the opening, reduced near relief; a section dead-headed against its end
    /// stop (`at_stop`) has no flow path but raises the LS pressure to relief.
    pub fn section_flow(&self, i: usize, x: f64, at_stop: bool, force: f64) -> SectionFlow {
        let sec = &self.sections[i.min(2)];
        let (pa, pb) =
            hydraulics::chamber_pressures(force, sec.area_a, sec.area_b, self.back_pressure);
        self.section_flow_at(i, x, at_stop, if x > 0.0 { pa } else { pb })
    }

    /// [`PlantParams::section_flow`] with the inlet chamber at `p_in` [bar] (the pressure state
    /// of a compressible cylinder instead of the static one).
    pub fn section_flow_at(&self, i: usize, x: f64, at_stop: bool, p_in: f64) -> SectionFlow {
        let closed = SectionFlow {
            open: 0.0,
            demand: 0.0,
            load_pressure: 0.0,
        };
        let sec = &self.sections[i.min(2)];
        let open = hydraulics::opening(x, self.overlap, self.kappa);
        if open <= 0.0 {
            return closed;
        }
        if at_stop {
            return SectionFlow {
                open,
                demand: 0.0,
                load_pressure: self.relief - self.dp_margin,
            };
        }
        let q = if x > 0.0 { sec.q_extend } else { sec.q_retract };
        SectionFlow {
            open,
            demand: q * open * hydraulics::stall_factor(p_in, self.relief, self.stall_band),
            load_pressure: p_in.min(self.relief - self.dp_margin),
        }
    }

    /// Steady velocity [m/s] of section `i` at spool `x` receiving flow `q` [m³/s]: meter-in, or
    /// meter-out when an overrunning load drives it faster than the inlet flow.
    pub fn section_speed(&self, i: usize, x: f64, q: f64, force: f64, open: f64) -> f64 {
        let sec = &self.sections[i.min(2)];
        let dir = x.signum();
        let v_in = if dir > 0.0 {
            q / sec.area_a
        } else {
            -q / sec.area_b
        };
        let v_out =
            hydraulics::meter_out_speed(dir, force, open, sec.k_out, sec.area_a, sec.area_b);
        if v_out.abs() > v_in.abs() {
            v_out
        } else {
            v_in
        }
    }

    /// Free-flow steady speed [m/s] of cylinder `i` for spool command magnitude at full
    /// deflection in direction `dir` (meter-in only, no sharing) — a planning bound.
    pub fn max_speed(&self, i: usize, dir: f64) -> f64 {
        let s = &self.sections[i.min(2)];
        let open = hydraulics::opening(self.k_max, self.overlap, self.kappa);
        if dir >= 0.0 {
            s.q_extend * open / s.area_a
        } else {
            s.q_retract * open / s.area_b
        }
    }
}

/// One section's share of a step: what its opening asks of the pump.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionFlow {
    /// Metering opening 0..1.
    pub open: f64,
    /// Flow demand [m³/s].
    pub demand: f64,
    /// Load pressure the section reports to the LS line [bar] (0 when closed).
    pub load_pressure: f64,
}

/// The simulated excavator.
#[derive(Debug, Clone)]
pub struct Plant {
    p: PlantParams,
    kin: Kinematics,
    sensors: SensorModel,
    steps: u64,
    u: [f64; 3],
    /// Shaped spool command of the last apply.
    cmd: [f64; 3],
    /// Transport delay ring buffer of spool commands.
    delay: Vec<[f64; 3]>,
    head: usize,
    /// Output of the valve hysteresis (play) operator.
    hysteresis: [f64; 3],
    spool: [f64; 3],
    pump_flow: f64,
    s: [f64; 3],
    v: [f64; 3],
    a: [f64; 3],
    /// Chamber pressures (p_A, p_B) [Pa] of compressible cylinders (unused with the lag).
    chambers: [(f64, f64); 3],
    /// Drive of the last step of compressible cylinders (for the linearised modes).
    drive: [Drive; 3],
    /// Integration substeps per h of compressible cylinders.
    substeps: u32,
    load: ExternalLoad,
    last: Truth,
}

/// Largest ω·dt of the oil-spring mode the semi-implicit integration is run at: its frequency
/// is then off by (ω·dt)²/24 < 0.2 % (stable up to 2).
const MAX_OMEGA_DT: f64 = 0.2;

impl Plant {
    /// Plant with per-run randomisation drawn from `seed` and sensor noise seeded from it.
    pub fn new(cfg: &SimulatedMachine, mode: Mode, seed: u64) -> Result<Plant, MachineError> {
        Self::with_seeds(cfg, mode, seed, seed, true)
    }

    /// Plant with separate seeds for the machine tolerances and the sensor noise; `randomise =
    /// false` gives the nominal machine.
    pub fn with_seeds(
        cfg: &SimulatedMachine,
        mode: Mode,
        machine_seed: u64,
        noise_seed: u64,
        randomise: bool,
    ) -> Result<Plant, MachineError> {
        cfg.validate(&cfg.description.name)?;
        let p = PlantParams::new(cfg, mode, machine_seed, randomise);
        let kin = Kinematics::new(&cfg.description).with_masses(&cfg.params.masses);
        let mid = kin.mid_strokes();
        let substeps = match &p.cylinder {
            CylinderModel::Lag { .. } => 1,
            CylinderModel::Compressible(c) => substeps_for(c, &kin),
        };
        let idle = Drive {
            dir: 0.0,
            q_in: 0.0,
            g_out: 0.0,
            force: 0.0,
            mass: 1.0,
        };
        let mut plant = Plant {
            delay: vec![[0.0; 3]; p.delay_steps.max(1)],
            p,
            kin,
            sensors: SensorModel::new(&cfg.params.sensors, noise_seed ^ 0x5EED_5EED_5EED_5EED),
            steps: 0,
            u: [0.0; 3],
            cmd: [0.0; 3],
            head: 0,
            hysteresis: [0.0; 3],
            spool: [0.0; 3],
            pump_flow: 0.0,
            s: mid,
            v: [0.0; 3],
            a: [0.0; 3],
            chambers: [(0.0, 0.0); 3],
            drive: [idle; 3],
            substeps,
            load: ExternalLoad::default(),
            last: Truth::default(),
        };
        plant.settle_chambers();
        plant.evaluate();
        Ok(plant)
    }

    /// Parameters in use (after randomisation).
    pub fn params(&self) -> &PlantParams {
        &self.p
    }

    /// The plant's kinematics.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// Integration substeps per h = 1 ms of compressible cylinders (1 with the lag model).
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Put the cylinders at rest at `s` (clamped into the strokes); clears spool, delay, pump.
    pub fn set_initial_lengths(&mut self, s: [f64; 3]) {
        let s = s.map(|x| if x.is_finite() { x } else { 0.0 });
        self.s = self.kin.clamp_strokes(s);
        self.v = [0.0; 3];
        self.a = [0.0; 3];
        self.spool = [0.0; 3];
        self.cmd = [0.0; 3];
        self.u = [0.0; 3];
        self.hysteresis = [0.0; 3];
        self.pump_flow = 0.0;
        self.delay.iter_mut().for_each(|d| *d = [0.0; 3]);
        self.settle_chambers();
        self.evaluate();
    }

    /// Compressible cylinders at rest: the chamber pressures that hold the current load.
    fn settle_chambers(&mut self) {
        if let CylinderModel::Compressible(c) = &self.p.cylinder {
            let (forces, _) = self.forces_and_masses();
            for i in 0..3 {
                self.chambers[i] = c[i].rest_pressures(forces[i]);
            }
        }
    }

    /// Apply joystick commands [%] (clamped to ±100, NaN → 0), held until the next apply.
    pub fn apply(&mut self, u_percent: [f64; 3]) {
        for i in 0..3 {
            let u = if u_percent[i].is_finite() {
                u_percent[i].clamp(-100.0, 100.0)
            } else {
                0.0
            };
            self.u[i] = u;
            let sec = &self.p.sections[i];
            self.cmd[i] = hydraulics::shape_command(
                u,
                if u < 0.0 {
                    sec.deadband_retract
                } else {
                    sec.deadband
                },
                self.p.spool_start,
                self.p.curve_exponent,
                self.p.k_max,
            );
        }
    }

    /// Puts an external load on the machine until the next call (non-finite or negative parts
    /// count as none).
    pub fn set_load(&mut self, load: ExternalLoad) {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        self.load = ExternalLoad {
            resist_n: load.resist_n.map(|f| if ok(f) { f } else { 0.0 }),
            payload_kg: load.payload_kg.filter(|m| ok(*m)),
        };
    }

    /// Holding forces of the cylinders [N] (positive = push): gravity with the payload in use,
    /// plus the external resistance against the direction each spool drives.
    fn forces(&self) -> [f64; 3] {
        let payload = self.load.payload_kg.unwrap_or(self.p.payload_kg);
        let mut f = self.kin.gravity_forces(self.s, payload);
        self.resist(&mut f);
        f
    }

    /// [`Plant::forces`] and the effective mass of each cylinder [kg].
    fn forces_and_masses(&self) -> ([f64; 3], [f64; 3]) {
        let payload = self.load.payload_kg.unwrap_or(self.p.payload_kg);
        let (mut f, m) = self.kin.gravity_and_masses(self.s, payload);
        self.resist(&mut f);
        (f, m)
    }

    fn resist(&self, f: &mut [f64; 3]) {
        for i in 0..3 {
            let x = self.spool[i];
            if x > 0.0 {
                f[i] += self.load.resist_n[i];
            } else if x < 0.0 {
                f[i] -= self.load.resist_n[i];
            }
        }
    }

    /// Commands currently applied [%].
    pub fn command(&self) -> [f64; 3] {
        self.u
    }

    /// Plant time [s].
    pub fn time(&self) -> f64 {
        self.steps as f64 * STEP
    }

    /// Integrate for `dt` seconds in steps of h = 1 ms (`dt` rounded to whole steps).
    pub fn advance(&mut self, dt: f64) {
        if !dt.is_finite() || dt <= 0.0 {
            return;
        }
        let n = (dt / STEP).round() as u64;
        for _ in 0..n {
            self.step();
        }
    }

    /// One integration step of h = 1 ms.
    pub fn step(&mut self) {
        let p = &self.p;
        let h = STEP;
        // Transport delay: the command pushed now reaches the spool `delay_steps` later.
        let mut delayed = if p.delay_steps == 0 {
            self.cmd
        } else {
            let out = self.delay[self.head];
            self.delay[self.head] = self.cmd;
            self.head = (self.head + 1) % self.delay.len();
            out
        };
        if p.spool_hysteresis > 0.0 {
            for i in 0..3 {
                delayed[i] =
                    hydraulics::play(&mut self.hysteresis[i], delayed[i], p.spool_hysteresis);
            }
        }
        for (i, x) in self.spool.iter_mut().enumerate() {
            let dx = ((delayed[i] - *x) / p.sections[i].tau_spool * h)
                .clamp(-p.spool_rate * h, p.spool_rate * h);
            *x += dx;
        }
        let (forces, masses) = match p.cylinder {
            CylinderModel::Lag { .. } => (self.forces(), [0.0; 3]),
            CylinderModel::Compressible(_) => self.forces_and_masses(),
        };
        let p = &self.p;

        // Demand and load pressure of each section.
        let mut demand = [0.0; 3];
        let mut open = [0.0; 3];
        // An idle LS line drains to tank, so it never reads below the back pressure.
        let mut p_ls: f64 = p.back_pressure;
        for i in 0..3 {
            let x = self.spool[i];
            let (lo, hi) = self.kin.stroke(i);
            let at_stop = (x > 0.0 && self.s[i] >= hi) || (x < 0.0 && self.s[i] <= lo);
            let flow = match p.cylinder {
                CylinderModel::Lag { .. } => p.section_flow(i, x, at_stop, forces[i]),
                CylinderModel::Compressible(_) => {
                    let (pa, pb) = self.chambers[i];
                    let p_in = if x > 0.0 { pa } else { pb };
                    p.section_flow_at(i, x, at_stop, p_in / BAR)
                }
            };
            open[i] = flow.open;
            demand[i] = flow.demand;
            p_ls = p_ls.max(flow.load_pressure);
        }
        let total: f64 = demand.iter().sum();

        // LS pump: pressure = p_LS + margin, flow limited by displacement and power, with lag.
        let p_pump_target = (p_ls + p.dp_margin).min(p.relief);
        let q_lim = hydraulics::pump_limit(p.pump_max, p.power_limit, p_pump_target);
        self.pump_flow += (total.min(q_lim) - self.pump_flow) * h / p.tau_pump;
        let sharing = hydraulics::flow_sharing(total, self.pump_flow, p.dp_margin);
        let meter_in = [0, 1, 2].map(|i| sharing.share * demand[i]);

        match &p.cylinder {
            CylinderModel::Lag { tau_s } => {
                // Cylinder velocity targets and first-order lag; end stops absorb the motion.
                for i in 0..3 {
                    let mut v_star =
                        p.section_speed(i, self.spool[i], meter_in[i], forces[i], open[i]);
                    let (lo, hi) = self.kin.stroke(i);
                    if (self.s[i] >= hi && v_star > 0.0) || (self.s[i] <= lo && v_star < 0.0) {
                        v_star = 0.0;
                    }
                    let acc = (v_star - self.v[i]) / tau_s;
                    self.v[i] += acc * h;
                    self.a[i] = acc;
                    self.s[i] += self.v[i] * h;
                    if self.s[i] >= hi {
                        self.s[i] = hi;
                        if self.v[i] > 0.0 {
                            self.v[i] = 0.0;
                            self.a[i] = 0.0;
                        }
                    } else if self.s[i] <= lo {
                        self.s[i] = lo;
                        if self.v[i] < 0.0 {
                            self.v[i] = 0.0;
                            self.a[i] = 0.0;
                        }
                    }
                }
            }
            CylinderModel::Compressible(cyl) => {
                let dt = h / self.substeps as f64;
                for i in 0..3 {
                    let x = self.spool[i];
                    let drive = Drive {
                        dir: if open[i] > 0.0 { x.signum() } else { 0.0 },
                        q_in: meter_in[i],
                        g_out: Drive::orifice(p.sections[i].k_out, open[i]),
                        force: forces[i],
                        mass: masses[i],
                    };
                    let (p_a, p_b) = self.chambers[i];
                    let mut st = CylinderState {
                        s: self.s[i],
                        v: self.v[i],
                        a: self.a[i],
                        p_a,
                        p_b,
                    };
                    let v0 = st.v;
                    for _ in 0..self.substeps {
                        cyl[i].step(&mut st, &drive, dt);
                    }
                    self.s[i] = st.s;
                    self.v[i] = st.v;
                    // The mean acceleration over h (the substeps' last one would be noisier).
                    self.a[i] = if self.substeps == 1 {
                        st.a
                    } else {
                        (st.v - v0) / h
                    };
                    self.chambers[i] = (st.p_a, st.p_b);
                    self.drive[i] = drive;
                }
            }
        }
        self.steps += 1;
        self.record(forces, sharing, total, p_ls, meter_in);
    }

    /// Recompute the cached truth at the current state without stepping (after a reset).
    fn evaluate(&mut self) {
        let forces = self.forces();
        let sharing = hydraulics::flow_sharing(0.0, self.pump_flow, self.p.dp_margin);
        self.record(forces, sharing, 0.0, self.p.back_pressure, [0.0; 3]);
    }

    fn record(
        &mut self,
        forces: [f64; 3],
        sharing: hydraulics::Sharing,
        total: f64,
        p_ls: f64,
        meter_in: [f64; 3],
    ) {
        let p = &self.p;
        let mut t = Truth {
            time: self.time(),
            s: self.s,
            v: self.v,
            a: self.a,
            tcp: self.kin.forward_clamped(self.s),
            dp_sys: sharing.dp_sys,
            pump_flow: self.pump_flow,
            saturated: total > 0.0 && sharing.share < 0.999,
            share: sharing.share,
            spool: self.spool,
            gravity_force: forces,
            meter_in,
            p_a: [0.0; 3],
            p_b: [0.0; 3],
            p_pump: p_ls + sharing.dp_sys,
            p_ls,
        };
        for i in 0..3 {
            let sec = &p.sections[i];
            let (mut pa, mut pb) = match p.cylinder {
                CylinderModel::Lag { .. } => hydraulics::chamber_pressures(
                    forces[i],
                    sec.area_a,
                    sec.area_b,
                    p.back_pressure,
                ),
                CylinderModel::Compressible(_) => {
                    (self.chambers[i].0 / BAR, self.chambers[i].1 / BAR)
                }
            };
            let (lo, hi) = self.kin.stroke(i);
            // Dead-headed against an end stop, the inlet chamber sees the LS relief.
            if self.spool[i] > p.overlap && self.s[i] >= hi {
                pa = pa.max(t.p_pump);
            } else if self.spool[i] < -p.overlap && self.s[i] <= lo {
                pb = pb.max(t.p_pump);
            }
            t.p_a[i] = pa;
            t.p_b[i] = pb;
        }
        self.last = t;
    }

    /// Sensor sample (noise, quantisation) of the current state.
    pub fn measure(&mut self) -> Measurement {
        let t = self.last;
        self.sensors
            .measure(t.time, t.s, t.p_a, t.p_b, t.p_pump, t.p_ls)
    }

    /// True state (evaluation only).
    pub fn truth(&self) -> Truth {
        self.last
    }

    /// The oil-spring mode of each compressible cylinder, linearised at the current state and
    /// the last step's valve opening, flow and load (evaluation only; `None` with the lag
    /// model, before the first step, or where the mode is not oscillatory).
    pub fn cylinder_modes(&self) -> [Option<Oscillation>; 3] {
        match &self.p.cylinder {
            CylinderModel::Lag { .. } => [None; 3],
            CylinderModel::Compressible(c) => [0, 1, 2].map(|i| {
                if self.steps == 0 {
                    return None;
                }
                let st = CylinderState {
                    s: self.s[i],
                    v: self.v[i],
                    a: self.a[i],
                    p_a: self.chambers[i].0,
                    p_b: self.chambers[i].1,
                };
                c[i].mode(&st, &self.drive[i])
            }),
        }
    }

    /// Effective mass [kg] each cylinder moves at the current pose and payload (evaluation only).
    pub fn effective_masses(&self) -> [f64; 3] {
        self.forces_and_masses().1
    }

    /// The plant's static forward map (evaluation only): steady speed [m/s] of cylinder `i`
    /// moving alone at pose `s` under command `u_percent` once spool, pump and cylinder have
    /// settled, with the unit's own payload and no external load. Inverting it along `u` gives
    /// the true inverse a model learns; inside the dead band the speed is 0 for a range of
    /// commands. With valve hysteresis, the command is taken as approached from 0.
    pub fn steady_speed(&self, i: usize, u_percent: f64, s: [f64; 3]) -> f64 {
        let p = &self.p;
        let i = i.min(2);
        let u = if u_percent.is_finite() {
            u_percent.clamp(-100.0, 100.0)
        } else {
            0.0
        };
        let sec = &p.sections[i];
        let mut x = hydraulics::shape_command(
            u,
            if u < 0.0 {
                sec.deadband_retract
            } else {
                sec.deadband
            },
            p.spool_start,
            p.curve_exponent,
            p.k_max,
        );
        if p.spool_hysteresis > 0.0 {
            let mut from_rest = 0.0;
            x = hydraulics::play(&mut from_rest, x, p.spool_hysteresis);
        }
        let force = self.kin.gravity_forces(s, p.payload_kg)[i];
        // Settled pump: it delivers min(demand, limit), shared as in `step`.
        let settled = |flow: SectionFlow| {
            let p_ls = p.back_pressure.max(flow.load_pressure);
            let q_lim = hydraulics::pump_limit(
                p.pump_max,
                p.power_limit,
                (p_ls + p.dp_margin).min(p.relief),
            );
            hydraulics::flow_sharing(flow.demand, flow.demand.min(q_lim), p.dp_margin).share
                * flow.demand
        };
        match &p.cylinder {
            CylinderModel::Lag { .. } => {
                let flow = p.section_flow(i, x, false, force);
                p.section_speed(i, x, settled(flow), force, flow.open)
            }
            CylinderModel::Compressible(c) => {
                let open = hydraulics::opening(x, p.overlap, p.kappa);
                let dir = if open > 0.0 { x.signum() } else { 0.0 };
                c[i].steady_speed(
                    dir,
                    |p_in| settled(p.section_flow_at(i, x, false, p_in / BAR)),
                    Drive::orifice(sec.k_out, open),
                    force,
                )
            }
        }
    }
}

/// Substeps per h that keep ω·dt ≤ [`MAX_OMEGA_DT`] for the stiffest oil-spring mode: the
/// closed-chamber ω = √(k/m) over a grid of the stroke box (unladen, the lightest).
fn substeps_for(c: &[CylinderDynamics; 3], kin: &Kinematics) -> u32 {
    const N: usize = 5;
    let grid = |i: usize, k: usize| {
        let (lo, hi) = kin.stroke(i);
        lo + (hi - lo) * k as f64 / (N - 1) as f64
    };
    let mut omega_max: f64 = 0.0;
    for a in 0..N {
        for b in 0..N {
            for d in 0..N {
                let s = [grid(0, a), grid(1, b), grid(2, d)];
                let m = kin.effective_masses(s, 0.0);
                for i in 0..3 {
                    omega_max = omega_max.max((c[i].stiffness(s[i]) / m[i]).sqrt());
                }
            }
        }
    }
    ((omega_max * STEP / MAX_OMEGA_DT).ceil() as u32).clamp(1, 100)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_stays_at_rest() {
        let cfg = SimulatedMachine::default_machine();
        let mut p = Plant::new(&cfg, Mode::Normal, 1).unwrap();
        let s0 = p.truth().s;
        p.advance(2.0);
        assert_eq!(p.truth().s, s0);
        assert!((p.time() - 2.0).abs() < 1e-12);
        assert!((p.truth().dp_sys - 25.0).abs() < 1e-12);
    }

    #[test]
    fn steady_speed_is_where_the_simulation_settles() {
        let cfg = SimulatedMachine::default_machine();
        for (i, u) in [
            (0, 60.0),
            (0, -45.0),
            (1, 70.0),
            (1, -30.0),
            (2, 50.0),
            (0, 10.0),
        ] {
            let mut p = Plant::new(&cfg, Mode::Power, 3).unwrap();
            let mut cmd = [0.0; 3];
            cmd[i] = u;
            p.apply(cmd);
            // Spool, pump and cylinder lags settle within 1.5 s (to 0.04 %); compared at the pose
            // reached, since gravity and hence meter-out and the power limit depend on it.
            p.advance(1.5);
            let t = p.truth();
            let (v, expected) = (t.v[i], p.steady_speed(i, u, t.s));
            assert!(
                (v - expected).abs() <= 1e-3 * expected.abs().max(1e-3),
                "cylinder {i}, u = {u}: simulated {v}, static {expected}"
            );
        }
    }

    #[test]
    fn soil_resistance_slows_and_stalls_a_cylinder() {
        let cfg = SimulatedMachine::default_machine();
        let speed = |resist_kn: f64| {
            let mut p = Plant::new(&cfg, Mode::Normal, 3).unwrap();
            p.set_load(ExternalLoad {
                resist_n: [0.0, 1e3 * resist_kn, 0.0],
                payload_kg: None,
            });
            p.apply([0.0, 80.0, 0.0]);
            p.advance(1.0);
            (p.truth().v[1], p.truth().p_a[1])
        };
        let (free, p_free) = speed(0.0);
        let (soil, p_soil) = speed(150.0);
        let (near_relief, _) = speed(280.0);
        let (stall, _) = speed(1000.0);
        assert!(free > 0.05, "free arm speed {free}");
        // Post-compensated LS valves keep the flow whatever the load, until the inlet pressure
        // enters the stall band below relief (measured: 99 mm/s at 0 and 150 kN, 49 at 280).
        assert!(p_soil > p_free + 100.0, "{p_free} → {p_soil} bar");
        assert!((soil - free).abs() < 1e-6, "{free} → {soil}");
        assert!(
            (0.3 * free..0.7 * free).contains(&near_relief),
            "in the stall band: {near_relief}"
        );
        assert!(
            stall.abs() < 1e-3 * free,
            "a load beyond relief stalls: {stall}"
        );
    }

    #[test]
    fn nan_command_is_ignored() {
        let cfg = SimulatedMachine::default_machine();
        let mut p = Plant::new(&cfg, Mode::Normal, 1).unwrap();
        p.apply([f64::NAN, f64::INFINITY, -1e9]);
        assert_eq!(p.command(), [0.0, 0.0, -100.0]);
        p.advance(0.5);
        assert!(p.truth().s.iter().all(|x| x.is_finite()));
    }
}
