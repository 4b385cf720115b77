/* The xcav wire contract, version 5, for C and C++ iceoryx2 clients.
 * Generated from the Rust definitions (shm-types); do not edit: run
 * `UPDATE_CONTRACT=1 cargo test -p shm-types --test generated`. CONTRACT.md explains
 * every field and duty. */
#ifndef XCAV_H
#define XCAV_H

#include <stddef.h>
#include <stdint.h>

/* Limits and markers */
#define XCAV_CONTRACT_VERSION 5u
#define XCAV_N_CYLINDERS 3u
#define XCAV_MAX_WEIGHT_MODELS 128u
#define XCAV_MAX_WEIGHT_PARAMS 4u
#define XCAV_MAX_FEATURES 4u
#define XCAV_TICK_NONE UINT64_C(18446744073709551615)

/* PlantState::faults bits */
#define XCAV_FAULT_STALE_COMMANDS 1u
#define XCAV_FAULT_PARTICIPANT_LOST 2u
#define XCAV_FAULT_END_STOP 4u
#define XCAV_FAULT_BAD_COMMAND 8u

/* PlantState::mode */
#define XCAV_MODE_NORMAL 0u
#define XCAV_MODE_POWER 1u
#define XCAV_MODE_UNKNOWN 255u

/* Setpoint::phase */
#define XCAV_PHASE_APPROACH 0u
#define XCAV_PHASE_TRACKING 1u
#define XCAV_PHASE_PAUSE 2u
#define XCAV_PHASE_DONE 3u
#define XCAV_PHASE_IDLE 4u

/* Command::input_faults bits */
#define XCAV_INPUT_STATE_HELD 1u
#define XCAV_INPUT_STATE_LOST 2u
#define XCAV_INPUT_SETPOINT_REFUSED 4u
#define XCAV_INPUT_TICK_BACKWARDS 8u
#define XCAV_INPUT_TICK_GAP 16u

/* Command::envelope bits */
#define XCAV_ENVELOPE_COMMAND_LIMIT 1u
#define XCAV_ENVELOPE_SLEW 2u
#define XCAV_ENVELOPE_RAMP 4u
#define XCAV_ENVELOPE_STROKE 8u
#define XCAV_ENVELOPE_GROUND 16u
#define XCAV_ENVELOPE_CAB 32u
#define XCAV_ENVELOPE_REACH 64u
#define XCAV_ENVELOPE_DISABLED 128u
#define XCAV_ENVELOPE_ESTOP 256u

/* Status::state */
#define XCAV_STATE_STARTING 1u
#define XCAV_STATE_READY 2u
#define XCAV_STATE_DONE 3u
#define XCAV_STATE_FAILED 4u

/* Status::wait */
#define XCAV_WAIT_BLOCK 0u
#define XCAV_WAIT_SPIN 1u
#define XCAV_WAIT_SPIN_YIELD 2u
#define XCAV_WAIT_DEADLINE 3u
#define XCAV_WAIT_AFTER 4u
#define XCAV_WAIT_NONE 255u

/* Status::sched_policy */
#define XCAV_SCHED_OTHER_POLICY 0u
#define XCAV_SCHED_FIFO_POLICY 1u
#define XCAV_SCHED_RR_POLICY 2u

/* Status::rt_granted / rt_refused bits */
#define XCAV_RT_SCHED 1u
#define XCAV_RT_AFFINITY 2u
#define XCAV_RT_MLOCKALL 4u
#define XCAV_RT_PREFAULT 8u

/* RunControl::command */
#define XCAV_RUN_START 1u

/* Services (event service: name + "/event") */
#define XCAV_SERVICE_PLANT_STATE "xcav/plant/state"
#define XCAV_SERVICE_PLANT_TRUTH "xcav/plant/truth"
#define XCAV_SERVICE_PLAN_SETPOINT "xcav/plan/setpoint"
#define XCAV_SERVICE_CTRL_BOOM_COMMAND "xcav/ctrl/boom/command"
#define XCAV_SERVICE_CTRL_ARM_COMMAND "xcav/ctrl/arm/command"
#define XCAV_SERVICE_CTRL_BUCKET_COMMAND "xcav/ctrl/bucket/command"
#define XCAV_SERVICE_LEARN_BOOM_WEIGHTS "xcav/learn/boom/weights"
#define XCAV_SERVICE_LEARN_ARM_WEIGHTS "xcav/learn/arm/weights"
#define XCAV_SERVICE_LEARN_BUCKET_WEIGHTS "xcav/learn/bucket/weights"
#define XCAV_SERVICE_SYS_DONE "xcav/sys/done"
#define XCAV_SERVICE_SYS_STATUS "xcav/sys/status"
#define XCAV_SERVICE_SYS_CONTROL "xcav/sys/control"
#define XCAV_SERVICE_OPERATOR "xcav/operator"

