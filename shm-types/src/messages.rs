//! The messages of the contract. Field order is the wire order; see `CONTRACT.md`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use iceoryx2::prelude::ZeroCopySend;

use crate::describe::{wire_consts, wire_struct};
use crate::{Name32, MAX_FEATURES, MAX_WEIGHT_MODELS, MAX_WEIGHT_PARAMS, N_CYLINDERS};

/// What every message type of the contract provides.
pub trait Message:
    ZeroCopySend
    + Copy
    + Default
    + std::fmt::Debug
    + Serialize
    + for<'de> Deserialize<'de>
    + JsonSchema
    + crate::describe::Described
    + 'static
{
    /// Stable cross-language type name; equal to the `#[type_name]` given to iceoryx2.
    const TYPE_NAME: &'static str;
    /// The common header.
    fn header(&self) -> &Header;
    /// The common header, for stamping.
    fn header_mut(&mut self) -> &mut Header;
}

wire_struct! { header Header {
    /// Common header of every message (40 bytes). Times are CLOCK_MONOTONIC in ns; 0 = not stamped.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Per-publisher sequence number, starting at 0; a gap means a lost sample.
        seq: u64,
        /// The plant tick this message belongs to.
        tick: u64,
        /// When the sensor sample that caused this message was taken.
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact")]
        t_origin_ns: u64,
        /// When the publishing process received the message that caused this one (for a command:
        /// the plant state it answers); 0 when no received message caused it.
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact")]
        t_recv_ns: u64,
        /// When this message was published.
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact")]
        t_pub_ns: u64,
    }
} }

wire_consts! { FAULT_BITS:
    /// Plant fault bit: commands were stale, the plant holds the safe state (zero commands).
    pub const FAULT_STALE_COMMANDS: u32 = 1;
    /// Plant fault bit: a lockstep participant stopped acknowledging and was dropped from the barrier.
    pub const FAULT_PARTICIPANT_LOST: u32 = 2;
    /// Plant fault bit: a cylinder is at an end stop.
    pub const FAULT_END_STOP: u32 = 4;
    /// Plant fault bit: a command was non-finite or outside ±100 %; the plant applied 0 to that
    /// cylinder instead.
    pub const FAULT_BAD_COMMAND: u32 = 8;
}

wire_consts! { MODES:
    /// Plant mode value for a simulated normal-mode machine.
    pub const MODE_NORMAL: u32 = 0;
    /// Plant mode value for a simulated power-mode machine.
    pub const MODE_POWER: u32 = 1;
    /// Plant mode value for a plant that does not report a mode (e.g. hardware).
    pub const MODE_UNKNOWN: u32 = 255;
}

wire_struct! { message PlantState {
    /// `xcav/plant/state`: what the machine's sensors measured at tick `header.tick`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Common header; `t_origin_ns` is the sampling instant.
        header: Header,
        /// Measured cylinder lengths [m].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        s: [f64; N_CYLINDERS],
        /// Measured piston-side pressures [bar].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        p_a: [f64; N_CYLINDERS],
        /// Measured rod-side pressures [bar].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        p_b: [f64; N_CYLINDERS],
        /// Pump pressure [bar].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        p_pump: f64,
        /// Load-sensing pressure [bar].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        p_ls: f64,
        /// System pressure Δp_sys = p_pump − p_ls [bar].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        dp_sys: f64,
        /// Plant time of the sample since the start of the run [s].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        time_s: f64,
        /// Tick of the command applied to each cylinder during the last period (`TICK_NONE` = none).
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact3")]
        cmd_tick_applied: [u64; N_CYLINDERS],
        /// When the plant received each of those commands (0 = none).
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact3")]
        cmd_recv_ns: [u64; N_CYLINDERS],
        /// When this tick was scheduled to start: `t_origin_ns − t_deadline_ns` is the plant's period
        /// error (realtime; 0 in lockstep).
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact")]
        t_deadline_ns: u64,
        /// When the plant handed the last period's commands to the actuators: at the arrival of the
        /// last of the three, or at the fallback deadline (0 = none yet).
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact")]
        t_actuated_ns: u64,
        /// Cumulative count, per cylinder and period, of applied commands that were not the
        /// tick's own (an older one, or none).
        late_commands: u64,
        /// Cumulative count of ticks that started more than half a period after their deadline
        /// (realtime mode).
        overruns: u64,
        /// `MODE_NORMAL`, `MODE_POWER` or `MODE_UNKNOWN`.
        mode: u32,
        /// Bit set of `FAULT_*` flags.
        faults: u32,
    }
} }

