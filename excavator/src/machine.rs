//! Machine files: the machine description every process reads, and the simulator's parameters.
//!
//! A machine is described in `configs/machines/<name>.toml` ([`MachineDescription`]: geometry and
//! strokes, sensor ranges, the workspace and the command limits), which is all a stack needs to
//! run a real machine. The simulated plant also reads `<name>.sim.toml` ([`SimulatorParams`]:
//! masses, cylinders, hydraulics per mode, sensor noise, production tolerances); together they
//! are a [`SimulatedMachine`]. Parsing refuses unknown keys; validation refuses physically
//! meaningless values and names the offending key and file.

use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// Cylinder names, indexed boom = 0, arm = 1, bucket = 2 everywhere in this crate.
pub const CYLINDERS: [&str; 3] = ["boom", "arm", "bucket"];

/// Hydraulic operating mode of the machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Nominal engine speed and joystick curve (the golden-sample mode).
    #[default]
    Normal,
    /// Higher engine speed, more flow and a different joystick-to-flow curve.
    Power,
}

impl Mode {
    /// Lower-case name as used in machine and stack files.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Normal => "normal",
            Mode::Power => "power",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "normal" => Ok(Mode::Normal),
            "power" => Ok(Mode::Power),
            other => Err(format!("unknown mode `{other}` (expected normal or power)")),
        }
    }
}

/// Errors from loading or validating a machine file.
#[derive(Debug, Error)]
pub enum MachineError {
    /// The file could not be read.
    #[error("cannot read machine file {path}: {source}")]
    Io {
        /// Path that was read.
        path: String,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key, missing key or wrong type (the message names the key).
    #[error("machine file {origin}: {message}")]
    Parse {
        /// File name or other origin of the text.
        origin: String,
        /// Parser message including the key and position.
        message: String,
    },
    /// A value is out of its physical range.
    #[error("machine file {origin}: invalid `{key}`: {reason}")]
    Invalid {
        /// File name or other origin of the text.
        origin: String,
        /// Dotted key path, e.g. `cylinders.boom.area_a`.
        key: String,
        /// Why the value is refused.
        reason: String,
    },
}

/// Triangle joint: cylinder between two pins at distances a and b from the joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriangleCylinder {
    /// Pin distance a from the joint [m].
    pub a_m: f64,
    /// Pin distance b from the joint [m].
    pub b_m: f64,
    /// ψ = angle_sign·θ + angle_offset; ±1.
    pub angle_sign: f64,
    /// Constant part of ψ [deg].
    pub angle_offset_deg: f64,
    /// Fully retracted pin-to-pin length [m].
    pub stroke_min_m: f64,
    /// Fully extended pin-to-pin length [m].
    pub stroke_max_m: f64,
}

/// Bucket four-bar linkage in the arm frame (origin at the bucket pin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BucketLinkage {
    /// Bucket-cylinder base pin E on the arm [m].
    pub cylinder_base_m: [f64; 2],
    /// Rocker pivot F on the arm [m].
    pub rocker_pivot_m: [f64; 2],
    /// Rocker length |FH| [m].
    pub rocker_length_m: f64,
    /// Link length |HG| [m].
    pub link_length_m: f64,
    /// Bucket crank length |O3 G| [m].
    pub crank_length_m: f64,
    /// θ3 = angle(O3 G) + tip_offset [deg].
    pub tip_offset_deg: f64,
    /// Assembly branch of the rocker (±1).
    pub rocker_branch: i32,
    /// Assembly branch of the crank (±1).
    pub crank_branch: i32,
    /// Fully retracted length [m].
    pub stroke_min_m: f64,
    /// Fully extended length [m].
    pub stroke_max_m: f64,
}

/// Link lengths and cylinder attachment geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Boom foot to arm pin [m].
    pub boom_length_m: f64,
    /// Arm pin to bucket pin [m].
    pub arm_length_m: f64,
    /// Bucket pin to TCP [m].
    pub bucket_length_m: f64,
    /// Boom cylinder triangle.
    pub boom_cylinder: TriangleCylinder,
    /// Arm cylinder triangle.
    pub arm_cylinder: TriangleCylinder,
    /// Bucket four-bar.
    pub bucket_linkage: BucketLinkage,
}

/// Link masses and centres of mass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Masses {
    /// Boom mass [kg].
    pub boom_kg: f64,
    /// Arm mass [kg].
    pub arm_kg: f64,
    /// Bucket mass [kg].
    pub bucket_kg: f64,
    /// Boom centre of mass as a fraction of its length.
    pub boom_com: f64,
    /// Arm centre of mass as a fraction of its length.
    pub arm_com: f64,
    /// Bucket centre of mass as a fraction of its length.
    pub bucket_com: f64,
}

/// One hydraulic cylinder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderParams {
    /// Piston-side area [m²].
    pub area_a: f64,
    /// Rod-side area [m²] (smaller than `area_a`).
    pub area_b: f64,
    /// Meter-out flow at full opening and 100 bar outlet pressure [l/min].
    pub meter_out_lpm: f64,
}

/// The three cylinders.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cylinders {
    /// Boom cylinder(s).
    pub boom: CylinderParams,
    /// Arm cylinder.
    pub arm: CylinderParams,
    /// Bucket cylinder.
    pub bucket: CylinderParams,
}

impl Cylinders {
    /// Cylinder `i` (boom = 0, arm = 1, bucket = 2).
    pub fn get(&self, i: usize) -> &CylinderParams {
        match i {
            0 => &self.boom,
            1 => &self.arm,
            _ => &self.bucket,
        }
    }
}

