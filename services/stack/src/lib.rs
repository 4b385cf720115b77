//! The xcav stack file.
//!
//! One TOML file describes a whole run: the clock, the plant (machine file, mode), the task, the
//! controllers' model files, the learner, an optional exciter, the recording and the processes to
//! start. Every process of a stack reads the same (resolved) file and takes its own section, so
//! there is one source of truth and the launcher can validate everything before starting anything.
//! Unknown keys are refused; errors name the file and the field.

#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use excavator::{ExcitationConfig, MachineDescription, Mode, SimulatedMachine, TaskConfig};
pub use lomonet::RlsConfig;
pub use xcav_runtime::{PlantSettings, RealtimeSettings, SchedPolicy, TaskSettings, WaitStrategy};

/// The embedded default stack: leveling in power mode with online learning, realtime.
pub const DEFAULT_STACK: &str = include_str!("../../../configs/leveling.toml");
/// The embedded golden-sample collection stack (normal mode, excitation, lockstep).
pub const COLLECT_STACK: &str = include_str!("../../../configs/collect.toml");

/// Errors reading or checking a stack file.
#[derive(Debug, thiserror::Error)]
pub enum StackError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// The stack file.
        file: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML did not parse into a stack (unknown field, wrong type, ...).
    #[error("{file}: {message}")]
    Parse {
        /// The stack file.
        file: String,
        /// The TOML error, which names the field and line.
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{file}: field `{field}`: {reason}")]
    Invalid {
        /// The stack file.
        file: String,
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The machine description or the simulator's parameters the stack names did not load.
    #[error("field `{field}`: {source}")]
    Machine {
        /// The stack's key that names the file.
        field: &'static str,
        /// Why the file did not load (names the file and the key in it).
        source: excavator::MachineError,
    },
    /// The stack could not be written back as TOML (for the children of a launcher).
    #[error("writing the stack as TOML: {message}")]
    Serialize {
        /// The TOML error.
        message: String,
    },
}

/// Clock mode of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// The plant ticks on an absolute wall-clock schedule; late commands are counted.
    Realtime,
    /// The plant advances when every participant acknowledged the tick; deterministic.
    Lockstep,
}

/// Longest accepted `run.ready_timeout_s`, `run.barrier_timeout_s` and `run.hang_timeout_s`
/// [s]: a day. Far beyond any wait that means "still starting" or "not hung", and small enough
/// that a deadline `now + timeout` is always a valid `Instant` and `Duration`.
pub const MAX_TIMEOUT_S: f64 = 86_400.0;

/// `[run]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Clock mode.
    pub clock: Clock,
    /// Control period [ms].
    #[serde(default = "default_period_ms")]
    pub period_ms: f64,
    /// Run length [s] of plant time.
    pub duration_s: f64,
    /// Seed of the plant's randomisation and noise (and of the exciter).
    #[serde(default)]
    pub seed: u64,
    /// How long the launcher waits for every process to report ready [s], at most
    /// [`MAX_TIMEOUT_S`].
    #[serde(default = "default_ready_timeout")]
    pub ready_timeout_s: f64,
    /// Lockstep: how long the plant waits for a participant's ack before dropping it [s], at
    /// most [`MAX_TIMEOUT_S`].
    #[serde(default = "default_barrier_timeout")]
    pub barrier_timeout_s: f64,
    /// How long a process may go without acknowledging a tick the plant published (or the
    /// plant without publishing one) before the launcher reports it hung [s]; a hung critical
    /// process stops the run, naming it. At most [`MAX_TIMEOUT_S`].
    #[serde(default = "default_hang_timeout")]
    pub hang_timeout_s: f64,
}

fn default_hang_timeout() -> f64 {
    // 200 periods at 100 Hz: far beyond any scheduling hiccup of a loaded machine, well
    // before anyone watching would wonder.
    2.0
}

fn default_period_ms() -> f64 {
    10.0
}
fn default_ready_timeout() -> f64 {
    20.0
}
fn default_barrier_timeout() -> f64 {
    // Long enough that a loaded machine never drops a live participant (which would end the
    // run's determinism); a dead one is still dropped, and the launcher sees it die anyway.
    10.0
}

/// Which kind of plant a stack runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantKind {
    /// The simulated machine (`xcav plant-sim`): reads `[plant.simulator]`.
    Simulator,
    /// A process outside the project that keeps the plant's duties of the wire contract: a real
    /// machine, a HIL bench or another simulator. Only the machine description is read.
    External,
}

/// `[plant]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// Simulated or external.
    pub kind: PlantKind,
    /// Machine description (relative to the stack file): geometry, strokes, sensor ranges,
    /// workspace and command limits, read by every process.
    pub machine: PathBuf,
    /// The simulator's settings; required for `kind = "simulator"`, refused otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulator: Option<SimulatorSection>,
    /// A cylinder whose newest command is older than this many ticks gets the safe command 0.
    #[serde(default = "default_stale_ticks")]
    pub stale_ticks: u64,
    /// Simulator only: initial cylinder lengths [m]; default: mid-stroke.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<[f64; 3]>,
    /// Simulator only: external loads scheduled on the simulated machine (`[[plant.load]]`:
    /// digging soil, a stall, a payload change); none by default.
    #[serde(default, rename = "load", skip_serializing_if = "Vec::is_empty")]
    pub loads: Vec<excavator::LoadSegment>,
    /// Simulator only: sensor faults the simulator injects into its published states
    /// (`[[plant.sensor_fault]]`), to test what the stack does with bad readings; none by
    /// default.
    #[serde(
        default,
        rename = "sensor_fault",
        skip_serializing_if = "Vec::is_empty"
    )]
    pub sensor_faults: Vec<SensorFault>,
    /// Cylinders no process of the stack commands, on purpose (they stay in the safe state).
    /// Without this, the launcher refuses a stack that leaves a cylinder without a commander.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub uncommanded: Vec<String>,
}

/// `[plant.simulator]`: what only the simulated plant reads.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorSection {
    /// The simulator's parameters of the machine (relative to the stack file): masses,
    /// cylinders, hydraulics, modes, noise, tolerances.
    pub parameters: PathBuf,
    /// Which unit of that machine type: its production tolerances (flow gains, dead bands,
    /// spool time constants, payload) are drawn from this seed. A machine is the files plus this
    /// draw, so the golden sample and a similar machine are named explicitly; the run's
    /// `seed` only drives the sensor noise.
    pub tolerance_seed: u64,
    /// Hydraulic mode.
    pub mode: Mode,
    /// Realtime: the simulated plant's period as a multiple of `run.period_ms` (default 1,
    /// punctual), to test the stack against a plant clock that runs off nominal, as a real
    /// one's does (by up to about 1 %).
    #[serde(default = "default_clock_rate")]
    pub clock_rate: f64,
    /// Realtime: each sampling instant of the simulated plant is up to this much [µs] late,
    /// deterministically per tick (default 0), as a real plant's jitters.
    #[serde(default)]
    pub sampling_jitter_us: f64,
}

fn default_clock_rate() -> f64 {
    1.0
}

fn default_stale_ticks() -> u64 {
    5
}

/// The `PlantState` fields a [`SensorFault`] can overwrite.
pub const SENSOR_FAULT_FIELDS: [&str; 12] = [
    "s[0]", "s[1]", "s[2]", "p_a[0]", "p_a[1]", "p_a[2]", "p_b[0]", "p_b[1]", "p_b[2]", "p_pump",
    "p_ls", "dp_sys",
];

