"""The xcav wire contract, version 5, for Python iceoryx2 clients.

Generated from the Rust definitions (shm-types); do not edit: run
`UPDATE_CONTRACT=1 cargo test -p shm-types --test generated`. CONTRACT.md explains every
field and duty.
"""

import ctypes

# Limits and markers
CONTRACT_VERSION = 5
N_CYLINDERS = 3
MAX_WEIGHT_MODELS = 128
MAX_WEIGHT_PARAMS = 4
MAX_FEATURES = 4
TICK_NONE = 18446744073709551615

# PlantState::faults bits
FAULT_STALE_COMMANDS = 1
FAULT_PARTICIPANT_LOST = 2
FAULT_END_STOP = 4
FAULT_BAD_COMMAND = 8

# PlantState::mode
MODE_NORMAL = 0
MODE_POWER = 1
MODE_UNKNOWN = 255

# Setpoint::phase
PHASE_APPROACH = 0
PHASE_TRACKING = 1
PHASE_PAUSE = 2
PHASE_DONE = 3
PHASE_IDLE = 4

# Command::input_faults bits
INPUT_STATE_HELD = 1
INPUT_STATE_LOST = 2
INPUT_SETPOINT_REFUSED = 4
INPUT_TICK_BACKWARDS = 8
INPUT_TICK_GAP = 16

# Command::envelope bits
ENVELOPE_COMMAND_LIMIT = 1
ENVELOPE_SLEW = 2
ENVELOPE_RAMP = 4
ENVELOPE_STROKE = 8
ENVELOPE_GROUND = 16
ENVELOPE_CAB = 32
ENVELOPE_REACH = 64
ENVELOPE_DISABLED = 128
ENVELOPE_ESTOP = 256

# Status::state
STATE_STARTING = 1
STATE_READY = 2
STATE_DONE = 3
STATE_FAILED = 4

# Status::wait
WAIT_BLOCK = 0
WAIT_SPIN = 1
WAIT_SPIN_YIELD = 2
WAIT_DEADLINE = 3
WAIT_AFTER = 4
WAIT_NONE = 255

# Status::sched_policy
SCHED_OTHER_POLICY = 0
SCHED_FIFO_POLICY = 1
SCHED_RR_POLICY = 2

# Status::rt_granted / rt_refused bits
RT_SCHED = 1
RT_AFFINITY = 2
RT_MLOCKALL = 4
RT_PREFAULT = 8

# RunControl::command
RUN_START = 1

EVENT_SUFFIX = "/event"

# Every service: name -> (payload type name, max_publishers, history_size, subscriber_max_buffer_size)
SERVICES = {
    "xcav/plant/state": ("xcav.v5.PlantState", 1, 1, 256),
    "xcav/plant/truth": ("xcav.v5.PlantTruth", 1, 1, 256),
    "xcav/plan/setpoint": ("xcav.v5.Setpoint", 1, 1, 256),
    "xcav/ctrl/boom/command": ("xcav.v5.Command", 1, 1, 256),
    "xcav/ctrl/arm/command": ("xcav.v5.Command", 1, 1, 256),
    "xcav/ctrl/bucket/command": ("xcav.v5.Command", 1, 1, 256),
    "xcav/learn/boom/weights": ("xcav.v5.Weights", 1, 1, 16),
    "xcav/learn/arm/weights": ("xcav.v5.Weights", 1, 1, 16),
    "xcav/learn/bucket/weights": ("xcav.v5.Weights", 1, 1, 16),
    "xcav/sys/done": ("xcav.v5.TickDone", 16, 1, 256),
    "xcav/sys/status": ("xcav.v5.Status", 16, 4, 256),
    "xcav/sys/control": ("xcav.v5.RunControl", 1, 1, 256),
    "xcav/operator": ("xcav.v5.Operator", 16, 1, 256),
}

# Settings of every publish-subscribe service (the others: per service, above)
MAX_SUBSCRIBERS = 16
MAX_NODES = 32
SUBSCRIBER_MAX_BORROWED_SAMPLES = 2
ENABLE_SAFE_OVERFLOW = True

# Settings of every event service
EVENT_MAX_NOTIFIERS = 16
EVENT_MAX_LISTENERS = 16
EVENT_MAX_NODES = 32