/// Hydraulic parameters common to both modes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hydraulics {
    /// Spool overlap as a fraction of full spool travel.
    pub spool_overlap: f64,
    /// Exponent κ of the opening characteristic.
    pub opening_exponent: f64,
    /// Spool first-order time constant [s].
    pub spool_time_constant_s: f64,
    /// Spool rate limit [full strokes / s].
    pub spool_rate_limit: f64,
    /// Transport delay of the command [s].
    pub delay_s: f64,
    /// Pump displacement-control time constant [s].
    pub pump_time_constant_s: f64,
    /// Cylinder velocity lag (oil compressibility + inertia lumped into a first order) [s].
    /// Required unless the file has a `[capacitance]` table, which replaces it (then absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cylinder_time_constant_s: Option<f64>,
    /// LS margin Δp_m [bar].
    pub dp_margin_bar: f64,
    /// Relief pressure [bar].
    pub relief_bar: f64,
    /// Tank / meter-out back pressure [bar].
    pub back_pressure_bar: f64,
    /// Pressure band below relief over which a function stalls [bar].
    pub stall_band_bar: f64,
    /// Width of the valve's hysteresis band (solenoid and spool friction) in spool travel: the
    /// spool command only follows a reversal once it has moved this far. Absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spool_hysteresis: Option<f64>,
}

/// Oil compressibility: chamber pressures become states, the cylinder a mass on two oil springs.
/// Arrays are indexed boom, arm, bucket. Replaces `hydraulics.cylinder_time_constant_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Capacitance {
    /// Effective bulk modulus of oil, hoses and entrained air [bar].
    pub bulk_modulus_bar: f64,
    /// Oil volume between valve and piston side that the stroke does not sweep: hoses, pipes,
    /// the cylinder's dead volume [l].
    pub hose_volume_a_l: [f64; 3],
    /// The same on the rod side [l].
    pub hose_volume_b_l: [f64; 3],
}

/// Cylinder friction (seals and pins) as a force on each cylinder, indexed boom, arm, bucket:
/// F = sign(v)·(F_C + (F_S − F_C)·exp(−(v/v_S)²)) + b·v while sliding; a cylinder at rest
/// sticks until the hydraulic force exceeds F_S. Needs `[capacitance]` (a force balance).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// Coulomb (sliding) force F_C [kN].
    pub coulomb_kn: [f64; 3],
    /// Break-away (static) force F_S ≥ F_C [kN].
    pub stiction_kn: [f64; 3],
    /// Viscous coefficient b [kN per m/s].
    pub viscous_kn_s_per_m: [f64; 3],
    /// Stribeck velocity v_S: friction falls from F_S to F_C over this speed [m/s].
    pub stribeck_m_s: f64,
}

/// Parameters that differ between [`Mode::Normal`] and [`Mode::Power`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeParams {
    /// Engine speed [rpm].
    pub engine_rpm: f64,
    /// Pump displacement [cm³/rev].
    pub pump_displacement_cc: f64,
    /// Volumetric efficiency of the pump.
    pub volumetric_efficiency: f64,
    /// Hydraulic power limit [kW].
    pub power_limit_kw: f64,
    /// Joystick dead band (fraction of full deflection, < 1); for both directions unless
    /// `deadband_retract` is given, then for extending only.
    pub deadband: f64,
    /// Joystick dead band when retracting (boom down, arm out, bucket dump). Absent: `deadband`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadband_retract: Option<f64>,
    /// Spool command at the dead band edge.
    pub spool_start: f64,
    /// Exponent of the joystick-to-spool curve.
    pub curve_exponent: f64,
    /// Spool command at full deflection.
    pub k_max: f64,
    /// Section flow at full opening, extending (boom up, arm in, bucket curl) [l/min].
    pub extend_lpm: [f64; 3],
    /// Section flow at full opening, retracting [l/min].
    pub retract_lpm: [f64; 3],
}

impl ModeParams {
    /// Maximum pump flow V_p·n_e·η_v [l/min].
    pub fn pump_max_lpm(&self) -> f64 {
        self.pump_displacement_cc * self.engine_rpm * self.volumetric_efficiency / 1000.0
    }
}

/// Both modes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Modes {
    /// Normal mode.
    pub normal: ModeParams,
    /// Power mode.
    pub power: ModeParams,
}

/// What every process reads about the sensors (`[sensors]` of the machine description): which
/// readings are physically possible. The simulator's noise model is in [`SensorNoise`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// How far beyond its stroke ends a length reading is still plausible (sensor offset and
    /// mounting tolerance) [m].
    pub position_margin_m: f64,
    /// Measuring range of the pressure transducers [bar, gauge]; readings outside are faults.
    pub pressure_range_bar: [f64; 2],
    /// Fastest a cylinder can move [m/s]; a larger step between readings is a fault.
    pub max_speed_m_s: f64,
}

/// The simulator's sensor model (`[sensors]` of the simulator's parameters).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNoise {
    /// Position noise standard deviation [m].
    pub position_noise_m: f64,
    /// Position quantisation step [m] (0 = none).
    pub position_quantum_m: f64,
    /// Pressure noise standard deviation [bar].
    pub pressure_noise_bar: f64,
    /// Pressure quantisation step [bar] (0 = none).
    pub pressure_quantum_bar: f64,
}

/// Where the tool may go (`[workspace]` of the machine description), in the boom-foot frame
/// (x forward, z up) of [`crate::kinematics`]: the safety envelope's geometric part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    /// No cylinder is driven closer than this to either end of its stroke [m].
    pub stroke_margin_m: f64,
    /// The TCP stays above this height [m].
    pub ground_z_m: f64,
    /// The cab's box, x from..to [m]: the TCP and the bucket pin stay outside it.
    pub cab_x_m: [f64; 2],
    /// The cab's box, z from..to [m].
    pub cab_z_m: [f64; 2],
    /// The TCP stays closer than this to the boom foot, horizontally [m].
    pub reach_max_m: f64,
}

/// Limits on every command a process of the stack publishes (`[limits]` of the machine
/// description): the safety envelope's command part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandLimits {
    /// Largest |command| [% of full deflection], in (0, 100].
    pub command_max_percent: f64,
    /// Fastest change of a command [% per s].
    pub slew_max_percent_per_s: f64,
    /// After the run starts (and after the operator's enable returns), the command limit rises
    /// linearly from 0 to `command_max_percent` over this time [s]; 0 = at once.
    pub ramp_in_s: f64,
}