/// `[[plant.sensor_fault]]`: from tick `from_tick`, for `ticks` ticks, the published reading of
/// `field` is `value` (TOML writes NaN and infinity as `nan` and `inf`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorFault {
    /// One of [`SENSOR_FAULT_FIELDS`].
    pub field: String,
    /// First faulty tick.
    pub from_tick: u64,
    /// Number of faulty ticks (≥ 1).
    pub ticks: u64,
    /// The value published instead of the reading.
    pub value: f64,
}

impl SensorFault {
    /// True while the fault is active at `tick`.
    pub fn active(&self, tick: u64) -> bool {
        tick >= self.from_tick && tick - self.from_tick < self.ticks
    }
}

/// `[planner]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerSection {
    /// The TCP task.
    pub task: TaskConfig,
    /// Preview horizon for the feed-forward [s]; about the plant's dead time.
    #[serde(default = "default_preview")]
    pub preview_s: f64,
}

fn default_preview() -> f64 {
    0.06
}

/// Per-cylinder values, boom / arm / bucket.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerCylinder<T> {
    /// Boom cylinder.
    pub boom: T,
    /// Arm cylinder.
    pub arm: T,
    /// Bucket cylinder.
    pub bucket: T,
}

impl<T> PerCylinder<T> {
    /// The value of cylinder `i` (0 boom, 1 arm, 2 bucket).
    pub fn get(&self, i: usize) -> Option<&T> {
        match i {
            0 => Some(&self.boom),
            1 => Some(&self.arm),
            2 => Some(&self.bucket),
            _ => None,
        }
    }

    /// The value of cylinder `i`, mutable.
    pub fn get_mut(&mut self, i: usize) -> Option<&mut T> {
        match i {
            0 => Some(&mut self.boom),
            1 => Some(&mut self.arm),
            2 => Some(&mut self.bucket),
            _ => None,
        }
    }
}

/// `[controller]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Model file of each cylinder (relative to the stack file).
    pub models: PerCylinder<PathBuf>,
    /// Position feedback per cylinder [% per m]; 0 = pure feed-forward. While the reference
    /// stands still this is the proportional gain (inside the dead band it holds, it cannot
    /// make the cylinder creep); while it moves, see `speed_feedback`.
    #[serde(default)]
    pub feedback_gain: [f64; 3],
    /// While the reference moves, turn the position error into a speed correction
    /// k·(s_R − s) that goes through the inverse model with the reference speed, so the
    /// correction is scaled by the local valve gain and crosses the dead band; k comes from
    /// each model's dead time and `phase_margin_deg`. False: `feedback_gain` in % per m.
    #[serde(default = "yes")]
    pub speed_feedback: bool,
    /// Phase margin of the speed feedback's loop [deg]: k = (90° − margin) / dead time, the
    /// crossover of an integrator behind a dead time (45° → k ≈ 4.5 /s at 0.17 s).
    #[serde(default = "default_phase_margin")]
    pub phase_margin_deg: f64,
    /// How fast the Δp_sys input of the inverse follows a fall [Hz] (it follows a rise at the
    /// model's `dp_sys_lowpass_hz`): a dip from the pump lagging a stroke start is over before
    /// a command acts and no command can shorten it, so only lasting flow sharing may raise the
    /// commands.
    #[serde(default = "default_dp_sys_fall_hz")]
    pub dp_sys_fall_hz: f64,
    /// While Δp_sys climbs back after a dip, the inverse reads it extrapolated along its slope
    /// to the instant the command acts (the model's dead time later), never above the level it
    /// came from: a command made during the pump's recovery acts when the pump has caught up.
    #[serde(default)]
    pub dp_sys_rise_ahead: bool,
    /// Follow the plan delayed by the pump's lag: while the measured Δp_sys says the pump-fed
    /// valves get only a share of their flow, the position loop's reference falls behind by
    /// the deficit ∫(1 − share) dt, for all three cylinders alike, so a cylinder that the pump
    /// starved is not driven to catch up (and overshoot) while an overrunning one runs ahead.
    /// False: the plan's own timing.
    #[serde(default = "yes")]
    pub time_warp: bool,
    /// How fast that lag is given back [1/s] (1 /s: several times slower than the position
    /// loop, so catching up never makes the tool overshoot).
    #[serde(default = "default_time_warp_recovery")]
    pub time_warp_recovery_per_s: f64,
}

fn default_time_warp_recovery() -> f64 {
    1.0
}

fn default_phase_margin() -> f64 {
    45.0
}

fn default_dp_sys_fall_hz() -> f64 {
    0.2
}

/// `[learner]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerSection {
    /// Adapt online (false: the learner only estimates and never publishes weights).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Publish weights every this many ticks.
    #[serde(default = "default_publish_every")]
    pub publish_every_ticks: u64,
    /// RLS settings.
    #[serde(default)]
    pub rls: RlsConfig,
    /// Publish only weights that predict recent held-out samples at least as well as the
    /// controllers' and the golden weights; fall back to the golden ones when they predict
    /// better (`xcav_learner::guard`).
    #[serde(default = "yes")]
    pub rollback_guard: bool,
    /// Directory for atomic weight checkpoints (relative to the stack file); none = no checkpoints.
    #[serde(default)]
    pub checkpoint_dir: Option<PathBuf>,
    /// Write a checkpoint every this many ticks (and at shutdown).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every_ticks: u64,
    /// Start from the checkpoint when one for the same partition exists: a commissioned machine
    /// keeps its calibration across restarts.
    #[serde(default = "yes")]
    pub resume: bool,
}

fn default_checkpoint_every() -> u64 {
    1000
}

fn yes() -> bool {
    true
}
fn default_publish_every() -> u64 {
    10
}

impl Default for LearnerSection {
    fn default() -> Self {
        Self {
            enabled: true,
            publish_every_ticks: default_publish_every(),
            rls: RlsConfig::default(),
            rollback_guard: true,
            checkpoint_dir: None,
            checkpoint_every_ticks: default_checkpoint_every(),
            resume: true,
        }
    }
}

/// `[exciter]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExciterSection {
    /// Excitation signal segments, played one after another.
    pub segments: Vec<ExcitationSegment>,
    /// Keep the cylinders this far from their end stops [m]; with `abort_on_envelope`, also
    /// this far inside the rest of the machine's workspace (ground, cab, reach) and beyond
    /// `workspace.stroke_margin_m`.
    #[serde(default = "default_guard_margin")]
    pub guard_margin_m: f64,
    /// Each segment's amplitude rises linearly from 0 over this time after the segment starts
    /// [s] (0: at once), so that no segment starts with a full step.
    #[serde(default)]
    pub ramp_in_s: f64,
    /// For a real machine: the exciter stays inside the machine's safety envelope by itself
    /// (the guard above turns it back `guard_margin_m` inside the workspace, its commands rise
    /// no faster than `limits.slew_max_percent_per_s`), and the first command the envelope
    /// still has to change (a workspace bound reached, a command or slew limit, the emergency
    /// stop; not the operator's enable, which only pauses it) stops the excitation: every
    /// command is 0 from that tick on and the exciter fails, naming the violation, so the run
    /// fails with it.
    #[serde(default)]
    pub abort_on_envelope: bool,
}

/// One segment of an excitation programme.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationSegment {
    /// Segment length [s].
    pub duration_s: f64,
    /// The signal.
    pub signal: ExcitationConfig,
}

