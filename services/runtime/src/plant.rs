//! The plant's loop, written once for the simulator and for any hardware plant built on this
//! runtime: it owns the clock (realtime deadlines or the lockstep barrier), collects each
//! tick's commands and applies them as soon as all three are in (or at the fallback deadline),
//! applies staleness, and stamps what it measured into the next state.

use std::time::Duration;

use shm_types::{
    command_service, Command, PlantState, RunControl, TickDone, FAULT_BAD_COMMAND,
    FAULT_PARTICIPANT_LOST, FAULT_STALE_COMMANDS, N_CYLINDERS, RUN_CONTROL, RUN_START, TICK_DONE,
    TICK_NONE,
};

use crate::task::TaskError;
use crate::{
    clock, Barrier, BarrierOutcome, ClockImperfection, Domain, LatencyHistogram, LatencySummary,
    Lifecycle, PeriodicClock, Runtime, RuntimeError, ServiceQos, Subscriber, TaskSettings,
};

/// Chooses the command to apply for each cylinder from the newest received ones.
#[derive(Debug, Clone)]
pub struct CommandGate {
    newest: [Option<(Command, u64)>; N_CYLINDERS],
    stale_ticks: u64,
    late: u64,
    /// Commands refused since the last selection (for a tick not published yet).
    refused: u32,
    bad: u64,
}

/// The commands chosen for one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Selection {
    /// Command per cylinder [%], 0 (safe) where stale, non-finite or beyond ±100.
    pub u: [f64; N_CYLINDERS],
    /// Tick of each command used (`TICK_NONE` = none).
    pub tick: [u64; N_CYLINDERS],
    /// When each command used was received (0 = none).
    pub recv_ns: [u64; N_CYLINDERS],
    /// `FAULT_*` bits.
    pub faults: u32,
}

impl CommandGate {
    /// A gate that treats commands older than `stale_ticks` ticks as stale.
    pub fn new(stale_ticks: u64) -> Self {
        Self {
            newest: [None; N_CYLINDERS],
            stale_ticks,
            late: 0,
            refused: 0,
            bad: 0,
        }
    }

    /// Offers a command for cylinder `c` received at `t_recv_ns` while `now` is the newest
    /// tick published (the newest tick wins). A command for a later tick cannot answer a
    /// state: it is refused, or it would hide the real commands until its tick came.
    pub fn offer(&mut self, c: usize, cmd: Command, t_recv_ns: u64, now: u64) {
        if cmd.header.tick > now {
            self.refused += 1;
            self.bad += 1;
            return;
        }
        if let Some(slot) = self.newest.get_mut(c) {
            if slot.is_none_or(|(old, _)| cmd.header.tick >= old.header.tick) {
                *slot = Some((cmd, t_recv_ns));
            }
        }
    }

    /// True when cylinder `c` has its command for `tick`.
    pub fn has(&self, c: usize, tick: u64) -> bool {
        matches!(self.newest.get(c), Some(Some((cmd, _))) if cmd.header.tick >= tick)
    }

    /// True when every cylinder has its command for `tick`.
    pub fn complete(&self, tick: u64) -> bool {
        (0..N_CYLINDERS).all(|c| self.has(c, tick))
    }

    /// True while the plant should wait for cylinder `c`'s command of `tick`: it has not come
    /// yet, and its commander is not silent beyond `stale_ticks` (after the start-up grace).
    /// Waiting for a hung or dead controller would cost every tick the whole fallback time.
    pub fn awaits(&self, c: usize, tick: u64) -> bool {
        if self.has(c, tick) {
            return false;
        }
        let silent = match self.newest.get(c) {
            Some(Some((cmd, _))) => cmd.header.tick.saturating_add(self.stale_ticks) < tick,
            _ => true,
        };
        !(silent && tick >= self.stale_ticks)
    }