/// The machine description: what every process of a stack needs to know about the machine
/// (kinematics, strokes, sensor ranges, workspace, command limits), simulated or real.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineDescription {
    /// Machine name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Kinematic geometry and strokes.
    pub geometry: Geometry,
    /// Plausible sensor readings.
    pub sensors: SensorSpec,
    /// Where the tool may go.
    pub workspace: Workspace,
    /// Limits on the commands.
    pub limits: CommandLimits,
}

/// The simulator's parameters of one machine: what only the simulated plant needs (masses,
/// cylinders, hydraulics per mode, sensor noise, production tolerances, optional dynamics).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorParams {
    /// `name` of the machine description these parameters simulate.
    pub machine: String,
    /// Link masses.
    pub masses: Masses,
    /// Cylinder areas and meter-out coefficients.
    pub cylinders: Cylinders,
    /// Hydraulics common to both modes.
    pub hydraulics: Hydraulics,
    /// Mode-specific hydraulics.
    pub modes: Modes,
    /// Sensor noise and quantisation.
    pub sensors: SensorNoise,
    /// Per-run randomisation.
    pub randomisation: Randomisation,
    /// Oil compressibility; absent: the lumped velocity lag of `hydraulics`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capacitance: Option<Capacitance>,
    /// Cylinder friction; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<Friction>,
}

/// A simulated machine: its description and the simulator's parameters, checked together.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulatedMachine {
    /// What every process reads.
    pub description: MachineDescription,
    /// What only the simulator reads.
    pub params: SimulatorParams,
}

/// Per-run randomisation ranges (production tolerances), drawn once per plant from its seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Randomisation {
    /// ± relative section flow gain.
    pub gain_rel: f64,
    /// ± absolute joystick dead band.
    pub deadband_abs: f64,
    /// ± relative spool time constant.
    pub time_constant_rel: f64,
    /// Payload range in the bucket [kg].
    pub payload_kg: [f64; 2],
}

/// Largest magnitude of any value of a machine file: far beyond every physical value of the
/// file (≤ 10⁴ in its units), small enough that the plant's products of them stay finite.
const MAX_MAGNITUDE: f64 = 1e6;
/// Smallest value of a quantity that must be > 0: the plant divides by areas, time constants
/// and flows, and a subnormal or tiny one overflows to infinity.
const MIN_POSITIVE: f64 = 1e-6;

/// Collects the first validation failure with its key path.
struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    fn err(&self, key: &str, reason: impl Into<String>) -> MachineError {
        MachineError::Invalid {
            origin: self.origin.to_string(),
            key: key.to_string(),
            reason: reason.into(),
        }
    }
    fn finite(&self, key: &str, v: f64) -> Result<(), MachineError> {
        if !v.is_finite() {
            Err(self.err(key, format!("must be a finite number, got {v}")))
        } else if v.abs() > MAX_MAGNITUDE {
            Err(self.err(
                key,
                format!("must be at most {MAX_MAGNITUDE:e} in magnitude, got {v}"),
            ))
        } else {
            Ok(())
        }
    }
    fn positive(&self, key: &str, v: f64) -> Result<(), MachineError> {
        self.finite(key, v)?;
        if v >= MIN_POSITIVE {
            Ok(())
        } else {
            Err(self.err(key, format!("must be ≥ {MIN_POSITIVE:e} (> 0), got {v}")))
        }
    }
    /// 0 (none), or a value that [`Checker::positive`] accepts.
    fn zero_or_positive(&self, key: &str, v: f64) -> Result<(), MachineError> {
        if v == 0.0 {
            Ok(())
        } else {
            self.positive(key, v)
        }
    }
    fn non_negative(&self, key: &str, v: f64) -> Result<(), MachineError> {
        self.finite(key, v)?;
        if v >= 0.0 {
            Ok(())
        } else {
            Err(self.err(key, format!("must be >= 0, got {v}")))
        }
    }
    /// `lo <= v < hi`.
    fn in_range(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<(), MachineError> {
        self.finite(key, v)?;
        if v >= lo && v < hi {
            Ok(())
        } else {
            Err(self.err(key, format!("must be in [{lo}, {hi}), got {v}")))
        }
    }
    fn sign(&self, key: &str, v: f64) -> Result<(), MachineError> {
        if v == 1.0 || v == -1.0 {
            Ok(())
        } else {
            Err(self.err(key, format!("must be 1 or -1, got {v}")))
        }
    }
}

/// The shipped default machine description.
const DEFAULT_DESCRIPTION: &str = include_str!("../../configs/machines/xcav11.toml");
/// The simulator's parameters of the shipped default machine.
const DEFAULT_SIMULATOR: &str = include_str!("../../configs/machines/xcav11.sim.toml");

fn parse<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T, MachineError> {
    toml::from_str(text).map_err(|e| MachineError::Parse {
        origin: origin.to_string(),
        message: e.to_string(),
    })
}

fn read(path: &Path) -> Result<String, MachineError> {
    std::fs::read_to_string(path).map_err(|source| MachineError::Io {
        path: path.display().to_string(),
        source,
    })
}