/* Common header of every message (40 bytes). Times are CLOCK_MONOTONIC in ns; 0 = not stamped. */
typedef struct xcav_Header {
    uint64_t seq; /* Per-publisher sequence number, starting at 0; a gap means a lost sample. */
    uint64_t tick; /* The plant tick this message belongs to. */
    uint64_t t_origin_ns; /* When the sensor sample that caused this message was taken. */
    uint64_t t_recv_ns; /* When the publishing process received the message that caused this one (for a command: the plant state it answers); 0 when no received message caused it. */
    uint64_t t_pub_ns; /* When this message was published. */
} xcav_Header;
_Static_assert(sizeof(xcav_Header) == 40, "xcav_Header size");
_Static_assert(_Alignof(xcav_Header) == 8, "xcav_Header alignment");
_Static_assert(offsetof(xcav_Header, seq) == 0, "xcav_Header.seq offset");
_Static_assert(offsetof(xcav_Header, tick) == 8, "xcav_Header.tick offset");
_Static_assert(offsetof(xcav_Header, t_origin_ns) == 16, "xcav_Header.t_origin_ns offset");
_Static_assert(offsetof(xcav_Header, t_recv_ns) == 24, "xcav_Header.t_recv_ns offset");
_Static_assert(offsetof(xcav_Header, t_pub_ns) == 32, "xcav_Header.t_pub_ns offset");

/* `xcav/plant/state`: what the machine's sensors measured at tick `header.tick`. */
#define XCAV_PLANT_STATE_TYPE_NAME "xcav.v5.PlantState"
typedef struct xcav_PlantState {
    xcav_Header header; /* Common header; `t_origin_ns` is the sampling instant. */
    double s[3]; /* Measured cylinder lengths [m]. */
    double p_a[3]; /* Measured piston-side pressures [bar]. */
    double p_b[3]; /* Measured rod-side pressures [bar]. */
    double p_pump; /* Pump pressure [bar]. */
    double p_ls; /* Load-sensing pressure [bar]. */
    double dp_sys; /* System pressure Δp_sys = p_pump − p_ls [bar]. */
    double time_s; /* Plant time of the sample since the start of the run [s]. */
    uint64_t cmd_tick_applied[3]; /* Tick of the command applied to each cylinder during the last period (`TICK_NONE` = none). */
    uint64_t cmd_recv_ns[3]; /* When the plant received each of those commands (0 = none). */
    uint64_t t_deadline_ns; /* When this tick was scheduled to start: `t_origin_ns − t_deadline_ns` is the plant's period error (realtime; 0 in lockstep). */
    uint64_t t_actuated_ns; /* When the plant handed the last period's commands to the actuators: at the arrival of the last of the three, or at the fallback deadline (0 = none yet). */
    uint64_t late_commands; /* Cumulative count, per cylinder and period, of applied commands that were not the tick's own (an older one, or none). */
    uint64_t overruns; /* Cumulative count of ticks that started more than half a period after their deadline (realtime mode). */
    uint32_t mode; /* `MODE_NORMAL`, `MODE_POWER` or `MODE_UNKNOWN`. */
    uint32_t faults; /* Bit set of `FAULT_*` flags. */
} xcav_PlantState;
_Static_assert(sizeof(xcav_PlantState) == 232, "xcav_PlantState size");
_Static_assert(_Alignof(xcav_PlantState) == 8, "xcav_PlantState alignment");
_Static_assert(offsetof(xcav_PlantState, header) == 0, "xcav_PlantState.header offset");
_Static_assert(offsetof(xcav_PlantState, s) == 40, "xcav_PlantState.s offset");
_Static_assert(offsetof(xcav_PlantState, p_a) == 64, "xcav_PlantState.p_a offset");
_Static_assert(offsetof(xcav_PlantState, p_b) == 88, "xcav_PlantState.p_b offset");
_Static_assert(offsetof(xcav_PlantState, p_pump) == 112, "xcav_PlantState.p_pump offset");
_Static_assert(offsetof(xcav_PlantState, p_ls) == 120, "xcav_PlantState.p_ls offset");
_Static_assert(offsetof(xcav_PlantState, dp_sys) == 128, "xcav_PlantState.dp_sys offset");
_Static_assert(offsetof(xcav_PlantState, time_s) == 136, "xcav_PlantState.time_s offset");
_Static_assert(offsetof(xcav_PlantState, cmd_tick_applied) == 144, "xcav_PlantState.cmd_tick_applied offset");
_Static_assert(offsetof(xcav_PlantState, cmd_recv_ns) == 168, "xcav_PlantState.cmd_recv_ns offset");
_Static_assert(offsetof(xcav_PlantState, t_deadline_ns) == 192, "xcav_PlantState.t_deadline_ns offset");
_Static_assert(offsetof(xcav_PlantState, t_actuated_ns) == 200, "xcav_PlantState.t_actuated_ns offset");
_Static_assert(offsetof(xcav_PlantState, late_commands) == 208, "xcav_PlantState.late_commands offset");
_Static_assert(offsetof(xcav_PlantState, overruns) == 216, "xcav_PlantState.overruns offset");
_Static_assert(offsetof(xcav_PlantState, mode) == 224, "xcav_PlantState.mode offset");
_Static_assert(offsetof(xcav_PlantState, faults) == 228, "xcav_PlantState.faults offset");