wire_struct! { message PlantTruth {
    /// `xcav/plant/truth`: true simulator state, for evaluation only, never for control.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Common header, same tick as the matching [`PlantState`].
        header: Header,
        /// True cylinder lengths [m].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        s: [f64; N_CYLINDERS],
        /// True cylinder velocities [m/s].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        v: [f64; N_CYLINDERS],
        /// True cylinder accelerations [m/s²].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        a: [f64; N_CYLINDERS],
        /// TCP pose: x [m], z [m], bucket angle φ [rad], boom-foot frame.
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        tcp: [f64; 3],
        /// True system pressure [bar].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        dp_sys: f64,
        /// Pump flow [l/min].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        pump_flow_lpm: f64,
        /// 1 when the pump was flow- or power-saturated during the last period.
        saturated: u32,
        /// Padding, always 0.
        reserved: u32,
    }
} }

wire_consts! { PHASES:
    /// Planner phase: approaching the start pose.
    pub const PHASE_APPROACH: u32 = 0;
    /// Planner phase: tracking the TCP path (metrics are computed over this phase).
    pub const PHASE_TRACKING: u32 = 1;
    /// Planner phase: pause between strokes.
    pub const PHASE_PAUSE: u32 = 2;
    /// Planner phase: task finished, holding.
    pub const PHASE_DONE: u32 = 3;
    /// Planner phase: no trajectory yet (waiting for the first plant state).
    pub const PHASE_IDLE: u32 = 4;
}

wire_struct! { message Setpoint {
    /// `xcav/plan/setpoint`: cylinder references for tick `header.tick`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Common header; `tick` is the tick these references are for.
        header: Header,
        /// Reference cylinder lengths s_R at the tick [m].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        s: [f64; N_CYLINDERS],
        /// Reference cylinder velocities v_R at the tick [m/s].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        v: [f64; N_CYLINDERS],
        /// Reference cylinder accelerations a_R at the tick [m/s²].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        a: [f64; N_CYLINDERS],
        /// v_R at tick time + `preview_s`, for the feed-forward to lead the plant's dead time [m/s].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        v_preview: [f64; N_CYLINDERS],
        /// a_R at tick time + `preview_s` [m/s²].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        a_preview: [f64; N_CYLINDERS],
        /// TCP reference: x [m], z [m], bucket angle φ [rad].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float3")]
        tcp: [f64; 3],
        /// Preview horizon [s].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        preview_s: f64,
        /// One of the `PHASE_*` values.
        phase: u32,
        /// Padding, always 0.
        reserved: u32,
    }
} }

wire_struct! { message Command {
    /// `xcav/ctrl/<cylinder>/command`: the joystick command for one cylinder at tick `header.tick`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Common header; `t_origin_ns` is copied from the plant state that caused it.
        header: Header,
        /// Command to apply [% of full deflection], saturated to ±100.
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        u: f64,
        /// Feed-forward part (LMN output) [%].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        u_ff: f64,
        /// Feedback part [%].
        #[serde(with = "crate::json::float")]
        #[schemars(with = "crate::json::Float")]
        u_fb: f64,
        /// Model features used (in the model's feature order; unused entries 0).
        #[serde(with = "crate::json::float")]
        #[schemars(with = "[crate::json::Float; MAX_FEATURES]")]
        features: [f64; MAX_FEATURES],
        /// Number of valid entries in `features`.
        n_features: u32,
        /// Cylinder index (0 boom, 1 arm, 2 bucket).
        cylinder: u32,
        /// Version of the weights the LMN evaluated with (0 = the model file's weights).
        weights_version: u64,
        /// Tick of the setpoint the command was computed from (`TICK_NONE` = none).
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact")]
        setpoint_tick: u64,
        /// 1 when `u` was saturated.
        saturated: u32,
        /// Bit set of `INPUT_*` flags: what was wrong with this tick's inputs and what the
        /// controller did about it (0 = inputs plausible).
        input_faults: u32,
        /// Bit set of `ENVELOPE_*` flags: what the safety envelope did to this command (0 = it
        /// passed unchanged).
        envelope: u32,
        /// Padding, always 0.
        reserved: u32,
    }
} }