impl MachineDescription {
    /// Parse and validate a machine description; `origin` (usually the file name) is used in
    /// errors.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, MachineError> {
        let d: MachineDescription = parse(s, origin)?;
        d.validate(origin)?;
        Ok(d)
    }

    /// Read, parse and validate a machine description.
    pub fn load(path: &Path) -> Result<Self, MachineError> {
        Self::from_toml_str(&read(path)?, &path.display().to_string())
    }

    /// The shipped `configs/machines/xcav11.toml`.
    pub fn default_machine() -> Self {
        match Self::from_toml_str(DEFAULT_DESCRIPTION, "configs/machines/xcav11.toml") {
            Ok(d) => d,
            // The shipped file is checked by the unit tests; failing here is a build defect.
            Err(e) => panic!("shipped machine description is invalid: {e}"),
        }
    }

    /// Check every value; the error names the first offending key.
    pub fn validate(&self, origin: &str) -> Result<(), MachineError> {
        let c = Checker { origin };
        if self.name.trim().is_empty() {
            return Err(c.err("name", "must not be empty"));
        }
        let g = &self.geometry;
        c.positive("geometry.boom_length_m", g.boom_length_m)?;
        c.positive("geometry.arm_length_m", g.arm_length_m)?;
        c.positive("geometry.bucket_length_m", g.bucket_length_m)?;
        for (name, t) in [
            ("geometry.boom_cylinder", &g.boom_cylinder),
            ("geometry.arm_cylinder", &g.arm_cylinder),
        ] {
            c.positive(&format!("{name}.a_m"), t.a_m)?;
            c.positive(&format!("{name}.b_m"), t.b_m)?;
            c.sign(&format!("{name}.angle_sign"), t.angle_sign)?;
            c.finite(&format!("{name}.angle_offset_deg"), t.angle_offset_deg)?;
            c.positive(&format!("{name}.stroke_min_m"), t.stroke_min_m)?;
            c.positive(&format!("{name}.stroke_max_m"), t.stroke_max_m)?;
            if t.stroke_max_m <= t.stroke_min_m {
                return Err(c.err(
                    &format!("{name}.stroke_max_m"),
                    format!("must exceed stroke_min_m ({})", t.stroke_min_m),
                ));
            }
            // Triangle inequality: both stroke ends must be realisable lengths.
            let (lo, hi) = ((t.a_m - t.b_m).abs(), t.a_m + t.b_m);
            if t.stroke_min_m <= lo || t.stroke_max_m >= hi {
                return Err(c.err(
                    &format!("{name}.stroke_min_m"),
                    format!("strokes must lie strictly inside ({lo:.3}, {hi:.3}) m for pins a, b"),
                ));
            }
        }
        let b = &g.bucket_linkage;
        let k = "geometry.bucket_linkage";
        for (i, v) in b.cylinder_base_m.iter().enumerate() {
            c.finite(&format!("{k}.cylinder_base_m[{i}]"), *v)?;
        }
        for (i, v) in b.rocker_pivot_m.iter().enumerate() {
            c.finite(&format!("{k}.rocker_pivot_m[{i}]"), *v)?;
        }
        c.positive(&format!("{k}.rocker_length_m"), b.rocker_length_m)?;
        c.positive(&format!("{k}.link_length_m"), b.link_length_m)?;
        c.positive(&format!("{k}.crank_length_m"), b.crank_length_m)?;
        c.finite(&format!("{k}.tip_offset_deg"), b.tip_offset_deg)?;
        c.sign(&format!("{k}.rocker_branch"), b.rocker_branch as f64)?;
        c.sign(&format!("{k}.crank_branch"), b.crank_branch as f64)?;
        c.positive(&format!("{k}.stroke_min_m"), b.stroke_min_m)?;
        c.positive(&format!("{k}.stroke_max_m"), b.stroke_max_m)?;
        if b.stroke_max_m <= b.stroke_min_m {
            return Err(c.err(
                &format!("{k}.stroke_max_m"),
                format!("must exceed stroke_min_m ({})", b.stroke_min_m),
            ));
        }
        // The four-bar must assemble, monotonically and away from toggle, over the whole stroke.
        crate::kinematics::check_linkage(b).map_err(|reason| c.err(k, reason))?;

        let s = &self.sensors;
        c.non_negative("sensors.position_margin_m", s.position_margin_m)?;
        c.positive("sensors.max_speed_m_s", s.max_speed_m_s)?;
        c.finite("sensors.pressure_range_bar[0]", s.pressure_range_bar[0])?;
        c.finite("sensors.pressure_range_bar[1]", s.pressure_range_bar[1])?;
        if s.pressure_range_bar[1] <= s.pressure_range_bar[0] {
            return Err(c.err(
                "sensors.pressure_range_bar",
                "the upper end must exceed the lower one",
            ));
        }

        let w = &self.workspace;
        let shortest = [
            g.boom_cylinder.stroke_max_m - g.boom_cylinder.stroke_min_m,
            g.arm_cylinder.stroke_max_m - g.arm_cylinder.stroke_min_m,
            b.stroke_max_m - b.stroke_min_m,
        ]
        .into_iter()
        .fold(f64::INFINITY, f64::min);
        c.in_range(
            "workspace.stroke_margin_m",
            w.stroke_margin_m,
            0.0,
            0.25 * shortest,
        )?;
        c.finite("workspace.ground_z_m", w.ground_z_m)?;
        for (key, r) in [
            ("workspace.cab_x_m", w.cab_x_m),
            ("workspace.cab_z_m", w.cab_z_m),
        ] {
            c.finite(&format!("{key}[0]"), r[0])?;
            c.finite(&format!("{key}[1]"), r[1])?;
            if r[1] <= r[0] {
                return Err(c.err(key, "the upper end must exceed the lower one"));
            }
        }
        c.positive("workspace.reach_max_m", w.reach_max_m)?;

        let l = &self.limits;
        c.in_range(
            "limits.command_max_percent",
            l.command_max_percent,
            MIN_POSITIVE,
            100.0 + 1e-9,
        )?;
        c.positive("limits.slew_max_percent_per_s", l.slew_max_percent_per_s)?;
        c.in_range("limits.ramp_in_s", l.ramp_in_s, 0.0, 60.0 + 1e-9)?;
        Ok(())
    }
}

impl SimulatorParams {
    /// Parse a simulator parameters file (validated with its description by
    /// [`SimulatedMachine::new`]).
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, MachineError> {
        parse(s, origin)
    }

    /// Parameters of one mode.
    pub fn mode(&self, mode: Mode) -> &ModeParams {
        match mode {
            Mode::Normal => &self.modes.normal,
            Mode::Power => &self.modes.power,
        }
    }
}