/* `xcav/plant/truth`: true simulator state, for evaluation only, never for control. */
#define XCAV_PLANT_TRUTH_TYPE_NAME "xcav.v5.PlantTruth"
typedef struct xcav_PlantTruth {
    xcav_Header header; /* Common header, same tick as the matching [`PlantState`]. */
    double s[3]; /* True cylinder lengths [m]. */
    double v[3]; /* True cylinder velocities [m/s]. */
    double a[3]; /* True cylinder accelerations [m/s²]. */
    double tcp[3]; /* TCP pose: x [m], z [m], bucket angle φ [rad], boom-foot frame. */
    double dp_sys; /* True system pressure [bar]. */
    double pump_flow_lpm; /* Pump flow [l/min]. */
    uint32_t saturated; /* 1 when the pump was flow- or power-saturated during the last period. */
    uint32_t reserved; /* Padding, always 0. */
} xcav_PlantTruth;
_Static_assert(sizeof(xcav_PlantTruth) == 160, "xcav_PlantTruth size");
_Static_assert(_Alignof(xcav_PlantTruth) == 8, "xcav_PlantTruth alignment");
_Static_assert(offsetof(xcav_PlantTruth, header) == 0, "xcav_PlantTruth.header offset");
_Static_assert(offsetof(xcav_PlantTruth, s) == 40, "xcav_PlantTruth.s offset");
_Static_assert(offsetof(xcav_PlantTruth, v) == 64, "xcav_PlantTruth.v offset");
_Static_assert(offsetof(xcav_PlantTruth, a) == 88, "xcav_PlantTruth.a offset");
_Static_assert(offsetof(xcav_PlantTruth, tcp) == 112, "xcav_PlantTruth.tcp offset");
_Static_assert(offsetof(xcav_PlantTruth, dp_sys) == 136, "xcav_PlantTruth.dp_sys offset");
_Static_assert(offsetof(xcav_PlantTruth, pump_flow_lpm) == 144, "xcav_PlantTruth.pump_flow_lpm offset");
_Static_assert(offsetof(xcav_PlantTruth, saturated) == 152, "xcav_PlantTruth.saturated offset");
_Static_assert(offsetof(xcav_PlantTruth, reserved) == 156, "xcav_PlantTruth.reserved offset");