    /// The commands to apply during the period after tick `tick`. Counts commands that are
    /// not for `tick` as late (after the first `stale_ticks` ticks of a run).
    pub fn select(&mut self, tick: u64) -> Selection {
        let mut s = Selection {
            u: [0.0; N_CYLINDERS],
            tick: [TICK_NONE; N_CYLINDERS],
            recv_ns: [0; N_CYLINDERS],
            faults: if self.refused > 0 {
                FAULT_BAD_COMMAND
            } else {
                0
            },
        };
        self.refused = 0;
        for c in 0..N_CYLINDERS {
            match self.newest[c] {
                Some((cmd, t_recv)) if cmd.header.tick.saturating_add(self.stale_ticks) >= tick => {
                    if cmd.header.tick < tick {
                        self.late += 1;
                    }
                    if cmd.u.is_finite() && cmd.u.abs() <= 100.0 {
                        s.u[c] = cmd.u;
                    } else {
                        // No plant can apply it: the safe state, flagged.
                        s.faults |= FAULT_BAD_COMMAND;
                        self.bad += 1;
                    }
                    s.tick[c] = cmd.header.tick;
                    s.recv_ns[c] = t_recv;
                }
                _ => {
                    if tick >= self.stale_ticks {
                        s.faults |= FAULT_STALE_COMMANDS;
                        self.late += 1;
                    }
                }
            }
        }
        s
    }

    /// Commands that missed their tick so far.
    pub fn late(&self) -> u64 {
        self.late
    }

    /// Selections of a bad command (non-finite, beyond ±100 %) plus commands refused for a
    /// tick not yet published, so far.
    pub fn bad(&self) -> u64 {
        self.bad
    }
}

/// What the plant loop measured about the previous period, for the state of this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantTick {
    /// This tick.
    pub tick: u64,
    /// Its sampling instant (taken by the loop right before [`PlantTask::sample`]).
    pub t_origin_ns: u64,
    /// When it was scheduled to start (0 in lockstep).
    pub t_deadline_ns: u64,
    /// The commands applied during the last period, their arrival and the instant they were
    /// applied.
    pub applied: Selection,
    /// When the last period's commands were applied (0 = none yet).
    pub t_actuated_ns: u64,
    /// Commands that missed their tick so far.
    pub late_commands: u64,
    /// Ticks that started more than half a period late so far.
    pub overruns: u64,
}

impl PlantTick {
    /// Writes the loop's stamps into `state`: header tick and sampling instant, the commands
    /// applied and their arrival, the deadline, the actuation instant and the counters.
    pub fn stamp(&self, state: &mut PlantState) {
        state.header.tick = self.tick;
        state.header.t_origin_ns = self.t_origin_ns;
        state.cmd_tick_applied = self.applied.tick;
        state.cmd_recv_ns = self.applied.recv_ns;
        state.t_deadline_ns = self.t_deadline_ns;
        state.t_actuated_ns = self.t_actuated_ns;
        state.late_commands = self.late_commands;
        state.overruns = self.overruns;
        state.faults |= self.applied.faults;
    }
}

/// A plant's own logic: sense and act. The [`PlantRunner`] calls them in order each tick.
pub trait PlantTask {
    /// Samples the sensors of `tick` and publishes its `PlantState` (use [`PlantTick::stamp`]
    /// and OR `faults` into the state's own fault bits).
    fn sample(&mut self, tick: &PlantTick, faults: u32) -> Result<(), TaskError>;
    /// Applies `u` (per cylinder, %) for the period after `tick`.
    fn actuate(&mut self, tick: u64, u: &[f64; N_CYLINDERS]) -> Result<(), TaskError>;
}

/// The plant's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantSettings {
    /// Waiting and realtime settings (`lockstep` selects the clock mode).
    pub task: TaskSettings,
    /// Ticks to run.
    pub ticks: u64,
    /// A cylinder whose newest command is older than this many ticks gets 0.
    pub stale_ticks: u64,
    /// Realtime: the fraction of the period after which the plant stops waiting for missing
    /// commands and applies what it has.
    pub command_deadline: f64,
    /// Lockstep: how long to wait for a participant's done report before dropping it.
    pub barrier_timeout: Duration,
    /// Realtime: how the plant's clock differs from a metronome (a simulated plant's, for
    /// testing; punctual by default).
    pub clock: ClockImperfection,
}