wire_consts! { ENVELOPE_BITS:
    /// Envelope bit: |command| exceeded the machine's `limits.command_max_percent` (or was
    /// non-finite); clipped (0).
    pub const ENVELOPE_COMMAND_LIMIT: u32 = 1;
    /// Envelope bit: the command moved away from 0 faster than `limits.slew_max_percent_per_s`;
    /// it rises at that rate.
    pub const ENVELOPE_SLEW: u32 = 2;
    /// Envelope bit: the command exceeded the ramp-in's limit (it rises from 0 over
    /// `limits.ramp_in_s` after the run starts and after the enable returns); clipped.
    pub const ENVELOPE_RAMP: u32 = 4;
    /// Envelope bit: the command drove a cylinder toward a stroke end inside
    /// `workspace.stroke_margin_m` (or the pose was unknown); 0.
    pub const ENVELOPE_STROKE: u32 = 8;
    /// Envelope bit: the TCP is below `workspace.ground_z_m` and the command would lower it; 0.
    pub const ENVELOPE_GROUND: u32 = 16;
    /// Envelope bit: the TCP or the bucket pin is inside the cab's box and the command would
    /// take it deeper in; 0.
    pub const ENVELOPE_CAB: u32 = 32;
    /// Envelope bit: the TCP is beyond `workspace.reach_max_m` and the command would take it
    /// further out; 0.
    pub const ENVELOPE_REACH: u32 = 64;
    /// Envelope bit: the operator's enable is off or its heartbeat stopped; 0.
    pub const ENVELOPE_DISABLED: u32 = 128;
    /// Envelope bit: the operator's emergency stop is set (latched for the run); 0.
    pub const ENVELOPE_ESTOP: u32 = 256;
}

/// The `ENVELOPE_*` bits that replace the command by 0 (workspace and operator gate), as
/// opposed to the limits that only clip or slow it. A zeroed command is a step the stack did
/// not choose: learning, training and scoring leave its sample out.
pub const ENVELOPE_ZEROED: u32 = ENVELOPE_STROKE
    | ENVELOPE_GROUND
    | ENVELOPE_CAB
    | ENVELOPE_REACH
    | ENVELOPE_DISABLED
    | ENVELOPE_ESTOP;

wire_struct! { message Operator {
    /// `xcav/operator`: the operator's enable (a dead-man: it must keep coming) and emergency
    /// stop, published by `xcav operator` at least every `operator.heartbeat_ms`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Common header; `header.seq` counts the heartbeats (a repeated one is no heartbeat).
        header: Header,
        /// 1: the operator allows motion; 0: every command is 0.
        enable: u32,
        /// 1: emergency stop, every command is 0 for the rest of the run (latched by every
        /// command publisher).
        estop: u32,
    }
} }

wire_consts! { INPUT_BITS:
    /// Command input bit: the plant state was implausible (non-finite, outside the machine's sensor
    /// ranges, or a jump faster than a cylinder moves); the command uses the last plausible state.
    pub const INPUT_STATE_HELD: u32 = 1;
    /// Command input bit: no plausible state for more than `plant.stale_ticks` ticks; command 0.
    pub const INPUT_STATE_LOST: u32 = 2;
    /// Command input bit: the setpoint was non-finite or outside the strokes; command 0.
    pub const INPUT_SETPOINT_REFUSED: u32 = 4;
    /// Command input bit: the state's tick did not follow the last one (it went backwards, or the
    /// plant restarted its count); held values were dropped.
    pub const INPUT_TICK_BACKWARDS: u32 = 8;
    /// Command input bit: states were skipped (the tick jumped forward by more than 1).
    pub const INPUT_TICK_GAP: u32 = 16;
}

wire_struct! { message Weights {
    /// `xcav/learn/<cylinder>/weights`: adapted local-model weights for one cylinder.
    #[derive(Debug, Clone, Copy, PartialEq)]
    fields {
        /// Common header.
        header: Header,
        /// Monotonic weights version, starting at 1 for the first adapted set.
        version: u64,
        /// Partition fingerprint of the model these weights belong to.
        fingerprint: u64,
        /// Number of RLS updates folded into these weights.
        updates: u64,
        /// Cylinder index.
        cylinder: u32,
        /// Number of local models in use.
        n_models: u32,
        /// Parameters per local model in use.
        n_params: u32,
        /// Padding, always 0.
        reserved: u32,
        /// Row-major `n_models × n_params` weights; the rest is 0.
        w: [f64; MAX_WEIGHT_MODELS * MAX_WEIGHT_PARAMS],
    }
} }

impl Default for Weights {
    fn default() -> Self {
        Self {
            header: Header::default(),
            version: 0,
            fingerprint: 0,
            updates: 0,
            cylinder: 0,
            n_models: 0,
            n_params: 0,
            reserved: 0,
            w: [0.0; MAX_WEIGHT_MODELS * MAX_WEIGHT_PARAMS],
        }
    }
}