/* `xcav/plan/setpoint`: cylinder references for tick `header.tick`. */
#define XCAV_SETPOINT_TYPE_NAME "xcav.v5.Setpoint"
typedef struct xcav_Setpoint {
    xcav_Header header; /* Common header; `tick` is the tick these references are for. */
    double s[3]; /* Reference cylinder lengths s_R at the tick [m]. */
    double v[3]; /* Reference cylinder velocities v_R at the tick [m/s]. */
    double a[3]; /* Reference cylinder accelerations a_R at the tick [m/s²]. */
    double v_preview[3]; /* v_R at tick time + `preview_s`, for the feed-forward to lead the plant's dead time [m/s]. */
    double a_preview[3]; /* a_R at tick time + `preview_s` [m/s²]. */
    double tcp[3]; /* TCP reference: x [m], z [m], bucket angle φ [rad]. */
    double preview_s; /* Preview horizon [s]. */
    uint32_t phase; /* One of the `PHASE_*` values. */
    uint32_t reserved; /* Padding, always 0. */
} xcav_Setpoint;
_Static_assert(sizeof(xcav_Setpoint) == 200, "xcav_Setpoint size");
_Static_assert(_Alignof(xcav_Setpoint) == 8, "xcav_Setpoint alignment");
_Static_assert(offsetof(xcav_Setpoint, header) == 0, "xcav_Setpoint.header offset");
_Static_assert(offsetof(xcav_Setpoint, s) == 40, "xcav_Setpoint.s offset");
_Static_assert(offsetof(xcav_Setpoint, v) == 64, "xcav_Setpoint.v offset");
_Static_assert(offsetof(xcav_Setpoint, a) == 88, "xcav_Setpoint.a offset");
_Static_assert(offsetof(xcav_Setpoint, v_preview) == 112, "xcav_Setpoint.v_preview offset");
_Static_assert(offsetof(xcav_Setpoint, a_preview) == 136, "xcav_Setpoint.a_preview offset");
_Static_assert(offsetof(xcav_Setpoint, tcp) == 160, "xcav_Setpoint.tcp offset");
_Static_assert(offsetof(xcav_Setpoint, preview_s) == 184, "xcav_Setpoint.preview_s offset");
_Static_assert(offsetof(xcav_Setpoint, phase) == 192, "xcav_Setpoint.phase offset");
_Static_assert(offsetof(xcav_Setpoint, reserved) == 196, "xcav_Setpoint.reserved offset");

/* `xcav/ctrl/<cylinder>/command`: the joystick command for one cylinder at tick `header.tick`. */
#define XCAV_COMMAND_TYPE_NAME "xcav.v5.Command"
typedef struct xcav_Command {
    xcav_Header header; /* Common header; `t_origin_ns` is copied from the plant state that caused it. */
    double u; /* Command to apply [% of full deflection], saturated to ±100. */
    double u_ff; /* Feed-forward part (LMN output) [%]. */
    double u_fb; /* Feedback part [%]. */
    double features[4]; /* Model features used (in the model's feature order; unused entries 0). */
    uint32_t n_features; /* Number of valid entries in `features`. */
    uint32_t cylinder; /* Cylinder index (0 boom, 1 arm, 2 bucket). */
    uint64_t weights_version; /* Version of the weights the LMN evaluated with (0 = the model file's weights). */
    uint64_t setpoint_tick; /* Tick of the setpoint the command was computed from (`TICK_NONE` = none). */
    uint32_t saturated; /* 1 when `u` was saturated. */
    uint32_t input_faults; /* Bit set of `INPUT_*` flags: what was wrong with this tick's inputs and what the controller did about it (0 = inputs plausible). */
    uint32_t envelope; /* Bit set of `ENVELOPE_*` flags: what the safety envelope did to this command (0 = it passed unchanged). */
    uint32_t reserved; /* Padding, always 0. */
} xcav_Command;
_Static_assert(sizeof(xcav_Command) == 136, "xcav_Command size");
_Static_assert(_Alignof(xcav_Command) == 8, "xcav_Command alignment");
_Static_assert(offsetof(xcav_Command, header) == 0, "xcav_Command.header offset");
_Static_assert(offsetof(xcav_Command, u) == 40, "xcav_Command.u offset");
_Static_assert(offsetof(xcav_Command, u_ff) == 48, "xcav_Command.u_ff offset");
_Static_assert(offsetof(xcav_Command, u_fb) == 56, "xcav_Command.u_fb offset");
_Static_assert(offsetof(xcav_Command, features) == 64, "xcav_Command.features offset");
_Static_assert(offsetof(xcav_Command, n_features) == 96, "xcav_Command.n_features offset");
_Static_assert(offsetof(xcav_Command, cylinder) == 100, "xcav_Command.cylinder offset");
_Static_assert(offsetof(xcav_Command, weights_version) == 104, "xcav_Command.weights_version offset");
_Static_assert(offsetof(xcav_Command, setpoint_tick) == 112, "xcav_Command.setpoint_tick offset");
_Static_assert(offsetof(xcav_Command, saturated) == 120, "xcav_Command.saturated offset");
_Static_assert(offsetof(xcav_Command, input_faults) == 124, "xcav_Command.input_faults offset");
_Static_assert(offsetof(xcav_Command, envelope) == 128, "xcav_Command.envelope offset");
_Static_assert(offsetof(xcav_Command, reserved) == 132, "xcav_Command.reserved offset");