fn default_guard_margin() -> f64 {
    0.05
}

/// `[operator]`: the operator's enable, a dead-man every command publisher obeys, and the
/// emergency stop (`xcav operator`). Required for an external plant.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorSection {
    /// Commands go to 0 this long after the newest enable heartbeat [ms].
    #[serde(default = "default_operator_timeout")]
    pub timeout_ms: f64,
    /// How often `xcav operator enable` sends its heartbeat [ms]; below `timeout_ms`.
    #[serde(default = "default_heartbeat")]
    pub heartbeat_ms: f64,
}

fn default_operator_timeout() -> f64 {
    250.0
}
fn default_heartbeat() -> f64 {
    50.0
}

impl OperatorSection {
    /// The dead-man's timeout [s].
    pub fn timeout_s(&self) -> f64 {
        self.timeout_ms / 1000.0
    }
}

/// Role of a process in the stack: how the launcher and the conformance kit tell its
/// processes apart (never by their command line).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// The plant: owns the clock (simulator or hardware).
    Plant,
    /// Any other process.
    Participant,
    /// The recorder: stopped last, so that it captures the others' final messages.
    Recorder,
    /// The boom's controller (the conformance kit's full profile may stand in for it).
    ControllerBoom,
    /// The arm's controller.
    ControllerArm,
    /// The bucket's controller.
    ControllerBucket,
}

impl Role {
    /// The controller role of cylinder `c` (`shm_types::CYLINDER_NAMES` order).
    pub fn controller(c: usize) -> Option<Role> {
        [
            Role::ControllerBoom,
            Role::ControllerArm,
            Role::ControllerBucket,
        ]
        .get(c)
        .copied()
    }

    /// Its name in a stack file.
    pub fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Participant => "participant",
            Role::Recorder => "recorder",
            Role::ControllerBoom => "controller-boom",
            Role::ControllerArm => "controller-arm",
            Role::ControllerBucket => "controller-bucket",
        }
    }
}

/// One `[[process]]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Name used in messages and logs.
    pub name: String,
    /// Command line. `{xcav}` is replaced by the launcher's own executable.
    pub command: Vec<String>,
    /// Extra environment variables.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// When a critical process dies, the launcher stops the stack with an error.
    #[serde(default = "yes")]
    pub critical: bool,
    /// Plant or participant.
    #[serde(default = "default_role")]
    pub role: Role,
    /// Whether this participant acknowledges ticks in lockstep mode.
    #[serde(default = "yes")]
    pub lockstep: bool,
    /// How the process waits for its trigger (the plant: for its deadlines and commands).
    #[serde(default)]
    pub wait: WaitStrategy,
    /// Scheduling, affinity and memory locking, applied in realtime runs.
    #[serde(default)]
    pub realtime: RealtimeSettings,
}

fn default_role() -> Role {
    Role::Participant
}

/// `[record]`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordSection {
    /// MCAP file to record to (relative to the stack file); none = no recording.
    #[serde(default)]
    pub path: Option<PathBuf>,
    /// Largest file the recorder writes [bytes] (≥ 1 MiB); none = unlimited. At the limit it
    /// stops recording messages (the stack runs on), and finishes the file at the end with
    /// an `xcav.truncated` metadata record saying when and how much it left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_bytes: Option<u64>,
}

/// The smallest `record.max_bytes` (room for a few chunks and the summary).
pub const MIN_RECORD_BYTES: u64 = 1 << 20;

/// A whole stack file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stack {
    /// `[run]`.
    pub run: RunSection,
    /// `[plant]`.
    pub plant: PlantSection,
    /// `[planner]`.
    #[serde(default)]
    pub planner: Option<PlannerSection>,
    /// `[controller]`.
    #[serde(default)]
    pub controller: Option<ControllerSection>,
    /// `[learner]`.
    #[serde(default)]
    pub learner: LearnerSection,
    /// `[exciter]`.
    #[serde(default)]
    pub exciter: Option<ExciterSection>,
    /// `[operator]`; none: no enable required (a simulator stack only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operator: Option<OperatorSection>,
    /// `[record]`.
    #[serde(default)]
    pub record: RecordSection,
    /// `[[process]]` entries.
    #[serde(default, rename = "process")]
    pub processes: Vec<ProcessSpec>,
}

impl Stack {
    /// Parses a stack from TOML; `file` names it in errors; relative paths are resolved against
    /// `base`.
    pub fn from_toml(text: &str, file: &str, base: &Path) -> Result<Self, StackError> {
        Self::from_toml_at(text, file, base, base)
    }

    /// As [`Stack::from_toml`], but the paths the run reads (machine file, models) resolve
    /// against `inputs` and the paths it writes (recording, checkpoints) against `outputs`: how an
    /// embedded stack reads the defaults the binary carries and writes below the current
    /// directory.
    pub fn from_toml_at(
        text: &str,
        file: &str,
        inputs: &Path,
        outputs: &Path,
    ) -> Result<Self, StackError> {
        let mut stack: Stack = toml::from_str(text).map_err(|e| StackError::Parse {
            file: file.into(),
            message: e.to_string(),
        })?;
        stack.resolve(inputs, outputs);
        stack.check(file)?;
        Ok(stack)
    }

    /// Realtime processes that busy-poll at one FIFO priority on a shared CPU without yielding,
    /// one message per pair: the first to wake holds the CPU until it has ticked, and the other
    /// waits its turn. Empty in lockstep runs and for processes not pinned to CPUs.
    pub fn cpu_contention(&self) -> Vec<String> {
        if self.run.clock != Clock::Realtime {
            return Vec::new();
        }
        let spinners: Vec<&ProcessSpec> = self
            .processes
            .iter()
            .filter(|p| p.realtime.policy == SchedPolicy::Fifo && p.wait.polls_without_yield())
            .collect();
        let mut out = Vec::new();
        for (i, a) in spinners.iter().enumerate() {
            for b in &spinners[i + 1..] {
                let shared: Vec<String> = a
                    .realtime
                    .cpus
                    .iter()
                    .filter(|c| b.realtime.cpus.contains(c))
                    .map(|c| c.to_string())
                    .collect();
                if a.realtime.priority == b.realtime.priority && !shared.is_empty() {
                    out.push(format!(
                        "processes `{}` and `{}` poll at FIFO priority {} on CPU {} without \
                         yielding: whichever wakes first holds the CPU until it has ticked \
                         (set `yield_to_peers = true` in their deadline waits)",
                        a.name,
                        b.name,
                        a.realtime.priority,
                        shared.join(", ")
                    ));
                }
            }
        }
        out
    }

    /// Reads a stack file; relative paths are resolved against its directory.
    pub fn load(path: &Path) -> Result<Self, StackError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| StackError::Io {
            file: file.clone(),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_toml(&text, &file, base)
    }

    /// Serialises the (resolved) stack back to TOML, for the children of a launcher.
    pub fn to_toml(&self) -> Result<String, StackError> {
        toml::to_string(self).map_err(|e| StackError::Serialize {
            message: e.to_string(),
        })
    }

    /// Number of plant ticks of the run.
    pub fn ticks(&self) -> u64 {
        (self.run.duration_s * 1000.0 / self.run.period_ms).round() as u64
    }

    /// Control period [s].
    pub fn period_s(&self) -> f64 {
        self.run.period_ms / 1000.0
    }

