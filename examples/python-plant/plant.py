#!/usr/bin/env python3
"""A made-up xcav plant in Python, written from "The plant contract (for hardware)".

It stands in for a real machine: three cylinders whose speed follows the joystick command
beyond a 10 % dead band, constant pressures with a little structure, no `PlantTruth`. The
launcher starts it with XCAV_STACK, XCAV_DOMAIN, XCAV_PROCESS (see CONTRACT.md).
"""

import argparse
import ctypes
import math
import os
import pathlib
import signal
import sys
import time
import tomllib

import iceoryx2 as iox2

sys.path.insert(
    0, str(pathlib.Path(__file__).resolve().parents[2] / "shm-types" / "python")
)
import xcav_contract as xc  # noqa: E402

CYLINDERS = ("boom", "arm", "bucket")
STATE = "xcav/plant/state"
STATUS = "xcav/sys/status"
CONTROL = "xcav/sys/control"
DONE = "xcav/sys/done"

# The made-up machine: strokes [m], speed gain [m/s per % beyond the dead band].
STROKE_MIN = (1.50, 1.70, 1.30)
STROKE_MAX = (2.70, 3.00, 2.30)
DEFAULT_INITIAL = (2.05, 2.37, 1.73)
DEAD_BAND = 10.0
GAIN = 0.003
P_A_HOLD = (120.0, 90.0, 60.0)  # piston side, holding the load [bar]
P_B_HOLD = (40.0, 35.0, 30.0)  # rod side [bar]
DP_SYS = 25.0  # pump margin over the load-sensing pressure [bar]


def now_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def log(message: str) -> None:
    print(f"python-plant: {message}", file=sys.stderr, flush=True)


def name32(text: str):
    """`Name32`: 32 bytes of NUL-padded ASCII."""
    raw = text.encode("ascii")[:32]
    return (ctypes.c_uint8 * 32)(*raw.ljust(32, b"\0"))


def from_name32(raw) -> str:
    return bytes(raw).split(b"\0", 1)[0].decode("ascii", "replace")


# ---------------------------------------------------------------- iceoryx2 plumbing


def domain_node(domain: str) -> iox2.Node:
    config = iox2.config.global_config()
    config.global_cfg.prefix = iox2.FileName.new(f"xcav_{domain}_")
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new("python-plant"))
        .config(config)
        .create(iox2.ServiceType.Ipc)
    )


def pubsub_service(node, name, payload):
    type_name, max_publishers, history_size, max_buffer = xc.SERVICES[name]
    assert payload.type_name() == type_name, (payload.type_name(), type_name)
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .max_publishers(max_publishers)
        .history_size(history_size)
        .max_subscribers(xc.MAX_SUBSCRIBERS)
        .max_nodes(xc.MAX_NODES)
        .subscriber_max_buffer_size(max_buffer)
        .subscriber_max_borrowed_samples(xc.SUBSCRIBER_MAX_BORROWED_SAMPLES)
        .enable_safe_overflow(xc.ENABLE_SAFE_OVERFLOW)
        .open_or_create()
    )


def event_service(node, name):
    return (
        node.service_builder(iox2.ServiceName.new(name + xc.EVENT_SUFFIX))
        .event()
        .max_notifiers(xc.EVENT_MAX_NOTIFIERS)
        .max_listeners(xc.EVENT_MAX_LISTENERS)
        .max_nodes(xc.EVENT_MAX_NODES)
        .open_or_create()
    )


class Output:
    """A publisher that notifies `<service>/event` after each send."""

    def __init__(self, node, name, payload):
        self.service = pubsub_service(node, name, payload)
        self.publisher = self.service.publisher_builder().max_loaned_samples(2).create()
        self.notifier = event_service(node, name).notifier_builder().create()
        self.seq = 0

    def send(self, message) -> None:
        message.header.seq = self.seq
        self.seq += 1
        message.header.t_pub_ns = now_ns()
        self.publisher.send_copy(message)
        self.notifier.notify()