/* `xcav/learn/<cylinder>/weights`: adapted local-model weights for one cylinder. */
#define XCAV_WEIGHTS_TYPE_NAME "xcav.v5.Weights"
typedef struct xcav_Weights {
    xcav_Header header; /* Common header. */
    uint64_t version; /* Monotonic weights version, starting at 1 for the first adapted set. */
    uint64_t fingerprint; /* Partition fingerprint of the model these weights belong to. */
    uint64_t updates; /* Number of RLS updates folded into these weights. */
    uint32_t cylinder; /* Cylinder index. */
    uint32_t n_models; /* Number of local models in use. */
    uint32_t n_params; /* Parameters per local model in use. */
    uint32_t reserved; /* Padding, always 0. */
    double w[512]; /* Row-major `n_models × n_params` weights; the rest is 0. */
} xcav_Weights;
_Static_assert(sizeof(xcav_Weights) == 4176, "xcav_Weights size");
_Static_assert(_Alignof(xcav_Weights) == 8, "xcav_Weights alignment");
_Static_assert(offsetof(xcav_Weights, header) == 0, "xcav_Weights.header offset");
_Static_assert(offsetof(xcav_Weights, version) == 40, "xcav_Weights.version offset");
_Static_assert(offsetof(xcav_Weights, fingerprint) == 48, "xcav_Weights.fingerprint offset");
_Static_assert(offsetof(xcav_Weights, updates) == 56, "xcav_Weights.updates offset");
_Static_assert(offsetof(xcav_Weights, cylinder) == 64, "xcav_Weights.cylinder offset");
_Static_assert(offsetof(xcav_Weights, n_models) == 68, "xcav_Weights.n_models offset");
_Static_assert(offsetof(xcav_Weights, n_params) == 72, "xcav_Weights.n_params offset");
_Static_assert(offsetof(xcav_Weights, reserved) == 76, "xcav_Weights.reserved offset");
_Static_assert(offsetof(xcav_Weights, w) == 80, "xcav_Weights.w offset");

/* `xcav/sys/done`: a participant finished its work for tick `header.tick`. */
#define XCAV_TICK_DONE_TYPE_NAME "xcav.v5.TickDone"
typedef struct xcav_TickDone {
    xcav_Header header; /* Common header. */
    uint8_t participant[32]; /* Participant id, e.g. `planner`, `ctrl-boom`. */
    uint64_t t_done_ns; /* When the tick's work ended (its outputs were published). */
} xcav_TickDone;
_Static_assert(sizeof(xcav_TickDone) == 80, "xcav_TickDone size");
_Static_assert(_Alignof(xcav_TickDone) == 8, "xcav_TickDone alignment");
_Static_assert(offsetof(xcav_TickDone, header) == 0, "xcav_TickDone.header offset");
_Static_assert(offsetof(xcav_TickDone, participant) == 40, "xcav_TickDone.participant offset");
_Static_assert(offsetof(xcav_TickDone, t_done_ns) == 72, "xcav_TickDone.t_done_ns offset");