/// What the plant loop measured.
#[derive(Debug, Clone, Default)]
pub struct PlantReport {
    /// Ticks run.
    pub ticks: u64,
    /// Commands that missed their tick.
    pub late_commands: u64,
    /// Ticks that started more than half a period late.
    pub overruns: u64,
    /// Bad commands applied as 0, and commands for ticks not yet published.
    pub bad_commands: u64,
    /// Sampling instant − scheduled instant (realtime).
    pub period_error: LatencySummary,
    /// Sampling instant → the tick's commands applied.
    pub sensor_to_actuator: LatencySummary,
    /// True when a signal stopped the run.
    pub interrupted: bool,
}

/// Runs a plant: ports, start, clock, commands.
pub struct PlantRunner {
    rt: Runtime,
    life: Lifecycle,
    settings: PlantSettings,
    commands: Vec<Subscriber<Command>>,
    acks: Option<Subscriber<TickDone>>,
    control: Subscriber<RunControl>,
    finished: bool,
}

impl PlantRunner {
    /// Creates the node `role`, the command, done and run-control subscribers, and reports
    /// `STATE_STARTING`. The task creates its own state publisher on [`runtime`](Self::runtime).
    pub fn new(domain: &Domain, role: &str, settings: PlantSettings) -> Result<Self, RuntimeError> {
        let rt = Runtime::new(domain, role)?;
        // The plant is never a lockstep participant itself.
        let life = Lifecycle::new(&rt, false)?;
        // The plant waits for commands at most until the fallback deadline. Where a listener
        // could never wake that wait (lockstep drains them; a realtime wait of ≤ 10 ms is
        // polled to its end), the commands come without one, so the controllers' publishes
        // notify nobody: a system call less on each controller's critical path.
        let longest_wait = Duration::from_nanos(
            (settings.task.period_ns as f64 * settings.command_deadline.clamp(0.0, 1.0)) as u64,
        );
        let wakeups = !settings.task.lockstep && crate::listener_can_serve(longest_wait);
        let mut commands = Vec::with_capacity(N_CYLINDERS);
        for c in 0..N_CYLINDERS {
            let service = command_service(c);
            commands.push(match wakeups {
                true => rt.subscriber::<Command>(&service, ServiceQos::SINGLE, 8)?,
                false => rt.polled_subscriber::<Command>(&service, ServiceQos::SINGLE, 8)?,
            });
        }
        let acks = if settings.task.lockstep {
            Some(rt.subscriber::<TickDone>(TICK_DONE, ServiceQos::SHARED, 64)?)
        } else {
            None
        };
        let control = rt.subscriber::<RunControl>(RUN_CONTROL, ServiceQos::SINGLE, 4)?;
        Ok(Self {
            rt,
            life,
            settings,
            commands,
            acks,
            control,
            finished: false,
        })
    }

    /// The plant's node, for creating its publishers.
    pub fn runtime(&self) -> &Runtime {
        &self.rt
    }

    /// Reports ready, waits for the launcher's start, and runs `task` for the configured ticks
    /// (or until shutdown). Reports `STATE_DONE`, or `STATE_FAILED` on error.
    pub fn run<P: PlantTask>(mut self, task: &mut P) -> Result<PlantReport, RuntimeError> {
        let result = self.run_loop(task);
        self.finished = true;
        match &result {
            Ok(r) => {
                tracing::info!(
                    ticks = r.ticks,
                    late = r.late_commands,
                    overruns = r.overruns,
                    bad_commands = r.bad_commands,
                    "plant {}; period error {} | sensor→actuator {}",
                    if r.interrupted {
                        "stopped by signal"
                    } else {
                        "finished its run"
                    },
                    r.period_error,
                    r.sensor_to_actuator
                );
                self.life.done()?;
            }
            Err(_) => {
                let _ = self.life.failed();
            }
        }
        result
    }