class Input:
    """A subscriber with a listener on `<service>/event`, attached to the wait set."""

    def __init__(self, node, name, payload, waitset):
        self.service = pubsub_service(node, name, payload)
        self.subscriber = self.service.subscriber_builder().create()
        self.listener = event_service(node, name).listener_builder().create()
        self.guard = waitset.attach_notification(self.listener)

    def drain(self):
        """Every new message, copied out of shared memory, with its arrival time."""
        self.listener.try_wait()
        out = []
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                return out
            payload = sample.payload().contents
            copy = type(payload)()
            ctypes.memmove(ctypes.byref(copy), ctypes.byref(payload), ctypes.sizeof(copy))
            sample.delete()  # at most 2 samples may be borrowed at a time
            out.append((copy, now_ns()))


# ---------------------------------------------------------------- the made-up machine


class Machine:
    def __init__(self, initial):
        self.s = [float(x) for x in initial]
        self.u = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.at_stop = False

    def speed(self, u: float) -> float:
        if u > DEAD_BAND:
            return GAIN * (u - DEAD_BAND)
        if u < -DEAD_BAND:
            return GAIN * (u + DEAD_BAND)
        return 0.0

    def advance(self, dt: float) -> None:
        self.at_stop = False
        for c in range(3):
            self.v[c] = self.speed(self.u[c])
            s = self.s[c] + self.v[c] * dt
            if s <= STROKE_MIN[c] or s >= STROKE_MAX[c]:
                s = min(max(s, STROKE_MIN[c]), STROKE_MAX[c])
                self.v[c] = 0.0
                self.at_stop = True
            self.s[c] = s

    def sense(self, state) -> None:
        vmax = GAIN * (100.0 - DEAD_BAND)
        for c in range(3):
            state.s[c] = self.s[c]
            load = self.v[c] / vmax  # -1..1
            state.p_a[c] = P_A_HOLD[c] + 40.0 * max(load, 0.0)
            state.p_b[c] = P_B_HOLD[c] + 40.0 * max(-load, 0.0)
        p_ls = max(max(state.p_a), max(state.p_b))
        state.p_ls = p_ls
        state.dp_sys = DP_SYS
        state.p_pump = p_ls + DP_SYS


# ---------------------------------------------------------------- the plant


class Stop(Exception):
    pass