/* `xcav/sys/status`: life-cycle reports of every process. */
#define XCAV_STATUS_TYPE_NAME "xcav.v5.Status"
typedef struct xcav_Status {
    xcav_Header header; /* Common header. */
    uint8_t role[32]; /* Process role id, e.g. `plant`, `ctrl-arm`. */
    uint32_t pid; /* Operating-system process id. */
    uint32_t state; /* One of the `STATE_*` values. */
    uint32_t lockstep; /* 1 when the process acknowledges ticks in lockstep mode. */
    uint32_t wait; /* How the process waits for its trigger: one of the `WAIT_*` values. */
    uint32_t sched_policy; /* Scheduling policy granted by the OS: `SCHED_OTHER_POLICY`, `SCHED_FIFO_POLICY` or `SCHED_RR_POLICY` (the Linux values). */
    uint32_t sched_priority; /* Scheduling priority granted (1..=99 for FIFO/RR, 0 otherwise). */
    uint32_t rt_granted; /* `RT_*` bits of the realtime settings the OS granted. */
    uint32_t rt_refused; /* `RT_*` bits of the realtime settings that were asked for and refused. */
    uint64_t cpu_mask; /* CPUs the process may run on, as the OS reports its affinity (bit i = CPU i; all ones when it cannot tell). */
} xcav_Status;
_Static_assert(sizeof(xcav_Status) == 112, "xcav_Status size");
_Static_assert(_Alignof(xcav_Status) == 8, "xcav_Status alignment");
_Static_assert(offsetof(xcav_Status, header) == 0, "xcav_Status.header offset");
_Static_assert(offsetof(xcav_Status, role) == 40, "xcav_Status.role offset");
_Static_assert(offsetof(xcav_Status, pid) == 72, "xcav_Status.pid offset");
_Static_assert(offsetof(xcav_Status, state) == 76, "xcav_Status.state offset");
_Static_assert(offsetof(xcav_Status, lockstep) == 80, "xcav_Status.lockstep offset");
_Static_assert(offsetof(xcav_Status, wait) == 84, "xcav_Status.wait offset");
_Static_assert(offsetof(xcav_Status, sched_policy) == 88, "xcav_Status.sched_policy offset");
_Static_assert(offsetof(xcav_Status, sched_priority) == 92, "xcav_Status.sched_priority offset");
_Static_assert(offsetof(xcav_Status, rt_granted) == 96, "xcav_Status.rt_granted offset");
_Static_assert(offsetof(xcav_Status, rt_refused) == 100, "xcav_Status.rt_refused offset");
_Static_assert(offsetof(xcav_Status, cpu_mask) == 104, "xcav_Status.cpu_mask offset");

/* `xcav/sys/control`: published by the launcher once every process is ready. */
#define XCAV_RUN_CONTROL_TYPE_NAME "xcav.v5.RunControl"
typedef struct xcav_RunControl {
    xcav_Header header; /* Common header. */
    uint32_t command; /* `RUN_START`. */
    uint32_t participants; /* Number of lockstep participants the plant waits for each tick (0 in realtime mode). */
} xcav_RunControl;
_Static_assert(sizeof(xcav_RunControl) == 48, "xcav_RunControl size");
_Static_assert(_Alignof(xcav_RunControl) == 8, "xcav_RunControl alignment");
_Static_assert(offsetof(xcav_RunControl, header) == 0, "xcav_RunControl.header offset");
_Static_assert(offsetof(xcav_RunControl, command) == 40, "xcav_RunControl.command offset");
_Static_assert(offsetof(xcav_RunControl, participants) == 44, "xcav_RunControl.participants offset");

/* `xcav/operator`: the operator's enable (a dead-man: it must keep coming) and emergency stop, published by `xcav operator` at least every `operator.heartbeat_ms`. */
#define XCAV_OPERATOR_TYPE_NAME "xcav.v5.Operator"
typedef struct xcav_Operator {
    xcav_Header header; /* Common header; `header.seq` counts the heartbeats (a repeated one is no heartbeat). */
    uint32_t enable; /* 1: the operator allows motion; 0: every command is 0. */
    uint32_t estop; /* 1: emergency stop, every command is 0 for the rest of the run (latched by every command publisher). */
} xcav_Operator;
_Static_assert(sizeof(xcav_Operator) == 48, "xcav_Operator size");
_Static_assert(_Alignof(xcav_Operator) == 8, "xcav_Operator alignment");
_Static_assert(offsetof(xcav_Operator, header) == 0, "xcav_Operator.header offset");
_Static_assert(offsetof(xcav_Operator, enable) == 40, "xcav_Operator.enable offset");
_Static_assert(offsetof(xcav_Operator, estop) == 44, "xcav_Operator.estop offset");

#endif /* XCAV_H */