    fn resolve(&mut self, inputs: &Path, outputs: &Path) {
        // Absolute paths, so that the resolved stack means the same from any directory.
        let absolute = |base: &Path| {
            if base.is_absolute() {
                base.to_path_buf()
            } else {
                std::env::current_dir()
                    .map(|d| d.join(base))
                    .unwrap_or_else(|_| base.to_path_buf())
            }
        };
        let (inputs, outputs) = (absolute(inputs), absolute(outputs));
        let abs = |base: &Path, p: &mut PathBuf| {
            if p.is_relative() {
                *p = normalize(&base.join(&*p));
            }
        };
        abs(&inputs, &mut self.plant.machine);
        if let Some(sim) = self.plant.simulator.as_mut() {
            abs(&inputs, &mut sim.parameters);
        }
        if let Some(c) = self.controller.as_mut() {
            for i in 0..3 {
                if let Some(p) = c.models.get_mut(i) {
                    abs(&inputs, p);
                }
            }
        }
        if let Some(p) = self.learner.checkpoint_dir.as_mut() {
            abs(&outputs, p);
        }
        if let Some(p) = self.record.path.as_mut() {
            abs(&outputs, p);
        }
    }

    /// Checks every field as a stack file's are checked (`file` names the stack in errors):
    /// for a stack changed after it was read, such as by command-line overrides.
    pub fn validate(&self, file: &str) -> Result<(), StackError> {
        self.check(file)
    }

    /// `p` as a path the run writes that was given on the command line: absolute against the
    /// current directory, `.` and `..` taken out, as the stack file's own output paths are.
    pub fn output_path(p: &Path) -> PathBuf {
        if p.is_absolute() {
            normalize(p)
        } else {
            let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
            normalize(&cwd.join(p))
        }
    }

    fn check(&self, file: &str) -> Result<(), StackError> {
        let bad = |field: &str, reason: String| StackError::Invalid {
            file: file.into(),
            field: field.into(),
            reason,
        };
        let r = &self.run;
        if !(r.period_ms.is_finite() && r.period_ms >= 1.0 && r.period_ms <= 1000.0) {
            return Err(bad(
                "run.period_ms",
                format!("must be in [1, 1000], got {}", r.period_ms),
            ));
        }
        if (r.period_ms - r.period_ms.round()).abs() > 1e-9 {
            return Err(bad(
                "run.period_ms",
                "must be a whole number of 1 ms plant steps".into(),
            ));
        }
        if !(r.duration_s.is_finite() && r.duration_s > 0.0) {
            return Err(bad(
                "run.duration_s",
                format!("must be > 0, got {}", r.duration_s),
            ));
        }
        for (f, v) in [
            ("run.ready_timeout_s", r.ready_timeout_s),
            ("run.barrier_timeout_s", r.barrier_timeout_s),
            ("run.hang_timeout_s", r.hang_timeout_s),
        ] {
            if !(v > 0.0 && v <= MAX_TIMEOUT_S) {
                return Err(bad(
                    f,
                    format!("must be in (0, {MAX_TIMEOUT_S}] s (a day), got {v}"),
                ));
            }
        }
        self.check_plant_kind(file)?;
        if let Some(o) = &self.operator {
            if !(o.timeout_ms.is_finite() && o.timeout_ms >= 10.0 && o.timeout_ms <= 10_000.0) {
                return Err(bad(
                    "operator.timeout_ms",
                    format!("must be in [10, 10000] ms, got {}", o.timeout_ms),
                ));
            }
            if !(o.heartbeat_ms.is_finite()
                && o.heartbeat_ms >= 1.0
                && o.heartbeat_ms < o.timeout_ms)
            {
                return Err(bad(
                    "operator.heartbeat_ms",
                    format!(
                        "must be ≥ 1 ms and below operator.timeout_ms ({}), got {}",
                        o.timeout_ms, o.heartbeat_ms
                    ),
                ));
            }
        }
        if let Some(name) = self
            .plant
            .uncommanded
            .iter()
            .find(|c| !excavator::CYLINDERS.contains(&c.as_str()))
        {
            return Err(bad(
                "plant.uncommanded",
                format!("`{name}` is not a cylinder (boom, arm, bucket)"),
            ));
        }
        for (i, f) in self.plant.sensor_faults.iter().enumerate() {
            if !SENSOR_FAULT_FIELDS.contains(&f.field.as_str()) {
                return Err(bad(
                    &format!("plant.sensor_fault[{i}].field"),
                    format!(
                        "`{}` is not a sensor reading (one of {})",
                        f.field,
                        SENSOR_FAULT_FIELDS.join(", ")
                    ),
                ));
            }
            if f.ticks == 0 {
                return Err(bad(
                    &format!("plant.sensor_fault[{i}].ticks"),
                    "must be ≥ 1".into(),
                ));
            }
        }
        if let Some(s) = self.plant.initial {
            if s.iter().any(|x| !x.is_finite()) {
                return Err(bad(
                    "plant.initial",
                    format!("must be finite lengths [m], got {s:?}"),
                ));
            }
        }
        excavator::load::validate(&self.plant.loads).map_err(|e| {
            bad(
                &format!("plant.load[{}].{}", e.index, e.field),
                e.reason.into(),
            )
        })?;
        if let Some(p) = &self.planner {
            if !(p.preview_s.is_finite() && (0.0..=1.0).contains(&p.preview_s)) {
                return Err(bad(
                    "planner.preview_s",
                    format!("must be in [0, 1], got {}", p.preview_s),
                ));
            }
        }
        if let Some(p) = &self.planner {
            // The task's own values; whether the machine reaches the path, the planner checks.
            p.task.validate().map_err(|e| match e {
                excavator::TrajectoryError::Invalid { key, reason } => {
                    bad(&format!("planner.task.{key}"), reason)
                }
                other => bad("planner.task", other.to_string()),
            })?;
        }
        if let Some(x) = &self.exciter {
            if !(x.guard_margin_m.is_finite() && x.guard_margin_m >= 0.0) {
                return Err(bad(
                    "exciter.guard_margin_m",
                    format!("must be finite and ≥ 0, got {}", x.guard_margin_m),
                ));
            }
            if !(x.ramp_in_s.is_finite() && x.ramp_in_s >= 0.0) {
                return Err(bad(
                    "exciter.ramp_in_s",
                    format!("must be finite and ≥ 0, got {}", x.ramp_in_s),
                ));
            }
            if x.segments.is_empty() {
                return Err(bad(
                    "exciter.segments",
                    "must have at least one segment".into(),
                ));
            }
            for (i, seg) in x.segments.iter().enumerate() {
                if !(seg.duration_s.is_finite() && seg.duration_s > 0.0) {
                    return Err(bad(
                        &format!("exciter.segments[{i}].duration_s"),
                        format!("must be > 0, got {}", seg.duration_s),
                    ));
                }
                if x.ramp_in_s > seg.duration_s {
                    return Err(bad(
                        "exciter.ramp_in_s",
                        format!(
                            "{} s is longer than exciter.segments[{i}].duration_s ({} s): the \
                             segment would never reach its amplitude",
                            x.ramp_in_s, seg.duration_s
                        ),
                    ));
                }
                seg.signal.validate(self.period_s()).map_err(|e| {
                    bad(&format!("exciter.segments[{i}].signal.{}", e.key), e.reason)
                })?;
            }
        }
        if let Some(c) = &self.controller {
            if c.feedback_gain.iter().any(|g| !g.is_finite() || *g < 0.0) {
                return Err(bad(
                    "controller.feedback_gain",
                    "must be finite and ≥ 0".into(),
                ));
            }
            if !(c.phase_margin_deg.is_finite()
                && c.phase_margin_deg > 0.0
                && c.phase_margin_deg < 90.0)
            {
                return Err(bad(
                    "controller.phase_margin_deg",
                    format!("must be in (0, 90) degrees, got {}", c.phase_margin_deg),
                ));
            }
            if !(c.time_warp_recovery_per_s.is_finite()
                && c.time_warp_recovery_per_s > 0.0
                && c.time_warp_recovery_per_s <= 100.0)
            {
                return Err(bad(
                    "controller.time_warp_recovery_per_s",
                    format!(
                        "must be in (0, 100] per second, got {}",
                        c.time_warp_recovery_per_s
                    ),
                ));
            }
            if !(c.dp_sys_fall_hz.is_finite() && c.dp_sys_fall_hz > 0.0) {
                return Err(bad(
                    "controller.dp_sys_fall_hz",
                    format!("must be finite and > 0, got {}", c.dp_sys_fall_hz),
                ));
            }
        }
        let l = &self.learner;
        l.rls.validate().map_err(|e| match e {
            lomonet::LmnError::Config { field, reason } => {
                bad(&format!("learner.rls.{field}"), reason)
            }
            other => bad("learner.rls", other.to_string()),
        })?;
        if l.checkpoint_every_ticks == 0 {
            return Err(bad("learner.checkpoint_every_ticks", "must be ≥ 1".into()));
        }
        if l.publish_every_ticks == 0 {
            return Err(bad("learner.publish_every_ticks", "must be ≥ 1".into()));
        }
        if let Some(n) = self.record.max_bytes {
            if n < MIN_RECORD_BYTES {
                return Err(bad(
                    "record.max_bytes",
                    format!("must be ≥ {MIN_RECORD_BYTES} (1 MiB), got {n}"),
                ));
            }
        }
        if self.processes.is_empty() {
            return Err(bad("process", "the stack names no processes".into()));
        }
        let plants = self
            .processes
            .iter()
            .filter(|p| p.role == Role::Plant)
            .count();
        if plants != 1 {
            return Err(bad(
                "process",
                format!("exactly one process must have role = \"plant\", found {plants}"),
            ));
        }
        let mut names = std::collections::BTreeSet::new();
        let mut roles: BTreeMap<&'static str, &str> = BTreeMap::new();
        for (i, p) in self.processes.iter().enumerate() {
            if p.command.is_empty() {
                return Err(bad(&format!("process[{i}].command"), "is empty".into()));
            }
            if p.role != Role::Participant {
                if let Some(first) = roles.insert(p.role.name(), &p.name) {
                    return Err(bad(
                        &format!("process[{i}].role"),
                        format!(
                            "`{}` is `{first}`'s role already: a stack has one of each",
                            p.role.name()
                        ),
                    ));
                }
            }
            if !names.insert(p.name.as_str()) {
                return Err(bad(
                    &format!("process[{i}].name"),
                    format!("`{}` is used twice", p.name),
                ));
            }
            p.wait
                .validate()
                .map_err(|reason| bad(&format!("process[{i}].wait"), reason))?;
            p.realtime.validate().map_err(|(field, reason)| {
                bad(&format!("process[{i}].realtime.{field}"), reason)
            })?;
        }
        Ok(())
    }