impl SimulatedMachine {
    /// A simulated machine from its validated description and its simulator parameters, which
    /// are checked here; `origin` names the parameters' file in errors.
    pub fn new(
        description: MachineDescription,
        params: SimulatorParams,
        origin: &str,
    ) -> Result<Self, MachineError> {
        let m = SimulatedMachine {
            description,
            params,
        };
        m.validate(origin)?;
        Ok(m)
    }

    /// Parse both files' texts and check them together.
    pub fn from_toml_strs(
        description: &str,
        description_origin: &str,
        params: &str,
        params_origin: &str,
    ) -> Result<Self, MachineError> {
        let d = MachineDescription::from_toml_str(description, description_origin)?;
        let p = SimulatorParams::from_toml_str(params, params_origin)?;
        // Name both files: a mismatch between them may be in either.
        Self::new(
            d,
            p,
            &format!("{params_origin} (with {description_origin})"),
        )
    }

    /// Read a machine description and the simulator's parameters of that machine.
    pub fn load(description: &Path, params: &Path) -> Result<Self, MachineError> {
        let d = MachineDescription::load(description)?;
        let origin = params.display().to_string();
        let p = SimulatorParams::from_toml_str(&read(params)?, &origin)?;
        // Name both files: a mismatch between them may be in either.
        Self::new(d, p, &format!("{origin} (with {})", description.display()))
    }

    /// The shipped xcav11 (`configs/machines/xcav11.toml` and `xcav11.sim.toml`).
    pub fn default_machine() -> Self {
        match Self::from_toml_strs(
            DEFAULT_DESCRIPTION,
            "configs/machines/xcav11.toml",
            DEFAULT_SIMULATOR,
            "configs/machines/xcav11.sim.toml",
        ) {
            Ok(m) => m,
            // The shipped files are checked by the unit tests; failing here is a build defect.
            Err(e) => panic!("shipped machine files are invalid: {e}"),
        }
    }

    /// Parameters of one mode.
    pub fn mode(&self, mode: Mode) -> &ModeParams {
        self.params.mode(mode)
    }

    /// Check the description and the simulator's parameters, and that they belong together;
    /// the error names the first offending key (of the parameters' file `origin`, unless the
    /// description is at fault).
    pub fn validate(&self, origin: &str) -> Result<(), MachineError> {
        let name = self.description.name.clone();
        self.description.validate(&name)?;
        let c = Checker { origin };
        if self.params.machine != self.description.name {
            return Err(c.err(
                "machine",
                format!(
                    "these parameters simulate `{}`, but the machine description is `{}`",
                    self.params.machine, self.description.name
                ),
            ));
        }
        let p = &self.params;
        let m = &p.masses;
        c.non_negative("masses.boom_kg", m.boom_kg)?;
        c.non_negative("masses.arm_kg", m.arm_kg)?;
        c.non_negative("masses.bucket_kg", m.bucket_kg)?;
        c.in_range("masses.boom_com", m.boom_com, 0.0, 1.0 + 1e-12)?;
        c.in_range("masses.arm_com", m.arm_com, 0.0, 1.0 + 1e-12)?;
        c.in_range("masses.bucket_com", m.bucket_com, 0.0, 1.0 + 1e-12)?;

        for (i, name) in CYLINDERS.iter().enumerate() {
            let cy = p.cylinders.get(i);
            let key = format!("cylinders.{name}");
            c.positive(&format!("{key}.area_a"), cy.area_a)?;
            c.positive(&format!("{key}.area_b"), cy.area_b)?;
            if cy.area_b >= cy.area_a {
                return Err(c.err(
                    &format!("{key}.area_b"),
                    format!("rod-side area must be smaller than area_a ({})", cy.area_a),
                ));
            }
            c.non_negative(&format!("{key}.meter_out_lpm"), cy.meter_out_lpm)?;
        }

        let h = &p.hydraulics;
        c.in_range("hydraulics.spool_overlap", h.spool_overlap, 0.0, 1.0)?;
        c.positive("hydraulics.opening_exponent", h.opening_exponent)?;
        c.positive("hydraulics.spool_time_constant_s", h.spool_time_constant_s)?;
        c.positive("hydraulics.spool_rate_limit", h.spool_rate_limit)?;
        c.in_range("hydraulics.delay_s", h.delay_s, 0.0, 2.0)?;
        c.positive("hydraulics.pump_time_constant_s", h.pump_time_constant_s)?;
        match (h.cylinder_time_constant_s, &p.capacitance) {
            (Some(tau), None) => c.positive("hydraulics.cylinder_time_constant_s", tau)?,
            (None, None) => {
                return Err(c.err(
                    "hydraulics.cylinder_time_constant_s",
                    "missing: give it, or a [capacitance] table that models the cylinder dynamics",
                ))
            }
            (Some(_), Some(_)) => {
                return Err(c.err(
                    "hydraulics.cylinder_time_constant_s",
                    "the [capacitance] table replaces the lumped lag; remove one of them",
                ))
            }
            (None, Some(_)) => {}
        }
        c.positive("hydraulics.dp_margin_bar", h.dp_margin_bar)?;
        c.positive("hydraulics.relief_bar", h.relief_bar)?;
        c.non_negative("hydraulics.back_pressure_bar", h.back_pressure_bar)?;
        c.positive("hydraulics.stall_band_bar", h.stall_band_bar)?;
        if h.relief_bar <= h.dp_margin_bar + h.stall_band_bar {
            return Err(c.err(
                "hydraulics.relief_bar",
                "must exceed dp_margin_bar + stall_band_bar",
            ));
        }
        if let Some(band) = h.spool_hysteresis {
            c.non_negative("hydraulics.spool_hysteresis", band)?;
            if band >= 2.0 * h.spool_overlap {
                return Err(c.err(
                    "hydraulics.spool_hysteresis",
                    format!(
                        "must stay below twice spool_overlap ({}), or a released joystick leaves the valve open",
                        h.spool_overlap
                    ),
                ));
            }
        }
        if h.back_pressure_bar >= h.relief_bar {
            return Err(c.err("hydraulics.back_pressure_bar", "must be below relief_bar"));
        }
        p.validate_dynamics(&c)?;

        for (mname, mp) in [("normal", &p.modes.normal), ("power", &p.modes.power)] {
            let key = format!("modes.{mname}");
            c.positive(&format!("{key}.engine_rpm"), mp.engine_rpm)?;
            c.positive(
                &format!("{key}.pump_displacement_cc"),
                mp.pump_displacement_cc,
            )?;
            c.in_range(
                &format!("{key}.volumetric_efficiency"),
                mp.volumetric_efficiency,
                1e-3,
                1.0 + 1e-12,
            )?;
            c.positive(&format!("{key}.power_limit_kw"), mp.power_limit_kw)?;
            c.in_range(&format!("{key}.deadband"), mp.deadband, 0.0, 1.0)?;
            if let Some(d) = mp.deadband_retract {
                c.in_range(&format!("{key}.deadband_retract"), d, 0.0, 1.0)?;
                if d + p.randomisation.deadband_abs.abs() >= 1.0 {
                    return Err(c.err(
                        &format!("{key}.deadband_retract"),
                        "dead band plus randomisation.deadband_abs must stay below 1",
                    ));
                }
            }
            c.positive(&format!("{key}.curve_exponent"), mp.curve_exponent)?;
            c.in_range(&format!("{key}.k_max"), mp.k_max, 1e-6, 1.0 + 1e-12)?;
            c.in_range(&format!("{key}.spool_start"), mp.spool_start, 0.0, mp.k_max)?;
            for i in 0..3 {
                c.positive(&format!("{key}.extend_lpm[{i}]"), mp.extend_lpm[i])?;
                c.positive(&format!("{key}.retract_lpm[{i}]"), mp.retract_lpm[i])?;
            }
            if mp.deadband + p.randomisation.deadband_abs.abs() >= 1.0 {
                return Err(c.err(
                    &format!("{key}.deadband"),
                    "dead band plus randomisation.deadband_abs must stay below 1",
                ));
            }
        }

        let s = &p.sensors;
        c.non_negative("sensors.position_noise_m", s.position_noise_m)?;
        c.zero_or_positive("sensors.position_quantum_m", s.position_quantum_m)?;
        c.non_negative("sensors.pressure_noise_bar", s.pressure_noise_bar)?;
        c.zero_or_positive("sensors.pressure_quantum_bar", s.pressure_quantum_bar)?;
        let range = self.description.sensors.pressure_range_bar;
        if range[1] <= p.hydraulics.relief_bar {
            return Err(c.err(
                "hydraulics.relief_bar",
                format!(
                    "must stay below the description's sensors.pressure_range_bar ({}), or readings at relief are faults",
                    range[1]
                ),
            ));
        }

        let r = &p.randomisation;
        c.in_range("randomisation.gain_rel", r.gain_rel, 0.0, 0.5)?;
        c.in_range("randomisation.deadband_abs", r.deadband_abs, 0.0, 0.5)?;
        c.in_range(
            "randomisation.time_constant_rel",
            r.time_constant_rel,
            0.0,
            0.9,
        )?;
        c.non_negative("randomisation.payload_kg[0]", r.payload_kg[0])?;
        c.non_negative("randomisation.payload_kg[1]", r.payload_kg[1])?;
        if r.payload_kg[1] < r.payload_kg[0] {
            return Err(c.err("randomisation.payload_kg", "upper bound below lower bound"));
        }
        Ok(())
    }
}