    fn run_loop<P: PlantTask>(&mut self, task: &mut P) -> Result<PlantReport, RuntimeError> {
        let s = self.settings.clone();
        let lockstep = s.task.lockstep;
        // The plant sleeps on its deadlines whatever the strategy: always precise.
        let mut waiter = crate::task::enter_loop(&s.task, &mut self.life, true)?;

        // The launcher's start: by then every participant's subscribers exist.
        let start = loop {
            if self.rt.shutdown().requested() {
                return Ok(PlantReport {
                    interrupted: true,
                    ..PlantReport::default()
                });
            }
            if let Some(c) = self.control.recv_timeout(Duration::from_millis(100))? {
                if c.command == RUN_START {
                    break c;
                }
            }
            // A supervisor that subscribes later (a launcher on another host, through a
            // bridge) still sees this plant's READY.
            self.life.deliver_history()?;
        };
        let mut barrier = Barrier::new(start.participants as usize);
        let mut gate = CommandGate::new(s.stale_ticks);
        let period = s.task.period_ns;
        let fallback_ns = (period as f64 * s.command_deadline.clamp(0.0, 1.0)) as u64;
        let mut period_error = LatencyHistogram::new();
        let mut sensor_to_actuator = LatencyHistogram::new();
        let mut overruns = 0u64;
        let mut faults = 0u32;
        let mut applied = Selection {
            u: [0.0; N_CYLINDERS],
            tick: [TICK_NONE; N_CYLINDERS],
            recv_ns: [0; N_CYLINDERS],
            faults: 0,
        };
        let mut t_actuated = 0u64;
        let clock_ = PeriodicClock::start_imperfect(period, s.clock);
        tracing::info!(
            ticks = s.ticks,
            lockstep,
            participants = start.participants,
            wait = s.task.wait.name(),
            "plant running"
        );
        let mut ran = 0;
        for tick in 0..s.ticks {
            if self.rt.shutdown().requested() {
                break;
            }
            let deadline = if lockstep { 0 } else { clock_.deadline(tick) };
            if !lockstep {
                waiter.sleep_until(deadline);
            }
            let t_origin = clock::now_ns();
            if !lockstep {
                let late = t_origin.saturating_sub(deadline);
                period_error.record_ns(late);
                if late > period / 2 {
                    overruns += 1;
                    period_error.miss();
                }
            }
            let info = PlantTick {
                tick,
                t_origin_ns: t_origin,
                t_deadline_ns: deadline,
                applied,
                t_actuated_ns: t_actuated,
                late_commands: gate.late(),
                overruns,
            };
            task.sample(&info, faults).map_err(RuntimeError::Task)?;
            faults = 0;

            if let Some(acks) = self.acks.as_mut() {
                faults |= wait_barrier(&self.rt, acks, &mut barrier, tick, s.barrier_timeout)?;
                for (c, sub) in self.commands.iter_mut().enumerate() {
                    while let Some(cmd) = sub.try_recv()? {
                        gate.offer(c, cmd, clock::now_ns(), tick);
                    }
                }
            } else {
                let until = deadline.max(t_origin) + fallback_ns;
                for (c, sub) in self.commands.iter_mut().enumerate() {
                    // Take whatever is queued, then wait for this tick's command if missing.
                    while let Some(cmd) = sub.try_recv()? {
                        gate.offer(c, cmd, clock::now_ns(), tick);
                    }
                    while gate.awaits(c, tick) && !self.rt.shutdown().requested() {
                        match waiter.next_until(sub, Some(clock::now_ns()), until)? {
                            Some(cmd) => gate.offer(c, cmd, clock::now_ns(), tick),
                            None => break,
                        }
                    }
                }
            }
            t_actuated = clock::now_ns();
            applied = gate.select(tick);
            if applied.tick.iter().all(|t| *t == tick) {
                sensor_to_actuator.record_ns(t_actuated - t_origin);
            } else {
                sensor_to_actuator.miss();
            }
            task.actuate(tick, &applied.u).map_err(RuntimeError::Task)?;
            // Stale wake-ups of polled commands, cleared after actuation: off the critical path.
            for sub in self.commands.iter_mut() {
                waiter.after_message(sub)?;
            }
            self.life.deliver_history_now_and_then(tick)?;
            ran += 1;
        }
        Ok(PlantReport {
            ticks: ran,
            late_commands: gate.late(),
            overruns,
            bad_commands: gate.bad(),
            period_error: period_error.summary(),
            sensor_to_actuator: sensor_to_actuator.summary(),
            interrupted: self.rt.shutdown().requested(),
        })
    }
}