    /// A simulated plant needs `[plant.simulator]`; an external one must name no simulator key
    /// (it would be silently ignored).
    fn check_plant_kind(&self, file: &str) -> Result<(), StackError> {
        let bad = |field: &str, reason: &str| StackError::Invalid {
            file: file.into(),
            field: field.into(),
            reason: reason.into(),
        };
        let p = &self.plant;
        match p.kind {
            PlantKind::Simulator if p.simulator.is_none() => Err(bad(
                "plant.simulator",
                "missing: a simulated plant needs its parameters file, tolerance_seed and mode",
            )),
            PlantKind::Simulator => {
                let sim = p.simulator.as_ref().expect("checked above");
                let half_period_us = self.run.period_ms * 500.0;
                if !(sim.clock_rate.is_finite() && (0.9..=1.1).contains(&sim.clock_rate)) {
                    Err(bad(
                        "plant.simulator.clock_rate",
                        &format!("must be in [0.9, 1.1], got {}", sim.clock_rate),
                    ))
                } else if !(sim.sampling_jitter_us.is_finite()
                    && (0.0..=half_period_us).contains(&sim.sampling_jitter_us))
                {
                    Err(bad(
                        "plant.simulator.sampling_jitter_us",
                        &format!(
                            "must be in [0, {half_period_us}] (half the period), got {}",
                            sim.sampling_jitter_us
                        ),
                    ))
                } else {
                    Ok(())
                }
            }
            PlantKind::External if self.operator.is_none() => Err(bad(
                "operator",
                "missing: an external plant runs only with the operator's enable (add [operator] and run `xcav operator enable`)",
            )),
            PlantKind::External => {
                let simulator_only = [
                    ("plant.simulator", p.simulator.is_some()),
                    ("plant.initial", p.initial.is_some()),
                    ("plant.load", !p.loads.is_empty()),
                    ("plant.sensor_fault", !p.sensor_faults.is_empty()),
                ];
                match simulator_only.iter().find(|(_, set)| *set) {
                    Some((key, _)) => Err(bad(
                        key,
                        "is a simulator key, but plant.kind = \"external\": an external plant never reads it (remove it, or run the simulator)",
                    )),
                    None => Ok(()),
                }
            }
        }
    }

    /// The simulator's section, or an error naming it (for the simulated plant's processes).
    pub fn simulator(&self) -> Result<&SimulatorSection, StackError> {
        self.plant
            .simulator
            .as_ref()
            .ok_or_else(|| StackError::Invalid {
                file: "the stack".into(),
                field: "plant.simulator".into(),
                reason: format!(
                    "the simulated plant needs it, but plant.kind = \"{}\"",
                    match self.plant.kind {
                        PlantKind::Simulator => "simulator",
                        PlantKind::External => "external",
                    }
                ),
            })
    }

    /// The machine description the stack names (`plant.machine`), read and checked; the error
    /// names the key and the file.
    pub fn machine(&self) -> Result<MachineDescription, StackError> {
        MachineDescription::load(&self.plant.machine).map_err(|e| StackError::Machine {
            field: "plant.machine",
            source: e,
        })
    }

    /// Checks the `[exciter]` (if any) against the machine description it drives: no segment
    /// may ask for more than `limits.command_max_percent` (the envelope would clip it, and with
    /// `exciter.abort_on_envelope` stop the run at its first command). `file` names the stack.
    pub fn check_exciter(
        &self,
        machine: &MachineDescription,
        file: &str,
    ) -> Result<(), StackError> {
        let Some(x) = &self.exciter else {
            return Ok(());
        };
        let max = machine.limits.command_max_percent;
        for (i, seg) in x.segments.iter().enumerate() {
            let a = seg.signal.amplitude();
            if a > max {
                return Err(StackError::Invalid {
                    file: file.into(),
                    field: format!("exciter.segments[{i}].signal.amplitude"),
                    reason: format!(
                        "{a} % is beyond the machine's limits.command_max_percent ({max} %, {})",
                        self.plant.machine.display()
                    ),
                });
            }
        }
        Ok(())
    }