impl SimulatorParams {
    /// The optional `[capacitance]` and `[friction]` tables.
    fn validate_dynamics(&self, c: &Checker) -> Result<(), MachineError> {
        if let Some(cap) = &self.capacitance {
            c.positive("capacitance.bulk_modulus_bar", cap.bulk_modulus_bar)?;
            for i in 0..3 {
                // Hoses are never empty: a zero volume at the stroke end would be infinitely stiff.
                c.positive(
                    &format!("capacitance.hose_volume_a_l[{i}]"),
                    cap.hose_volume_a_l[i],
                )?;
                c.positive(
                    &format!("capacitance.hose_volume_b_l[{i}]"),
                    cap.hose_volume_b_l[i],
                )?;
            }
        }
        if let Some(f) = &self.friction {
            if self.capacitance.is_none() {
                return Err(c.err(
                    "friction",
                    "needs a [capacitance] table: friction acts in the cylinder force balance",
                ));
            }
            for i in 0..3 {
                c.non_negative(&format!("friction.coulomb_kn[{i}]"), f.coulomb_kn[i])?;
                c.non_negative(&format!("friction.stiction_kn[{i}]"), f.stiction_kn[i])?;
                c.non_negative(
                    &format!("friction.viscous_kn_s_per_m[{i}]"),
                    f.viscous_kn_s_per_m[i],
                )?;
                if f.stiction_kn[i] < f.coulomb_kn[i] {
                    return Err(c.err(
                        &format!("friction.stiction_kn[{i}]"),
                        format!(
                            "break-away force must be at least the Coulomb force ({} kN)",
                            f.coulomb_kn[i]
                        ),
                    ));
                }
            }
            c.positive("friction.stribeck_m_s", f.stribeck_m_s)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default machine with `replace` replaced by `by` in the description, or (where the
    /// description does not have it) in the simulator's parameters.
    fn with(replace: &str, by: &str) -> Result<SimulatedMachine, MachineError> {
        let (mut d, mut p) = (
            DEFAULT_DESCRIPTION.to_string(),
            DEFAULT_SIMULATOR.to_string(),
        );
        if d.contains(replace) {
            d = d.replacen(replace, by, 1);
        } else {
            assert!(p.contains(replace), "replacement `{replace}` not found");
            p = p.replacen(replace, by, 1);
        }
        SimulatedMachine::from_toml_strs(&d, "test.toml", &p, "test.sim.toml")
    }

    fn key_of(e: MachineError) -> String {
        match e {
            MachineError::Invalid { key, .. } => key,
            other => panic!("expected Invalid, got {other}"),
        }
    }

    #[test]
    fn shipped_machine_parses() {
        let cfg = SimulatedMachine::default_machine();
        assert_eq!(cfg.description.name, "xcav11");
        assert!((cfg.params.modes.normal.pump_max_lpm() - 153.9).abs() < 0.1);
        assert!(cfg.params.modes.power.pump_max_lpm() > cfg.params.modes.normal.pump_max_lpm());
    }

    #[test]
    fn unknown_key_is_named() {
        let e = with("[masses]\n", "[masses]\nboom_kgs = 3.0\n").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("boom_kgs"), "{msg}");
        assert!(msg.contains("test.sim.toml"), "{msg}");
    }

    #[test]
    fn negative_area_is_named() {
        let e = with("area_a = 0.0104", "area_a = -0.0104").unwrap_err();
        assert_eq!(key_of(e), "cylinders.arm.area_a");
    }

    #[test]
    fn rod_area_larger_than_piston_is_refused() {
        let e = with("area_b = 0.0038", "area_b = 0.0090").unwrap_err();
        assert_eq!(key_of(e), "cylinders.bucket.area_b");
    }

    #[test]
    fn deadband_of_one_is_refused() {
        let e = with("deadband = 0.12", "deadband = 1.0").unwrap_err();
        assert_eq!(key_of(e), "modes.power.deadband");
    }

    #[test]
    fn nan_is_refused() {
        let e = with("relief_bar = 280.0", "relief_bar = nan").unwrap_err();
        assert_eq!(key_of(e), "hydraulics.relief_bar");
        let e = with("boom_kg = 900.0", "boom_kg = inf").unwrap_err();
        assert_eq!(key_of(e), "masses.boom_kg");
    }

    /// Fuzz finding (`machine_mutations`): finite extremes passed validation and made the
    /// plant's pressures or measured lengths infinite within 50 ms.
    #[test]
    fn huge_and_tiny_values_are_refused() {
        let e = with("boom_kg = 900.0", "boom_kg = 1e308").unwrap_err();
        assert_eq!(key_of(e), "masses.boom_kg");
        let e = with("area_a = 0.0104", "area_a = 1e-320").unwrap_err();
        assert_eq!(key_of(e), "cylinders.arm.area_a");
        let e = with("position_quantum_m = 0.0001", "position_quantum_m = 1e-320").unwrap_err();
        assert_eq!(key_of(e), "sensors.position_quantum_m");
        // 0 still means no quantisation.
        with("position_quantum_m = 0.0001", "position_quantum_m = 0.0").unwrap();
    }

    #[test]
    fn missing_key_is_named() {
        let e = with("relief_bar = 280.0\n", "").unwrap_err();
        assert!(e.to_string().contains("relief_bar"), "{e}");
    }

    #[test]
    fn impossible_stroke_is_refused() {
        let e = with("stroke_max_m = 2.56", "stroke_max_m = 2.90").unwrap_err();
        assert_eq!(key_of(e), "geometry.boom_cylinder.stroke_min_m");
        let e = with("stroke_max_m = 2.12", "stroke_max_m = 2.40").unwrap_err();
        assert_eq!(key_of(e), "geometry.bucket_linkage");
    }

    const XCAV14: &str = include_str!("../../configs/machines/xcav14.toml");
    const XCAV14_SIM: &str = include_str!("../../configs/machines/xcav14.sim.toml");

    fn with14(replace: &str, by: &str) -> Result<SimulatedMachine, MachineError> {
        let text = XCAV14_SIM.replacen(replace, by, 1);
        assert_ne!(text, XCAV14_SIM, "replacement `{replace}` not found");
        SimulatedMachine::from_toml_strs(XCAV14, "xcav14.toml", &text, "test.sim.toml")
    }

    #[test]
    fn optional_dynamics_are_validated_by_key() {
        SimulatedMachine::from_toml_strs(XCAV14, "xcav14.toml", XCAV14_SIM, "xcav14.sim.toml")
            .unwrap();
        let e = with14("bulk_modulus_bar = 8000.0", "bulk_modulus_bar = 0.0").unwrap_err();
        assert_eq!(key_of(e), "capacitance.bulk_modulus_bar");
        let e = with14("hose_volume_b_l = [2.5,", "hose_volume_b_l = [0.0,").unwrap_err();
        assert_eq!(key_of(e), "capacitance.hose_volume_b_l[0]");
        let e = with14("stiction_kn = [7.5,", "stiction_kn = [4.0,").unwrap_err();
        assert_eq!(key_of(e), "friction.stiction_kn[0]");
        let e = with14("stribeck_m_s = 0.01", "stribeck_m_s = nan").unwrap_err();
        assert_eq!(key_of(e), "friction.stribeck_m_s");
        let e = with14("viscous_kn_s_per_m = [30.0,", "viscous_kn_s_per_m = [-1.0,").unwrap_err();
        assert_eq!(key_of(e), "friction.viscous_kn_s_per_m[0]");
        let e = with14("spool_hysteresis = 0.04", "spool_hysteresis = 0.3").unwrap_err();
        assert_eq!(key_of(e), "hydraulics.spool_hysteresis");
        let e = with14("deadband_retract = 0.10", "deadband_retract = 0.99").unwrap_err();
        assert_eq!(key_of(e), "modes.normal.deadband_retract");
    }

    #[test]
    fn lag_and_capacitance_exclude_each_other() {
        // Both: the lag would be silently ignored.
        let e = with14(
            "dp_margin_bar = 22.0",
            "dp_margin_bar = 22.0\ncylinder_time_constant_s = 0.04",
        )
        .unwrap_err();
        assert_eq!(key_of(e), "hydraulics.cylinder_time_constant_s");
        // Neither: no cylinder model.
        let e = with("cylinder_time_constant_s = 0.04", "").unwrap_err();
        assert_eq!(key_of(e), "hydraulics.cylinder_time_constant_s");
        // Friction needs the force balance of the capacitance model.
        let e = with(
            "# The sensor model",
            "[friction]\ncoulomb_kn = [1.0, 1.0, 1.0]\nstiction_kn = [1.0, 1.0, 1.0]\n\
             viscous_kn_s_per_m = [0.0, 0.0, 0.0]\nstribeck_m_s = 0.01\n\n# The sensor model",
        )
        .unwrap_err();
        assert_eq!(key_of(e), "friction");
    }

    /// A machine description alone is a whole machine for every process but the simulator.
    #[test]
    fn a_description_loads_without_simulator_parameters() {
        let d = MachineDescription::from_toml_str(DEFAULT_DESCRIPTION, "xcav11.toml").unwrap();
        assert_eq!(d, MachineDescription::default_machine());
        assert_eq!(d.geometry.boom_cylinder.stroke_max_m, 2.56);
        // A simulator key in a description is refused, naming it and the file.
        let e = MachineDescription::from_toml_str(
            &DEFAULT_DESCRIPTION.replacen(
                "[sensors]\n",
                "[sensors]\nposition_noise_m = 0.001\n",
                1,
            ),
            "hw.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("position_noise_m") && e.contains("hw.toml"),
            "{e}"
        );
        let e = MachineDescription::from_toml_str(
            &format!("{DEFAULT_DESCRIPTION}\n[masses]\nboom_kg = 900.0\n"),
            "hw.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("masses") && e.contains("hw.toml"), "{e}");
    }

    #[test]
    fn parameters_of_another_machine_are_refused() {
        let e = with("machine = \"xcav11\"", "machine = \"xcav12\"").unwrap_err();
        let msg = e.to_string();
        assert_eq!(key_of(e), "machine");
        assert!(
            msg.contains("test.sim.toml") && msg.contains("test.toml"),
            "{msg}"
        );
        // The relief pressure must stay inside the description's transducer range.
        let e = with(
            "pressure_range_bar = [-10.0, 400.0]",
            "pressure_range_bar = [-10.0, 250.0]",
        )
        .unwrap_err();
        assert_eq!(key_of(e), "hydraulics.relief_bar");
    }

    #[test]
    fn workspace_and_limits_are_validated_by_key() {
        for (a, b, key) in [
            (
                "stroke_margin_m = 0.01",
                "stroke_margin_m = -0.01",
                "workspace.stroke_margin_m",
            ),
            (
                "stroke_margin_m = 0.01",
                "stroke_margin_m = 0.5",
                "workspace.stroke_margin_m",
            ),
            (
                "ground_z_m = -7.0",
                "ground_z_m = nan",
                "workspace.ground_z_m",
            ),
            (
                "cab_x_m = [-3.0, -0.5]",
                "cab_x_m = [-0.5, -3.0]",
                "workspace.cab_x_m",
            ),
            (
                "cab_z_m = [-1.5, 2.0]",
                "cab_z_m = [-1.5, inf]",
                "workspace.cab_z_m[1]",
            ),
            (
                "reach_max_m = 8.2",
                "reach_max_m = 0.0",
                "workspace.reach_max_m",
            ),
            (
                "command_max_percent = 100.0",
                "command_max_percent = 120.0",
                "limits.command_max_percent",
            ),
            (
                "command_max_percent = 100.0",
                "command_max_percent = 0.0",
                "limits.command_max_percent",
            ),
            (
                "slew_max_percent_per_s = 20000.0",
                "slew_max_percent_per_s = 0.0",
                "limits.slew_max_percent_per_s",
            ),
            ("ramp_in_s = 0.0", "ramp_in_s = -1.0", "limits.ramp_in_s"),
        ] {
            assert_eq!(key_of(with(a, b).unwrap_err()), key, "{b}");
        }
    }

    /// The shipped descriptions: each parses, and every value's line says its unit in brackets
    /// in a comment (`# [m] ...`), the unit its key's suffix names (what a user bringing up
    /// hardware reads to fill them in).
    #[test]
    fn every_description_value_is_commented_with_its_unit() {
        let files = [
            ("xcav11.toml", DEFAULT_DESCRIPTION),
            (
                "xcav12.toml",
                include_str!("../../configs/machines/xcav12.toml"),
            ),
            ("xcav14.toml", XCAV14),
        ];
        // Key suffix → the unit its comment must start with.
        let units = [
            ("_percent_per_s", "[%/s"),
            ("_percent", "[%"),
            ("_m_s", "[m/s"),
            ("_deg", "[deg"),
            ("_bar", "[bar"),
            ("_m", "[m"),
            ("_s", "[s"),
            ("_sign", "[1 or -1"),
            ("_branch", "[1 or -1"),
        ];
        for (file, text) in files {
            MachineDescription::from_toml_str(text, file).unwrap();
            let mut values = 0;
            for line in text.lines().map(str::trim) {
                let Some((key, rest)) = line.split_once('=') else {
                    continue;
                };
                let key = key.trim();
                if line.starts_with('#') || key == "name" || key == "description" {
                    continue;
                }
                values += 1;
                let comment = rest.split_once('#').map(|(_, c)| c.trim());
                let unit = units.iter().find(|(suffix, _)| key.ends_with(suffix));
                let (Some(comment), Some((_, unit))) = (comment, unit) else {
                    panic!("{file}: `{key}` has no unit suffix or no comment");
                };
                assert!(
                    comment.starts_with(unit),
                    "{file}: `{key}`: comment `{comment}` does not start with {unit}"
                );
                assert!(
                    comment.len() > unit.len() + 5,
                    "{file}: `{key}` has a unit but no explanation"
                );
            }
            // Every field of the description (the parser requires each).
            assert_eq!(values, 3 + 6 + 6 + 10 + 3 + 5 + 3, "{file}");
        }
    }

    #[test]
    fn mode_round_trips() {
        assert_eq!("power".parse::<Mode>(), Ok(Mode::Power));
        assert!("turbo".parse::<Mode>().is_err());
        #[derive(Deserialize)]
        struct W {
            m: Mode,
        }
        let w: W = toml::from_str("m = \"normal\"").unwrap();
        assert_eq!(w.m, Mode::Normal);
    }
}