impl Weights {
    /// The weights in use (`n_models × n_params`), clamped to the wire capacity.
    pub fn used(&self) -> &[f64] {
        let n = (self.n_models as usize * self.n_params as usize).min(self.w.len());
        &self.w[..n]
    }
}

/// JSON view of [`Weights`]: only the used weights are serialized.
#[derive(Serialize, JsonSchema)]
#[schemars(deny_unknown_fields)]
struct WeightsJson<'a> {
    header: Header,
    version: u64,
    #[serde(with = "crate::json::exact")]
    #[schemars(with = "crate::json::Exact")]
    fingerprint: u64,
    updates: u64,
    cylinder: u32,
    n_models: u32,
    n_params: u32,
    #[serde(with = "crate::json::float")]
    #[schemars(with = "Vec<crate::json::Float>")]
    w: &'a [f64],
}

impl<'a> From<&'a Weights> for WeightsJson<'a> {
    fn from(m: &'a Weights) -> Self {
        Self {
            header: m.header,
            version: m.version,
            fingerprint: m.fingerprint,
            updates: m.updates,
            cylinder: m.cylinder,
            n_models: m.n_models,
            n_params: m.n_params,
            w: m.used(),
        }
    }
}

impl Serialize for Weights {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        WeightsJson::from(self).serialize(s)
    }
}

/// Owned JSON view, for reading recordings back.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsJsonOwned {
    header: Header,
    version: u64,
    #[serde(with = "crate::json::exact")]
    fingerprint: u64,
    updates: u64,
    cylinder: u32,
    n_models: u32,
    n_params: u32,
    #[serde(with = "crate::json::float")]
    w: Vec<f64>,
}

impl<'de> Deserialize<'de> for Weights {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let j = WeightsJsonOwned::deserialize(d)?;
        let mut m = Weights {
            header: j.header,
            version: j.version,
            fingerprint: j.fingerprint,
            updates: j.updates,
            cylinder: j.cylinder,
            n_models: j.n_models,
            n_params: j.n_params,
            ..Weights::default()
        };
        let n = m.n_models as usize * m.n_params as usize;
        if n > m.w.len() || j.w.len() != n {
            return Err(serde::de::Error::custom(format!(
                "weights: {} values for {} models x {} params (capacity {})",
                j.w.len(),
                m.n_models,
                m.n_params,
                m.w.len()
            )));
        }
        m.w[..n].copy_from_slice(&j.w);
        Ok(m)
    }
}

impl JsonSchema for Weights {
    fn schema_name() -> String {
        "Weights".into()
    }
    fn json_schema(gen: &mut schemars::gen::SchemaGenerator) -> schemars::schema::Schema {
        WeightsJson::json_schema(gen)
    }
}

wire_struct! { message TickDone {
    /// `xcav/sys/done`: a participant finished its work for tick `header.tick`.
    ///
    /// Every participant publishes one per tick: in lockstep mode the plant waits for them (the
    /// barrier) and they are published as soon as the work is done; in realtime mode they only
    /// record when the tick's work started (`t_recv_ns`, the trigger's arrival) and ended
    /// (`t_done_ns`), no listener is notified, and they are published at the participant's next
    /// wake-up, off the critical path.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Common header.
        header: Header,
        /// Participant id, e.g. `planner`, `ctrl-boom`.
        participant: Name32,
        /// When the tick's work ended (its outputs were published).
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact")]
        t_done_ns: u64,
    }
} }

wire_consts! { STATES:
    /// Life-cycle state: the process is setting up its ports.
    pub const STATE_STARTING: u32 = 1;
    /// Life-cycle state: ports are up, the process waits for data.
    pub const STATE_READY: u32 = 2;
    /// Life-cycle state: the process finished its work (e.g. the plant ran all ticks).
    pub const STATE_DONE: u32 = 3;
    /// Life-cycle state: the process is shutting down after an error.
    pub const STATE_FAILED: u32 = 4;
}