    /// The simulated machine: the description and `plant.simulator.parameters`, read and checked
    /// together; the error names the key and the file.
    pub fn simulated_machine(&self) -> Result<SimulatedMachine, StackError> {
        let params = &self.simulator()?.parameters;
        SimulatedMachine::load(&self.plant.machine, params).map_err(|e| StackError::Machine {
            field: match e {
                excavator::MachineError::Invalid { ref origin, .. }
                | excavator::MachineError::Parse { ref origin, .. }
                    if origin.starts_with(&self.plant.machine.display().to_string()) =>
                {
                    "plant.machine"
                }
                excavator::MachineError::Io { ref path, .. }
                    if *path == self.plant.machine.display().to_string() =>
                {
                    "plant.machine"
                }
                _ => "plant.simulator.parameters",
            },
            source: e,
        })
    }

    /// Control period [ns].
    pub fn period_ns(&self) -> u64 {
        (self.run.period_ms * 1e6).round() as u64
    }

    /// How the process named `process` runs (`None`: a process started by hand, which blocks
    /// and asks for no realtime settings). An unknown name is an error naming it.
    pub fn task_settings(
        &self,
        process: Option<&str>,
        lockstep: bool,
    ) -> Result<TaskSettings, StackError> {
        let mut settings = TaskSettings {
            period_ns: self.period_ns(),
            lockstep,
            ..TaskSettings::default()
        };
        if let Some(name) = process {
            let spec = self
                .processes
                .iter()
                .find(|p| p.name == name)
                .ok_or_else(|| StackError::Invalid {
                    file: "the stack".into(),
                    field: "process".into(),
                    reason: format!("no [[process]] named `{name}` (XCAV_PROCESS / --process)"),
                })?;
            settings.wait = spec.wait;
            settings.realtime = spec.realtime.clone();
        }
        Ok(settings)
    }

    /// How the plant process named `process` runs its loop: the stack's clock, period, length,
    /// staleness limit and barrier timeout, and `command_deadline` (the fraction of a realtime
    /// period after which it applies the commands it has).
    pub fn plant_settings(
        &self,
        process: Option<&str>,
        command_deadline: f64,
    ) -> Result<PlantSettings, StackError> {
        Ok(PlantSettings {
            task: self.task_settings(process, self.run.clock == Clock::Lockstep)?,
            ticks: self.ticks(),
            stale_ticks: self.plant.stale_ticks,
            command_deadline,
            barrier_timeout: std::time::Duration::from_secs_f64(self.run.barrier_timeout_s),
            clock: self
                .plant
                .simulator
                .as_ref()
                .map(|sim| xcav_runtime::ClockImperfection {
                    rate: sim.clock_rate,
                    jitter_ns: (sim.sampling_jitter_us * 1e3) as u64,
                })
                .unwrap_or_default(),
        })
    }

    /// Lockstep participants: the processes the plant waits for each tick.
    pub fn lockstep_participants(&self) -> usize {
        if self.run.clock != Clock::Lockstep {
            return 0;
        }
        self.processes
            .iter()
            .filter(|p| p.role != Role::Plant && p.lockstep)
            .count()
    }
}