class Header(ctypes.Structure):
    """Common header of every message (40 bytes). Times are CLOCK_MONOTONIC in ns; 0 = not stamped."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("tick", ctypes.c_uint64),
        ("t_origin_ns", ctypes.c_uint64),
        ("t_recv_ns", ctypes.c_uint64),
        ("t_pub_ns", ctypes.c_uint64),
    ]


assert ctypes.sizeof(Header) == 40, "Header size"
assert ctypes.alignment(Header) == 8, "Header alignment"
assert Header.seq.offset == 0, "Header.seq offset"
assert Header.tick.offset == 8, "Header.tick offset"
assert Header.t_origin_ns.offset == 16, "Header.t_origin_ns offset"
assert Header.t_recv_ns.offset == 24, "Header.t_recv_ns offset"
assert Header.t_pub_ns.offset == 32, "Header.t_pub_ns offset"

class PlantState(ctypes.Structure):
    """`xcav/plant/state`: what the machine's sensors measured at tick `header.tick`."""

    _fields_ = [
        ("header", Header),
        ("s", ctypes.c_double * 3),
        ("p_a", ctypes.c_double * 3),
        ("p_b", ctypes.c_double * 3),
        ("p_pump", ctypes.c_double),
        ("p_ls", ctypes.c_double),
        ("dp_sys", ctypes.c_double),
        ("time_s", ctypes.c_double),
        ("cmd_tick_applied", ctypes.c_uint64 * 3),
        ("cmd_recv_ns", ctypes.c_uint64 * 3),
        ("t_deadline_ns", ctypes.c_uint64),
        ("t_actuated_ns", ctypes.c_uint64),
        ("late_commands", ctypes.c_uint64),
        ("overruns", ctypes.c_uint64),
        ("mode", ctypes.c_uint32),
        ("faults", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.PlantState"


assert ctypes.sizeof(PlantState) == 232, "PlantState size"
assert ctypes.alignment(PlantState) == 8, "PlantState alignment"
assert PlantState.header.offset == 0, "PlantState.header offset"
assert PlantState.s.offset == 40, "PlantState.s offset"
assert PlantState.p_a.offset == 64, "PlantState.p_a offset"
assert PlantState.p_b.offset == 88, "PlantState.p_b offset"
assert PlantState.p_pump.offset == 112, "PlantState.p_pump offset"
assert PlantState.p_ls.offset == 120, "PlantState.p_ls offset"
assert PlantState.dp_sys.offset == 128, "PlantState.dp_sys offset"
assert PlantState.time_s.offset == 136, "PlantState.time_s offset"
assert PlantState.cmd_tick_applied.offset == 144, "PlantState.cmd_tick_applied offset"
assert PlantState.cmd_recv_ns.offset == 168, "PlantState.cmd_recv_ns offset"
assert PlantState.t_deadline_ns.offset == 192, "PlantState.t_deadline_ns offset"
assert PlantState.t_actuated_ns.offset == 200, "PlantState.t_actuated_ns offset"
assert PlantState.late_commands.offset == 208, "PlantState.late_commands offset"
assert PlantState.overruns.offset == 216, "PlantState.overruns offset"
assert PlantState.mode.offset == 224, "PlantState.mode offset"
assert PlantState.faults.offset == 228, "PlantState.faults offset"

class PlantTruth(ctypes.Structure):
    """`xcav/plant/truth`: true simulator state, for evaluation only, never for control."""

    _fields_ = [
        ("header", Header),
        ("s", ctypes.c_double * 3),
        ("v", ctypes.c_double * 3),
        ("a", ctypes.c_double * 3),
        ("tcp", ctypes.c_double * 3),
        ("dp_sys", ctypes.c_double),
        ("pump_flow_lpm", ctypes.c_double),
        ("saturated", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.PlantTruth"


assert ctypes.sizeof(PlantTruth) == 160, "PlantTruth size"
assert ctypes.alignment(PlantTruth) == 8, "PlantTruth alignment"
assert PlantTruth.header.offset == 0, "PlantTruth.header offset"
assert PlantTruth.s.offset == 40, "PlantTruth.s offset"
assert PlantTruth.v.offset == 64, "PlantTruth.v offset"
assert PlantTruth.a.offset == 88, "PlantTruth.a offset"
assert PlantTruth.tcp.offset == 112, "PlantTruth.tcp offset"
assert PlantTruth.dp_sys.offset == 136, "PlantTruth.dp_sys offset"
assert PlantTruth.pump_flow_lpm.offset == 144, "PlantTruth.pump_flow_lpm offset"
assert PlantTruth.saturated.offset == 152, "PlantTruth.saturated offset"
assert PlantTruth.reserved.offset == 156, "PlantTruth.reserved offset"

class Setpoint(ctypes.Structure):
    """`xcav/plan/setpoint`: cylinder references for tick `header.tick`."""

    _fields_ = [
        ("header", Header),
        ("s", ctypes.c_double * 3),
        ("v", ctypes.c_double * 3),
        ("a", ctypes.c_double * 3),
        ("v_preview", ctypes.c_double * 3),
        ("a_preview", ctypes.c_double * 3),
        ("tcp", ctypes.c_double * 3),
        ("preview_s", ctypes.c_double),
        ("phase", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.Setpoint"


assert ctypes.sizeof(Setpoint) == 200, "Setpoint size"
assert ctypes.alignment(Setpoint) == 8, "Setpoint alignment"
assert Setpoint.header.offset == 0, "Setpoint.header offset"
assert Setpoint.s.offset == 40, "Setpoint.s offset"
assert Setpoint.v.offset == 64, "Setpoint.v offset"
assert Setpoint.a.offset == 88, "Setpoint.a offset"
assert Setpoint.v_preview.offset == 112, "Setpoint.v_preview offset"
assert Setpoint.a_preview.offset == 136, "Setpoint.a_preview offset"
assert Setpoint.tcp.offset == 160, "Setpoint.tcp offset"
assert Setpoint.preview_s.offset == 184, "Setpoint.preview_s offset"
assert Setpoint.phase.offset == 192, "Setpoint.phase offset"
assert Setpoint.reserved.offset == 196, "Setpoint.reserved offset"

class Command(ctypes.Structure):
    """`xcav/ctrl/<cylinder>/command`: the joystick command for one cylinder at tick `header.tick`."""

    _fields_ = [
        ("header", Header),
        ("u", ctypes.c_double),
        ("u_ff", ctypes.c_double),
        ("u_fb", ctypes.c_double),
        ("features", ctypes.c_double * 4),
        ("n_features", ctypes.c_uint32),
        ("cylinder", ctypes.c_uint32),
        ("weights_version", ctypes.c_uint64),
        ("setpoint_tick", ctypes.c_uint64),
        ("saturated", ctypes.c_uint32),
        ("input_faults", ctypes.c_uint32),
        ("envelope", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.Command"


assert ctypes.sizeof(Command) == 136, "Command size"
assert ctypes.alignment(Command) == 8, "Command alignment"
assert Command.header.offset == 0, "Command.header offset"
assert Command.u.offset == 40, "Command.u offset"
assert Command.u_ff.offset == 48, "Command.u_ff offset"
assert Command.u_fb.offset == 56, "Command.u_fb offset"
assert Command.features.offset == 64, "Command.features offset"
assert Command.n_features.offset == 96, "Command.n_features offset"
assert Command.cylinder.offset == 100, "Command.cylinder offset"
assert Command.weights_version.offset == 104, "Command.weights_version offset"
assert Command.setpoint_tick.offset == 112, "Command.setpoint_tick offset"
assert Command.saturated.offset == 120, "Command.saturated offset"
assert Command.input_faults.offset == 124, "Command.input_faults offset"
assert Command.envelope.offset == 128, "Command.envelope offset"
assert Command.reserved.offset == 132, "Command.reserved offset"

class Weights(ctypes.Structure):
    """`xcav/learn/<cylinder>/weights`: adapted local-model weights for one cylinder."""

    _fields_ = [
        ("header", Header),
        ("version", ctypes.c_uint64),
        ("fingerprint", ctypes.c_uint64),
        ("updates", ctypes.c_uint64),
        ("cylinder", ctypes.c_uint32),
        ("n_models", ctypes.c_uint32),
        ("n_params", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("w", ctypes.c_double * 512),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.Weights"


assert ctypes.sizeof(Weights) == 4176, "Weights size"
assert ctypes.alignment(Weights) == 8, "Weights alignment"
assert Weights.header.offset == 0, "Weights.header offset"
assert Weights.version.offset == 40, "Weights.version offset"
assert Weights.fingerprint.offset == 48, "Weights.fingerprint offset"
assert Weights.updates.offset == 56, "Weights.updates offset"
assert Weights.cylinder.offset == 64, "Weights.cylinder offset"
assert Weights.n_models.offset == 68, "Weights.n_models offset"
assert Weights.n_params.offset == 72, "Weights.n_params offset"
assert Weights.reserved.offset == 76, "Weights.reserved offset"
assert Weights.w.offset == 80, "Weights.w offset"

class TickDone(ctypes.Structure):
    """`xcav/sys/done`: a participant finished its work for tick `header.tick`."""

    _fields_ = [
        ("header", Header),
        ("participant", ctypes.c_uint8 * 32),
        ("t_done_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.TickDone"


assert ctypes.sizeof(TickDone) == 80, "TickDone size"
assert ctypes.alignment(TickDone) == 8, "TickDone alignment"
assert TickDone.header.offset == 0, "TickDone.header offset"
assert TickDone.participant.offset == 40, "TickDone.participant offset"
assert TickDone.t_done_ns.offset == 72, "TickDone.t_done_ns offset"

class Status(ctypes.Structure):
    """`xcav/sys/status`: life-cycle reports of every process."""

    _fields_ = [
        ("header", Header),
        ("role", ctypes.c_uint8 * 32),
        ("pid", ctypes.c_uint32),
        ("state", ctypes.c_uint32),
        ("lockstep", ctypes.c_uint32),
        ("wait", ctypes.c_uint32),
        ("sched_policy", ctypes.c_uint32),
        ("sched_priority", ctypes.c_uint32),
        ("rt_granted", ctypes.c_uint32),
        ("rt_refused", ctypes.c_uint32),
        ("cpu_mask", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.Status"


assert ctypes.sizeof(Status) == 112, "Status size"
assert ctypes.alignment(Status) == 8, "Status alignment"
assert Status.header.offset == 0, "Status.header offset"
assert Status.role.offset == 40, "Status.role offset"
assert Status.pid.offset == 72, "Status.pid offset"
assert Status.state.offset == 76, "Status.state offset"
assert Status.lockstep.offset == 80, "Status.lockstep offset"
assert Status.wait.offset == 84, "Status.wait offset"
assert Status.sched_policy.offset == 88, "Status.sched_policy offset"
assert Status.sched_priority.offset == 92, "Status.sched_priority offset"
assert Status.rt_granted.offset == 96, "Status.rt_granted offset"
assert Status.rt_refused.offset == 100, "Status.rt_refused offset"
assert Status.cpu_mask.offset == 104, "Status.cpu_mask offset"

class RunControl(ctypes.Structure):
    """`xcav/sys/control`: published by the launcher once every process is ready."""

    _fields_ = [
        ("header", Header),
        ("command", ctypes.c_uint32),
        ("participants", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.RunControl"


assert ctypes.sizeof(RunControl) == 48, "RunControl size"
assert ctypes.alignment(RunControl) == 8, "RunControl alignment"
assert RunControl.header.offset == 0, "RunControl.header offset"
assert RunControl.command.offset == 40, "RunControl.command offset"
assert RunControl.participants.offset == 44, "RunControl.participants offset"

class Operator(ctypes.Structure):
    """`xcav/operator`: the operator's enable (a dead-man: it must keep coming) and emergency stop, published by `xcav operator` at least every `operator.heartbeat_ms`."""

    _fields_ = [
        ("header", Header),
        ("enable", ctypes.c_uint32),
        ("estop", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "xcav.v5.Operator"


assert ctypes.sizeof(Operator) == 48, "Operator size"
assert ctypes.alignment(Operator) == 8, "Operator alignment"
assert Operator.header.offset == 0, "Operator.header offset"
assert Operator.enable.offset == 40, "Operator.enable offset"
assert Operator.estop.offset == 44, "Operator.estop offset"