class Plant:
    def __init__(self, stack: dict, domain: str, process: str):
        run = stack["run"]
        plant = stack.get("plant", {})
        self.lockstep = run.get("clock", "realtime") == "lockstep"
        self.period_ns = int(round(float(run["period_ms"]) * 1e6))
        self.ticks = int(round(float(run["duration_s"]) * 1e9 / self.period_ns))
        self.barrier_timeout_ns = int(float(run.get("barrier_timeout_s", 10.0)) * 1e9)
        self.ready_timeout_s = float(run.get("ready_timeout_s", 20.0))
        self.stale_ticks = int(plant.get("stale_ticks", 5))
        # A plant outside the simulator starts where the machine stands (`plant.initial` is a
        # simulator key, refused for `plant.kind = "external"`).
        self.machine = Machine(DEFAULT_INITIAL)
        self.process = next(
            (p for p in stack.get("process", []) if p.get("name") == process), {}
        )
        self.stopping = False

        self.node = domain_node(domain)
        self.waitset = (
            iox2.WaitSetBuilder.new()
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc)
        )
        self.status = Output(self.node, STATUS, xc.Status)
        self.report(xc.STATE_STARTING)

        self.state_out = Output(self.node, STATE, xc.PlantState)
        self.commands = [
            Input(self.node, f"xcav/ctrl/{name}/command", xc.Command, self.waitset)
            for name in CYLINDERS
        ]
        self.control = Input(self.node, CONTROL, xc.RunControl, self.waitset)
        self.done = Input(self.node, DONE, xc.TickDone, self.waitset) if self.lockstep else None

        # Per cylinder: the newest command (tick, u, received ns), and the last actuated tick.
        self.newest = [None, None, None]
        self.actuated_tick = -1  # the tick whose commands went to the actuators last
        self.published_tick = -1  # the newest state published
        self.refused = False  # a command for a tick not published yet came since the last actuation
        self.late_commands = 0
        self.overruns = 0
        # What the next state reports about the period before it.
        self.applied = [xc.TICK_NONE] * 3
        self.applied_recv = [0, 0, 0]
        self.t_actuated = 0
        self.faults = 0
        self.participant_lost = False
        # Lockstep barrier.
        self.required = 0
        self.acks = {}
        self.known = set()
        self.dropped = set()

    # ---- life cycle

    def report(self, state: int, tick: int = 0) -> None:
        status = xc.Status()
        status.header.tick = tick
        status.role = name32("plant")
        status.pid = os.getpid()
        status.state = state
        status.lockstep = 0  # the plant owns the barrier, it acknowledges no tick
        status.wait = xc.WAIT_NONE  # the plant owns the clock
        policy = os.sched_getscheduler(0)
        status.sched_policy = {
            os.SCHED_FIFO: xc.SCHED_FIFO_POLICY, os.SCHED_RR: xc.SCHED_RR_POLICY
        }.get(policy, xc.SCHED_OTHER_POLICY)
        status.sched_priority = os.sched_getparam(0).sched_priority
        status.rt_granted = 0
        status.rt_refused = self.refused_realtime()
        cpus = os.sched_getaffinity(0)
        if len(cpus) >= (os.cpu_count() or 0):
            status.cpu_mask = (1 << 64) - 1
        else:
            status.cpu_mask = sum(1 << c for c in cpus if c < 64)
        self.status.send(status)

    def refused_realtime(self) -> int:
        """This example applies no realtime setting: every one the stack asks for is refused."""
        rt = self.process.get("realtime", {})
        bits = 0
        if rt.get("policy", "other") != "other":
            bits |= xc.RT_SCHED
        if rt.get("cpus"):
            bits |= xc.RT_AFFINITY
        if rt.get("mlockall"):
            bits |= xc.RT_MLOCKALL
        if rt.get("prefault_stack_kib", 0):
            bits |= xc.RT_PREFAULT
        return bits

    def wait(self, until_ns: int | None) -> None:
        """Sleep on the wait set until an event arrives or `until_ns` (None: up to 100 ms)."""
        if self.stopping:
            raise Stop()
        if until_ns is None:
            timeout_ns = 100_000_000
        else:
            timeout_ns = until_ns - now_ns()
            if timeout_ns <= 0:
                return
        if timeout_ns > 1_500_000:
            # The wait set's timeout has millisecond resolution: wake a little early ...
            ms = min(timeout_ns // 1_000_000 - 1, 100)
            (_, result) = self.waitset.wait_and_process_with_timeout(
                iox2.Duration.from_millis(ms))
            if result in (iox2.WaitSetRunResult.Interrupt,
                          iox2.WaitSetRunResult.TerminationRequest):
                self.stopping = True
                raise Stop()
        else:
            # ... and sleep the rest of the way (no event wakes us in this last stretch).
            time.sleep(timeout_ns / 1e9)
        if self.stopping:
            raise Stop()

    def wait_for_start(self) -> None:
        give_up = now_ns() + int((self.ready_timeout_s + 30.0) * 1e9)
        while now_ns() < give_up:
            for control, _ in self.control.drain():
                if control.command == xc.RUN_START:
                    self.required = control.participants if self.lockstep else 0
                    return
            # iceoryx2 hands a publisher's history (our STARTING and READY) to a subscriber
            # that joined since only when asked: a launcher behind a bridge would not see READY.
            self.status.publisher.update_connections()
            self.wait(None)
        raise RuntimeError("no RUN_START on xcav/sys/control")

    # ---- commands and acknowledgements

    def take_commands(self) -> None:
        for c, port in enumerate(self.commands):
            for command, received in port.drain():
                tick = command.header.tick
                if command.cylinder != c:
                    continue
                if tick > self.published_tick:
                    # It cannot answer a state: ignored (and flagged), or it would hide the
                    # real commands until its tick came.
                    self.refused = True
                    continue
                if tick <= self.actuated_tick:
                    self.late_commands += 1  # its tick's commands already went out
                newest = self.newest[c]
                if newest is None or tick > newest[0]:
                    # Kept as sent: a non-finite or out-of-range u is refused when actuating.
                    self.newest[c] = (tick, command.u, received)

    def take_acks(self, k: int) -> None:
        for done, _ in self.done.drain():
            name = from_name32(done.participant)
            self.known.add(name)
            if done.header.tick >= k:
                self.acks.setdefault(done.header.tick, set()).add(name)

    def barrier_met(self, k: int) -> bool:
        return len(self.acks.get(k, set()) - self.dropped) >= self.required

    def drop_silent(self, k: int) -> None:
        got = self.acks.get(k, set()) - self.dropped
        silent = self.known - got - self.dropped
        self.dropped |= silent
        log(f"tick {k}: {self.required - len(got)} participant(s) silent for "
            f"{self.barrier_timeout_ns / 1e9} s, dropped from the barrier: "
            f"{sorted(silent) or 'never seen'}")
        self.required = len(got)
        self.participant_lost = True

    def all_in(self, k: int) -> bool:
        """Every cylinder has its command of tick k, or is stale (after the first stale_ticks
        ticks): a hung controller must not cost every tick the whole fallback time."""
        return all(
            (n is not None and n[0] == k) or (k >= self.stale_ticks and self.is_stale(c, k))
            for c, n in enumerate(self.newest))

    def actuate(self, k: int) -> None:
        """Hand the newest command of each cylinder to the actuators (stale ones: 0)."""
        now = now_ns()
        if not self.lockstep:
            self.machine.advance((now - self.t_last) / 1e9)  # old commands up to now
            self.t_last = now
        stale = False
        bad = self.refused
        self.refused = False
        for c in range(3):
            if self.is_stale(c, k):
                stale = True
            if self.newest[c] is None or self.is_stale(c, k):
                self.machine.u[c] = 0.0  # the safe state
                self.applied[c] = xc.TICK_NONE
                self.applied_recv[c] = 0
            else:
                tick, u, received = self.newest[c]
                if math.isfinite(u) and abs(u) <= 100.0:
                    self.machine.u[c] = u
                else:
                    self.machine.u[c] = 0.0  # no valve can do that: the safe state, flagged
                    bad = True
                self.applied[c] = tick
                self.applied_recv[c] = received
        self.t_actuated = now
        self.actuated_tick = k
        self.faults = (xc.FAULT_STALE_COMMANDS if stale else 0) | (
            xc.FAULT_BAD_COMMAND if bad else 0)

    def is_stale(self, c: int, k: int) -> bool:
        """Whether cylinder c's newest command is too old to apply after tick k."""
        newest = self.newest[c]
        # Age of the newest command in ticks (none yet: as if one came for tick -1).
        age = k - newest[0] if newest is not None else k + 1
        return age > self.stale_ticks

    # ---- the tick

    def publish(self, k: int, deadline: int) -> None:
        t_origin = now_ns()
        if self.lockstep:
            if k > 0:
                self.machine.advance(self.period_ns / 1e9)
            time_s = k * self.period_ns / 1e9
        else:
            if k == 0:
                self.t_last = t_origin
            self.machine.advance((t_origin - self.t_last) / 1e9)
            self.t_last = t_origin
            time_s = (t_origin - self.t_start) / 1e9
        state = xc.PlantState()
        state.header.tick = k
        state.header.t_origin_ns = t_origin
        self.machine.sense(state)
        state.time_s = time_s
        for c in range(3):
            state.cmd_tick_applied[c] = self.applied[c]
            state.cmd_recv_ns[c] = self.applied_recv[c]
        state.t_deadline_ns = 0 if self.lockstep else deadline
        state.t_actuated_ns = self.t_actuated
        state.late_commands = self.late_commands
        state.overruns = self.overruns
        state.mode = xc.MODE_UNKNOWN
        faults = self.faults
        if self.participant_lost:
            faults |= xc.FAULT_PARTICIPANT_LOST
        if self.machine.at_stop:
            faults |= xc.FAULT_END_STOP
        state.faults = faults
        self.state_out.send(state)
        self.published_tick = k

    def run(self) -> None:
        self.report(xc.STATE_READY)
        self.wait_for_start()
        mode = "lockstep" if self.lockstep else "realtime"
        log(f"running {self.ticks} ticks of {self.period_ns / 1e6} ms, {mode}, "
            f"participants={self.required}")
        self.t_start = now_ns() + self.period_ns  # realtime: tick 0 one period from now
        for k in range(self.ticks):
            deadline = self.t_start + k * self.period_ns
            if not self.lockstep:
                if now_ns() > deadline:
                    self.overruns += 1  # the last period's work ran past this deadline
                while now_ns() < deadline:
                    self.wait(deadline)
                    self.take_commands()
            self.publish(k, deadline)
            published = now_ns()
            fallback = deadline + self.period_ns * 9 // 10
            while True:
                if self.lockstep:
                    # Acks first: a participant acks after it published its outputs, so the
                    # commands drained next include those of every participant seen done.
                    self.take_acks(k)
                self.take_commands()
                if self.actuated_tick < k:
                    if self.all_in(k):
                        self.actuate(k)
                    elif not self.lockstep and now_ns() >= fallback:
                        self.actuate(k)  # fallback deadline, 90 % of the period
                if not self.lockstep:
                    if self.actuated_tick == k:
                        break  # the next period's deadline is waited for above
                    self.wait(fallback)
                    continue
                if self.barrier_met(k):
                    if self.actuated_tick < k:
                        self.actuate(k)  # everyone is done: no command will come
                    break
                if now_ns() - published > self.barrier_timeout_ns:
                    self.drop_silent(k)
                    continue
                self.wait(published + self.barrier_timeout_ns + 1)
            self.acks.pop(k, None)
        if not self.lockstep:
            end = self.t_start + self.ticks * self.period_ns
            while now_ns() < end:
                self.wait(end)
                self.take_commands()
        self.report(xc.STATE_DONE, tick=max(self.ticks - 1, 0))
        log(f"ran {self.ticks} ticks: late commands {self.late_commands}, "
            f"overruns {self.overruns}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stack", default=os.environ.get("XCAV_STACK"),
                        help="the resolved stack file (default: $XCAV_STACK)")
    parser.add_argument("--domain", default=os.environ.get("XCAV_DOMAIN"),
                        help="the iceoryx2 domain (default: $XCAV_DOMAIN)")
    parser.add_argument("--process", default=os.environ.get("XCAV_PROCESS", "plant"),
                        help="this process's [[process]] name (default: $XCAV_PROCESS)")
    args = parser.parse_args()
    if not args.stack or not args.domain:
        parser.error("needs --stack and --domain (the launcher sets XCAV_STACK, XCAV_DOMAIN)")
    with open(args.stack, "rb") as f:
        stack = tomllib.load(f)

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    plant = None

    def on_signal(signum, _frame):
        if plant is not None:
            plant.stopping = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        plant = Plant(stack, args.domain, args.process)
        plant.run()
        return 0
    except Stop:
        log("stopped by a signal")
        return 0
    except Exception as error:
        log(f"failed: {error!r}")
        if plant is not None:
            try:
                plant.report(xc.STATE_FAILED)
            except Exception:
                pass
        return 1


if __name__ == "__main__":
    sys.exit(main())