/// Waits until every lockstep participant reported tick `tick` done; drops the silent ones
/// after `timeout`. Returns fault bits.
fn wait_barrier(
    rt: &Runtime,
    acks: &mut Subscriber<TickDone>,
    barrier: &mut Barrier,
    tick: u64,
    timeout: Duration,
) -> Result<u32, RuntimeError> {
    let mut faults = 0;
    barrier.begin(tick);
    let start = std::time::Instant::now();
    while !barrier.complete() {
        if rt.shutdown().requested() {
            break;
        }
        let left = timeout.saturating_sub(start.elapsed());
        match acks.recv_timeout(left)? {
            Some(ack) => {
                barrier.offer(&ack);
            }
            None if start.elapsed() >= timeout => {
                if let BarrierOutcome::Dropped(who) = barrier.time_out() {
                    tracing::warn!(
                        tick,
                        ?who,
                        "lockstep participants stopped acknowledging; dropped"
                    );
                }
                faults |= FAULT_PARTICIPANT_LOST;
            }
            None => {}
        }
    }
    Ok(faults)
}

impl Drop for PlantRunner {
    fn drop(&mut self) {
        if !self.finished {
            let _ = self.life.failed();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::Header;

    fn cmd(tick: u64, u: f64) -> Command {
        Command {
            header: Header {
                tick,
                ..Header::default()
            },
            u,
            ..Command::default()
        }
    }

    #[test]
    fn fresh_commands_apply_stale_ones_go_to_zero() {
        let mut g = CommandGate::new(3);
        assert!(!g.complete(10));
        for c in 0..3 {
            g.offer(c, cmd(10, 40.0), 100 + c as u64, 10);
        }
        assert!(g.complete(10) && !g.complete(11));
        let s = g.select(10);
        assert_eq!(
            (s.u, s.tick, s.recv_ns, s.faults),
            ([40.0; 3], [10; 3], [100, 101, 102], 0)
        );
        assert_eq!(g.late(), 0);
        // Older commands never replace newer ones.
        g.offer(0, cmd(9, -10.0), 5, 10);
        assert_eq!(g.select(11).u[0], 40.0);
        assert_eq!(g.late(), 3);
        let s = g.select(14);
        assert_eq!(s.u, [0.0; 3]);
        assert_eq!(s.faults, FAULT_STALE_COMMANDS);
    }

    #[test]
    fn non_finite_and_out_of_range_commands_are_made_safe() {
        let mut g = CommandGate::new(3);
        g.offer(0, cmd(0, f64::NAN), 1, 0);
        g.offer(1, cmd(0, 250.0), 1, 0);
        g.offer(2, cmd(0, -100.0), 1, 0);
        let s = g.select(0);
        assert_eq!(s.u, [0.0, 0.0, -100.0]);
        assert_eq!(s.faults, FAULT_BAD_COMMAND);
        assert_eq!(g.bad(), 2);
    }

    #[test]
    fn a_command_from_the_future_is_refused_and_cannot_hide_real_ones() {
        let mut g = CommandGate::new(3);
        g.offer(0, cmd(1_000_000, 10.0), 1, 5);
        g.offer(0, cmd(5, 20.0), 2, 5);
        let s = g.select(5);
        assert_eq!((s.u[0], s.tick[0]), (20.0, 5));
        assert_eq!(s.faults & FAULT_BAD_COMMAND, FAULT_BAD_COMMAND);
        assert_eq!(g.select(6).faults & FAULT_BAD_COMMAND, 0, "flagged once");
    }

    #[test]
    fn a_silent_commander_is_not_waited_for() {
        let mut g = CommandGate::new(3);
        assert!(g.awaits(0, 0), "the start-up grace waits for everyone");
        g.offer(0, cmd(10, 1.0), 1, 10);
        assert!(!g.awaits(0, 10), "it has its command");
        assert!(
            g.awaits(0, 13),
            "a command 3 ticks old: still a live commander"
        );
        assert!(
            !g.awaits(0, 14),
            "silent beyond stale_ticks: not waited for"
        );
        assert!(!g.awaits(1, 14), "never heard of after the grace");
        g.offer(0, cmd(14, 1.0), 2, 14);
        assert!(g.awaits(0, 15), "back: waited for again");
    }

    #[test]
    fn a_huge_tick_does_not_overflow() {
        let mut g = CommandGate::new(u64::MAX);
        g.offer(0, cmd(u64::MAX - 1, 1.0), 1, u64::MAX - 1);
        assert_eq!(g.select(u64::MAX).u[0], 1.0);
    }
}