wire_struct! { message Status {
    /// `xcav/sys/status`: life-cycle reports of every process.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Common header.
        header: Header,
        /// Process role id, e.g. `plant`, `ctrl-arm`.
        role: Name32,
        /// Operating-system process id.
        pid: u32,
        /// One of the `STATE_*` values.
        state: u32,
        /// 1 when the process acknowledges ticks in lockstep mode.
        lockstep: u32,
        /// How the process waits for its trigger: one of the `WAIT_*` values.
        wait: u32,
        /// Scheduling policy granted by the OS: `SCHED_OTHER_POLICY`, `SCHED_FIFO_POLICY` or
        /// `SCHED_RR_POLICY` (the Linux values).
        sched_policy: u32,
        /// Scheduling priority granted (1..=99 for FIFO/RR, 0 otherwise).
        sched_priority: u32,
        /// `RT_*` bits of the realtime settings the OS granted.
        rt_granted: u32,
        /// `RT_*` bits of the realtime settings that were asked for and refused.
        rt_refused: u32,
        /// CPUs the process may run on, as the OS reports its affinity (bit i = CPU i; all ones
        /// when it cannot tell).
        #[serde(with = "crate::json::exact")]
        #[schemars(with = "crate::json::Exact")]
        cpu_mask: u64,
    }
} }

wire_consts! { WAITS:
    /// Wait strategy: sleep on the event listener.
    pub const WAIT_BLOCK: u32 = 0;
    /// Wait strategy: busy-poll (bounded), then the listener.
    pub const WAIT_SPIN: u32 = 1;
    /// Wait strategy: poll with `sched_yield` between polls (bounded), then the listener.
    pub const WAIT_SPIN_YIELD: u32 = 2;
    /// Wait strategy: sleep until shortly before the next message is due, poll, then the listener.
    pub const WAIT_DEADLINE: u32 = 3;
    /// Wait strategy: sleep until shortly after the next message is due, then take it.
    pub const WAIT_AFTER: u32 = 4;
    /// The plant's own wait (it owns the clock) or a process without a trigger.
    pub const WAIT_NONE: u32 = 255;
}

wire_consts! { SCHED_POLICIES:
    /// Scheduling policy value: the default time-sharing scheduler (Linux `SCHED_OTHER`).
    pub const SCHED_OTHER_POLICY: u32 = 0;
    /// Scheduling policy value: fixed-priority first-in first-out (Linux `SCHED_FIFO`).
    pub const SCHED_FIFO_POLICY: u32 = 1;
    /// Scheduling policy value: fixed-priority round robin (Linux `SCHED_RR`).
    pub const SCHED_RR_POLICY: u32 = 2;
}

wire_consts! { RT_BITS:
    /// Realtime setting bit: the requested scheduling policy and priority.
    pub const RT_SCHED: u32 = 1;
    /// Realtime setting bit: the requested CPU affinity.
    pub const RT_AFFINITY: u32 = 2;
    /// Realtime setting bit: `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub const RT_MLOCKALL: u32 = 4;
    /// Realtime setting bit: the pre-faulted stack.
    pub const RT_PREFAULT: u32 = 8;
}

wire_consts! { RUN_COMMANDS:
    /// Run-control command: start ticking.
    pub const RUN_START: u32 = 1;
}

wire_struct! { message RunControl {
    /// `xcav/sys/control`: published by the launcher once every process is ready.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(deny_unknown_fields)]
    fields {
        /// Common header.
        header: Header,
        /// `RUN_START`.
        command: u32,
        /// Number of lockstep participants the plant waits for each tick (0 in realtime mode).
        participants: u32,
    }
} }

/// Something to do with one message type, chosen at run time by its type name
/// ([`for_message`]).
pub trait ForMessage {
    /// What it returns.
    type Output;
    /// Does it for message type `T`.
    fn run<T: Message>(self) -> Self::Output;
}

/// Runs `f` for the message type named `type_name` (`xcav.v<N>.<Message>`); `None` when no
/// message of this contract version has that name.
pub fn for_message<F: ForMessage>(type_name: &str, f: F) -> Option<F::Output> {
    Some(match type_name {
        t if t == PlantState::TYPE_NAME => f.run::<PlantState>(),
        t if t == PlantTruth::TYPE_NAME => f.run::<PlantTruth>(),
        t if t == Setpoint::TYPE_NAME => f.run::<Setpoint>(),
        t if t == Command::TYPE_NAME => f.run::<Command>(),
        t if t == Weights::TYPE_NAME => f.run::<Weights>(),
        t if t == TickDone::TYPE_NAME => f.run::<TickDone>(),
        t if t == Status::TYPE_NAME => f.run::<Status>(),
        t if t == RunControl::TYPE_NAME => f.run::<RunControl>(),
        t if t == Operator::TYPE_NAME => f.run::<Operator>(),
        _ => return None,
    })
}