/// Removes `.` and `..` components lexically (the files may not exist yet).
fn normalize(p: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default stacks say which process is which by role: the recorder and each
    /// cylinder's controller.
    #[test]
    fn the_default_stacks_name_their_recorder_and_controllers_by_role() {
        let s = Stack::from_toml(DEFAULT_STACK, "leveling.toml", Path::new(".")).unwrap();
        let named = |role: Role| {
            s.processes
                .iter()
                .find(|p| p.role == role)
                .map(|p| p.name.as_str())
        };
        assert_eq!(named(Role::Recorder), Some("recorder"));
        for (c, name) in ["ctrl-boom", "ctrl-arm", "ctrl-bucket"].iter().enumerate() {
            assert_eq!(named(Role::controller(c).unwrap()), Some(*name));
        }
        assert_eq!(Role::controller(3), None);
        let s = Stack::from_toml(COLLECT_STACK, "collect.toml", Path::new(".")).unwrap();
        assert!(s.processes.iter().any(|p| p.role == Role::Recorder));
    }

    #[test]
    fn a_role_given_twice_is_refused_naming_both() {
        let text = DEFAULT_STACK.replacen(
            "name = \"learner\"\n",
            "name = \"learner\"\nrole = \"controller-arm\"\n",
            1,
        );
        assert_ne!(text, DEFAULT_STACK);
        let e = Stack::from_toml(&text, "s.toml", Path::new("."))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(".role") && e.contains("`controller-arm` is `ctrl-arm`'s role already"),
            "{e}"
        );
    }

    /// An override applied to the typed stack is checked as the file's fields are.
    #[test]
    fn validate_checks_a_changed_stack_as_a_file() {
        let mut s = Stack::from_toml(DEFAULT_STACK, "leveling.toml", Path::new(".")).unwrap();
        s.validate("leveling.toml").unwrap();
        s.run.period_ms = 0.5;
        let e = s.validate("leveling.toml").unwrap_err().to_string();
        assert!(e.contains("run.period_ms"), "{e}");
        let out = Stack::output_path(Path::new("a/../b.mcap"));
        assert!(
            out.is_absolute() && out.ends_with("b.mcap"),
            "{}",
            out.display()
        );
        assert!(!out.to_string_lossy().contains(".."));
    }

    #[test]
    fn embedded_stacks_parse() {
        let s = Stack::from_toml(DEFAULT_STACK, "leveling.toml", Path::new("."))
            .expect("default stack");
        assert_eq!(s.run.clock, Clock::Realtime);
        assert_eq!(s.simulator().unwrap().mode, Mode::Power);
        assert!(s.learner.enabled);
        let c =
            Stack::from_toml(COLLECT_STACK, "collect.toml", Path::new(".")).expect("collect stack");
        assert_eq!(c.simulator().unwrap().mode, Mode::Normal);
        assert!(c.exciter.is_some());
    }

    #[test]
    fn controllers_polling_on_one_cpu_without_yielding_are_named() {
        let wait = |y: bool| {
            format!(
                "wait = {{ strategy = \"deadline\", wake_early_us = 200, max_spin_us = 1000, \
                 yield_to_peers = {y} }}\nrealtime = {{ policy = \"fifo\", priority = 80, cpus = [0]"
            )
        };
        let mut text = DEFAULT_STACK.to_string();
        for name in ["ctrl-boom", "ctrl-arm", "ctrl-bucket"] {
            let at = text.find(&format!("name = \"{name}\"")).expect(name);
            let w = at + text[at..].find("wait = ").unwrap();
            let end = w + text[w..].find("cpus = [0]").expect("pinned to CPU 0") + 10;
            text.replace_range(w..end, &wait(false));
        }
        let s = Stack::from_toml(&text, "s.toml", Path::new(".")).expect("stack");
        let found = s.cpu_contention();
        assert_eq!(found.len(), 3, "{found:?}");
        assert!(
            found[0].contains("`ctrl-boom` and `ctrl-arm`") && found[0].contains("CPU 0"),
            "{found:?}"
        );
        // Yielding, or lockstep (nothing spins), is no contention.
        let yielding = text.replace(&wait(false), &wait(true));
        let s = Stack::from_toml(&yielding, "s.toml", Path::new(".")).expect("stack");
        assert_eq!(s.cpu_contention(), Vec::<String>::new());
        let lockstep = text.replace("clock = \"realtime\"", "clock = \"lockstep\"");
        let s = Stack::from_toml(&lockstep, "s.toml", Path::new(".")).expect("stack");
        assert_eq!(s.cpu_contention(), Vec::<String>::new());
    }

    #[test]
    fn a_simulated_clock_off_nominal_is_bounded() {
        let with = |extra: &str| {
            DEFAULT_STACK.replacen(
                "mode = \"power\"\n",
                &format!("mode = \"power\"\n{extra}\n"),
                1,
            )
        };
        let s = Stack::from_toml(
            &with("clock_rate = 1.01\nsampling_jitter_us = 2000.0"),
            "s.toml",
            Path::new("."),
        )
        .expect("1 % slow with 2 ms of jitter");
        let clock = s.plant_settings(None, 0.9).unwrap().clock;
        assert_eq!((clock.rate, clock.jitter_ns), (1.01, 2_000_000));
        for (extra, key) in [
            ("clock_rate = 1.5", "plant.simulator.clock_rate"),
            ("clock_rate = nan", "plant.simulator.clock_rate"),
            (
                "sampling_jitter_us = 6000.0",
                "plant.simulator.sampling_jitter_us",
            ),
            (
                "sampling_jitter_us = -1.0",
                "plant.simulator.sampling_jitter_us",
            ),
        ] {
            let (field, _) = invalid(&with(extra));
            assert_eq!(field, key, "{extra}");
        }
    }

    /// The default stack as a stack for an external plant: `kind = "external"`, no
    /// `[plant.simulator]`, with `extra` added to `[plant]` and `operator` before `[planner]`.
    fn external(extra: &str, operator: &str) -> String {
        let sim = "\n[plant.simulator]\nparameters = \"machines/xcav11.sim.toml\"\ntolerance_seed = 7\nmode = \"power\"\n";
        assert!(DEFAULT_STACK.contains(sim));
        DEFAULT_STACK
            .replacen(sim, "", 1)
            .replacen(
                "kind = \"simulator\"",
                &format!("kind = \"external\"{extra}"),
                1,
            )
            .replacen("[planner]\n", &format!("{operator}[planner]\n"), 1)
    }

    fn invalid(text: &str) -> (String, String) {
        match Stack::from_toml(text, "hw.toml", Path::new(".")) {
            Err(e @ StackError::Invalid { .. }) => {
                let StackError::Invalid { ref field, .. } = e else {
                    unreachable!()
                };
                (field.clone(), e.to_string())
            }
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn an_external_plant_takes_no_simulator_key_and_needs_the_operator() {
        let op = "[operator]\ntimeout_ms = 200.0\n\n";
        let s = Stack::from_toml(&external("", op), "hw.toml", Path::new(".")).expect("external");
        assert_eq!(s.plant.kind, PlantKind::External);
        assert!(s.simulator().is_err());
        // Without the operator's enable: refused, naming the key and the file.
        let (field, msg) = invalid(&external("", ""));
        assert_eq!(field, "operator");
        assert!(msg.contains("hw.toml"), "{msg}");
        // Each simulator key is refused by name.
        for (extra, key) in [
            ("\ninitial = [2.0, 2.3, 1.7]", "plant.initial"),
            (
                "\n[plant.simulator]\nparameters = \"x.sim.toml\"\ntolerance_seed = 1\nmode = \"normal\"",
                "plant.simulator",
            ),
        ] {
            let text = external("", op).replacen(
                "machine = \"machines/xcav11.toml\"",
                &format!("machine = \"machines/xcav11.toml\"{extra}"),
                1,
            );
            let (field, msg) = invalid(&text);
            assert_eq!(field, key);
            assert!(msg.contains("hw.toml") && msg.contains("external"), "{msg}");
        }
        let load = external("", op).replacen(
            "[planner]\n",
            "[[plant.load]]\nstart_s = 1.0\nresist_kn = [0.0, 1.0, 0.0]\n\n[planner]\n",
            1,
        );
        assert_eq!(invalid(&load).0, "plant.load");
        let tolerance = external("\ntolerance_seed = 7", op);
        let e = Stack::from_toml(&tolerance, "hw.toml", Path::new("."))
            .unwrap_err()
            .to_string();
        assert!(e.contains("tolerance_seed") && e.contains("hw.toml"), "{e}");
        // The operator's timing is checked.
        let bad = external(
            "",
            "[operator]\ntimeout_ms = 100.0\nheartbeat_ms = 100.0\n\n",
        );
        assert_eq!(invalid(&bad).0, "operator.heartbeat_ms");
    }

    #[test]
    fn a_simulated_plant_needs_its_section_and_every_plant_a_description() {
        let sim = "\n[plant.simulator]\nparameters = \"machines/xcav11.sim.toml\"\ntolerance_seed = 7\nmode = \"power\"\n";
        let (field, msg) = invalid(&DEFAULT_STACK.replacen(sim, "", 1));
        assert_eq!(field, "plant.simulator");
        assert!(msg.contains("hw.toml"), "{msg}");
        let e = Stack::from_toml(
            &DEFAULT_STACK.replacen("machine = \"machines/xcav11.toml\"\n", "", 1),
            "hw.toml",
            Path::new("."),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("machine") && e.contains("hw.toml"), "{e}");
        let e = Stack::from_toml(
            &DEFAULT_STACK.replacen("kind = \"simulator\"\n", "", 1),
            "hw.toml",
            Path::new("."),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("kind") && e.contains("hw.toml"), "{e}");
    }

    /// `Stack::machine` and `Stack::simulated_machine` name the stack key of a file that does
    /// not load (the launcher adds the stack file), and the file.
    #[test]
    fn machine_files_that_do_not_load_name_the_key_and_the_file() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let s = Stack::from_toml(DEFAULT_STACK, "leveling.toml", &dir).expect("stack");
        assert_eq!(s.machine().unwrap().name, "xcav11");
        assert_eq!(s.simulated_machine().unwrap().params.machine, "xcav11");
        let mut bad = s.clone();
        bad.plant.machine = dir.join("machines/none.toml");
        let e = bad.machine().unwrap_err().to_string();
        assert!(
            e.contains("plant.machine") && e.contains("none.toml"),
            "{e}"
        );
        let mut bad = s.clone();
        bad.plant.simulator.as_mut().unwrap().parameters = dir.join("machines/xcav12.sim.toml");
        let e = bad.simulated_machine().unwrap_err().to_string();
        assert!(
            e.contains("plant.simulator.parameters") && e.contains("xcav12.sim.toml"),
            "{e}"
        );
    }

    #[test]
    fn unknown_fields_and_bad_values_name_the_field() {
        let bad = DEFAULT_STACK.replacen("[run]", "[run]\nbogus = 1", 1);
        let e = Stack::from_toml(&bad, "x.toml", Path::new("."))
            .expect_err("unknown field refused")
            .to_string();
        assert!(e.contains("x.toml") && e.contains("bogus"), "{e}");
        let bad = DEFAULT_STACK.replacen("duration_s = ", "duration_s = -", 1);
        let e = Stack::from_toml(&bad, "x.toml", Path::new("."))
            .expect_err("negative duration refused")
            .to_string();
        assert!(e.contains("run.duration_s"), "{e}");
    }

    #[test]
    fn load_segments_parse_round_trip_and_name_bad_fields() {
        let with = |seg: &str| {
            DEFAULT_STACK.replacen(
                "[planner]",
                &format!("[[plant.load]]\n{seg}\n\n[planner]"),
                1,
            )
        };
        let ok = with("start_s = 20.0\nduration_s = 5.0\nresist_kn = [0.0, 150.0, 80.0]");
        let s = Stack::from_toml(&ok, "x.toml", Path::new(".")).expect("load segment");
        assert_eq!(s.plant.loads.len(), 1);
        assert_eq!(s.plant.loads[0].resist_kn, [0.0, 150.0, 80.0]);
        // The children of a launcher read the same segments back.
        let again = Stack::from_toml(&s.to_toml().expect("toml"), "again.toml", Path::new("."))
            .expect("again");
        assert_eq!(again.plant.loads, s.plant.loads);
        let bad = with("start_s = 20.0\nresist_kn = [0.0, -1.0, 0.0]");
        let e = Stack::from_toml(&bad, "x.toml", Path::new("."))
            .expect_err("negative force refused")
            .to_string();
        assert!(e.contains("plant.load[0].resist_kn"), "{e}");
    }

    /// `1e19` s once passed validation and panicked in `Duration::from_secs_f64` (launcher,
    /// plant); every timeout is now refused above a day, naming the key and the limit.
    #[test]
    fn huge_timeouts_are_refused_naming_the_key_and_the_limit() {
        for key in ["ready_timeout_s", "barrier_timeout_s", "hang_timeout_s"] {
            for v in ["1e19", "86400.5", "inf", "nan", "0.0"] {
                let text = DEFAULT_STACK.replacen("[run]", &format!("[run]\n{key} = {v}"), 1);
                let e = Stack::from_toml(&text, "x.toml", Path::new("."))
                    .expect_err("refused")
                    .to_string();
                assert!(
                    e.contains(&format!("run.{key}")) && e.contains("86400"),
                    "{e}"
                );
            }
            let text = DEFAULT_STACK.replacen("[run]", &format!("[run]\n{key} = 86400.0"), 1);
            let s = Stack::from_toml(&text, "x.toml", Path::new(".")).expect("a day is accepted");
            // What the launcher and the plant do with it must not panic.
            let d = std::time::Duration::from_secs_f64(
                s.run.hang_timeout_s.max(s.run.ready_timeout_s) + s.run.barrier_timeout_s,
            );
            assert!(std::time::Instant::now().checked_add(d).is_some());
        }
    }

    /// Fuzz findings (`stack_mutations`): NaN, or a value the process refuses at start, was
    /// accepted in these fields; each is now refused by the stack, naming the field.
    #[test]
    fn every_section_is_checked_before_start() {
        let field = |text: String| match Stack::from_toml(&text, "x.toml", Path::new(".")) {
            Err(StackError::Invalid { field, .. }) => field,
            other => panic!("expected Invalid, got {other:?}"),
        };
        let lev = |a: &str, b: &str| {
            let t = DEFAULT_STACK.replacen(a, b, 1);
            assert_ne!(t, DEFAULT_STACK, "`{a}` not found");
            t
        };
        let col = |a: &str, b: &str| {
            let t = COLLECT_STACK.replacen(a, b, 1);
            assert_ne!(t, COLLECT_STACK, "`{a}` not found");
            t
        };
        let initial = "stale_ticks = 5\ninitial = [2.0, nan, 1.7]";
        assert_eq!(
            field(lev("[plant]\n", &format!("[plant]\n{initial}\n"))),
            "plant.initial"
        );
        assert_eq!(field(lev("z = -1.6", "z = nan")), "planner.task.z");
        assert_eq!(
            field(lev("speed = 0.3", "speed = -0.3")),
            "planner.task.speed"
        );
        let rls = "[learner]\nrls = { forgetting = nan }";
        assert_eq!(field(lev("[learner]", rls)), "learner.rls.forgetting");
        assert_eq!(
            field(col("guard_margin_m = 0.06", "guard_margin_m = nan")),
            "exciter.guard_margin_m"
        );
        assert_eq!(
            field(col("duration_s = 120.0", "duration_s = nan")),
            "exciter.segments[0].duration_s"
        );
        assert_eq!(
            field(col("hold_min = 0.2", "hold_min = 2.0")),
            "exciter.segments[0].signal.hold_max"
        );
        assert_eq!(
            field(col("period = 40.0", "period = 1e308")),
            "exciter.segments[6].signal.period"
        );
    }

    /// The safe excitation's keys: ramp-in and abort default off (the golden collection is
    /// unchanged), are checked naming the key, and an amplitude beyond the machine's command
    /// limit is refused naming the segment.
    #[test]
    fn the_exciters_safety_keys_are_checked() {
        let col = |a: &str, b: &str| {
            assert!(COLLECT_STACK.contains(a), "`{a}` not found");
            let t = COLLECT_STACK.replacen(a, b, 1);
            Stack::from_toml(&t, "c.toml", Path::new("../../configs"))
        };
        let s = col("[exciter]", "[exciter]").expect("collect.toml");
        let x = s.exciter.clone().expect("exciter");
        assert_eq!((x.ramp_in_s, x.abort_on_envelope), (0.0, false));
        let field = |r: Result<Stack, StackError>| match r {
            Err(StackError::Invalid { field, reason, .. }) => (field, reason),
            other => panic!("expected Invalid, got {other:?}"),
        };
        let on = "[exciter]\nramp_in_s = 2.5\nabort_on_envelope = true";
        let s = col("[exciter]", on).expect("valid");
        let x = s.exciter.clone().expect("exciter");
        assert_eq!((x.ramp_in_s, x.abort_on_envelope), (2.5, true));
        // Survives the launcher's round trip to its children.
        let again = Stack::from_toml(&s.to_toml().unwrap(), "again", Path::new(".")).unwrap();
        assert!(again.exciter.unwrap().abort_on_envelope);
        for v in ["nan", "-1.0", "inf"] {
            let (f, _) = field(col("[exciter]", &format!("[exciter]\nramp_in_s = {v}")));
            assert_eq!(f, "exciter.ramp_in_s");
        }
        let (f, why) = field(col("[exciter]", "[exciter]\nramp_in_s = 121.0"));
        assert_eq!(f, "exciter.ramp_in_s");
        assert!(why.contains("exciter.segments[0].duration_s"), "{why}");
        let e = col("[exciter]", "[exciter]\nabort_on_envelope = 1")
            .expect_err("not a bool")
            .to_string();
        assert!(e.contains("abort_on_envelope"), "{e}");

        // Against the machine: xcav11 allows 100 %, a machine limited to 40 % refuses the
        // golden programme's first segment.
        let s = col("[exciter]", "[exciter]").unwrap();
        let mut machine = s.machine().expect("xcav11");
        s.check_exciter(&machine, "c.toml")
            .expect("100 % on xcav11");
        machine.limits.command_max_percent = 40.0;
        match s.check_exciter(&machine, "c.toml") {
            Err(StackError::Invalid {
                file,
                field,
                reason,
            }) => {
                assert_eq!(file, "c.toml");
                assert_eq!(field, "exciter.segments[0].signal.amplitude");
                assert!(
                    reason.contains("100 %") && reason.contains("40 %"),
                    "{reason}"
                );
                assert!(reason.contains("xcav11.toml"), "{reason}");
            }
            other => panic!("expected Invalid, got {other:?}"),
        }
    }
}
