//! The process loop, written once: a [`Task`] holds a service's tick logic; the [`Executor`]
//! owns everything around it — realtime settings, readiness, waiting, receive stamps, the
//! per-tick done report (the lockstep acknowledgement), latency statistics and shutdown.

use std::time::Duration;

use shm_types::{Header, Message};

use crate::realtime::remove_timer_slack;
use crate::{
    clock, Domain, LatencyHistogram, LatencySummary, Lifecycle, RealtimeSettings, Runtime,
    RuntimeError, Subscriber, WaitCounts, WaitStrategy, Waiter,
};

/// An error from a task's own logic.
pub type TaskError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// How a process runs: from its `[[process]]` entry and the `[run]` section of the stack.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TaskSettings {
    /// How it waits for its trigger.
    pub wait: WaitStrategy,
    /// Realtime settings to apply before the loop.
    pub realtime: RealtimeSettings,
    /// Control period [ns] (what `deadline` predicts with).
    pub period_ns: u64,
    /// Lockstep mode: every tick is acknowledged, and realtime settings are not applied (a
    /// lockstep run has no deadlines, and fixed priorities would only starve the peers).
    pub lockstep: bool,
}

/// When and how a tick started, for stamping what the task publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickInfo {
    /// The trigger's tick.
    pub tick: u64,
    /// The trigger's sensor sampling instant.
    pub t_origin_ns: u64,
    /// When this process received the trigger.
    pub t_recv_ns: u64,
}

impl TickInfo {
    /// A header for a message caused by this tick's trigger (`seq` and `t_pub_ns` are stamped
    /// by the publisher).
    pub fn header(&self) -> Header {
        Header {
            tick: self.tick,
            t_origin_ns: self.t_origin_ns,
            t_recv_ns: self.t_recv_ns,
            ..Header::default()
        }
    }
}

/// A service's tick logic. The trigger is the message whose arrival starts a tick (the plant
/// state for every participant of the stack).
pub trait Task {
    /// The trigger message type.
    type Trigger: Message;

    /// Handles one trigger. Must not block; on the realtime path it should not allocate.
    fn tick(&mut self, msg: &Self::Trigger, at: &TickInfo) -> Result<(), TaskError>;

    /// Realtime only: called after the process woke for tick `next_tick` and before it waits
    /// for that tick's trigger, to take in what can be taken in ahead of it (a controller's
    /// setpoint and weights). Whatever `tick` does must give the same result whether or not
    /// this ran (lockstep never calls it).
    fn prepare(&mut self, next_tick: u64) -> Result<(), TaskError> {
        let _ = next_tick;
        Ok(())
    }

    /// Called when no trigger came for a while (≈100 ms), e.g. to drain other topics.
    fn idle(&mut self) -> Result<(), TaskError> {
        Ok(())
    }

    /// Called once when the loop ends (shutdown requested), before `STATE_DONE`, with what the
    /// loop measured (e.g. the trigger's losses, for a recording's metadata).
    fn stop(&mut self, report: &TaskReport) -> Result<(), TaskError> {
        let _ = report;
        Ok(())
    }
}

/// What the loop measured, logged at the end and returned to the service.
#[derive(Debug, Clone, Default)]
pub struct TaskReport {
    /// Triggers handled.
    pub ticks: u64,
    /// Trigger published → received by this process.
    pub receive: LatencySummary,
    /// Trigger received → tick work done.
    pub work: LatencySummary,
    /// How the triggers were caught.
    pub waits: WaitCounts,
    /// Triggers lost to buffer overflow.
    pub lost: u64,
}

/// The longest a wait lasts before the loop checks for shutdown and calls [`Task::idle`].
const IDLE_AFTER: Duration = Duration::from_millis(100);

/// Runs one process: its node, life cycle and loop.
pub struct Executor {
    rt: Runtime,
    life: Lifecycle,
    settings: TaskSettings,
    finished: bool,
}

impl Executor {
    /// Creates the node `role` in `domain` (with SIGINT/SIGTERM handling) and reports
    /// `STATE_STARTING`.
    pub fn new(domain: &Domain, role: &str, settings: TaskSettings) -> Result<Self, RuntimeError> {
        Self::with_runtime(Runtime::new(domain, role)?, settings)
    }

    /// Like [`Executor::new`] on an existing node (e.g. one with a manual shutdown flag).
    pub fn with_runtime(rt: Runtime, settings: TaskSettings) -> Result<Self, RuntimeError> {
        let life = Lifecycle::new(&rt, settings.lockstep)?;
        Ok(Self {
            rt,
            life,
            settings,
            finished: false,
        })
    }

    /// The process's node, for creating ports.
    pub fn runtime(&self) -> &Runtime {
        &self.rt
    }

    /// The settings this executor runs with.
    pub fn settings(&self) -> &TaskSettings {
        &self.settings
    }

    /// Applies the realtime settings, reports ready, and runs `task` on every message of
    /// `trigger` until shutdown. Reports `STATE_DONE` (or `STATE_FAILED` on error).
    pub fn run<T: Task>(
        mut self,
        mut trigger: Subscriber<T::Trigger>,
        task: &mut T,
    ) -> Result<TaskReport, RuntimeError> {
        let result = self.run_loop(&mut trigger, task);
        self.finished = true;
        match &result {
            Ok(report) => {
                tracing::info!(
                    ticks = report.ticks,
                    lost = report.lost,
                    ready = report.waits.ready,
                    polled = report.waits.polled,
                    fell_back = report.waits.fell_back,
                    "stopped; trigger received {} | tick work {}",
                    report.receive,
                    report.work
                );
                self.life.done()?;
            }
            Err(_) => {
                let _ = self.life.failed();
            }
        }
        result
    }

    fn run_loop<T: Task>(
        &mut self,
        trigger: &mut Subscriber<T::Trigger>,
        task: &mut T,
    ) -> Result<TaskReport, RuntimeError> {
        let precise = matches!(self.settings.wait, WaitStrategy::Deadline { .. });
        let mut waiter = enter_loop(&self.settings, &mut self.life, precise)?;

        let mut receive = LatencyHistogram::new();
        let mut work = LatencyHistogram::new();
        let mut ticks = 0u64;
        let task_err = |e: TaskError| RuntimeError::Task(e);
        // Realtime: the done report, the statistics and the listener clean-up of tick k wait
        // until this process wakes for tick k+1 (ahead of the state), so they never delay the
        // peers that share its core right after tick k. Lockstep: the plant waits for the
        // report, so it goes out at once.
        let mut deferred: Option<(Header, u64, u64)> = None;
        while !self.rt.shutdown().requested() {
            waiter.doze();
            if let Some((h, t_recv, t_done)) = deferred.take() {
                self.finish_tick(&h, t_recv, t_done, &mut receive, &mut work)?;
                waiter.after_message(trigger)?;
                task.prepare(h.tick.saturating_add(1)).map_err(task_err)?;
            }
            let Some(msg) = waiter.next(trigger, IDLE_AFTER)? else {
                // Waiting for the run (or a stalled stack): a supervisor or bridge that
                // subscribed since still sees this process's READY.
                self.life.deliver_history()?;
                task.idle().map_err(task_err)?;
                continue;
            };
            let t_recv = clock::now_ns();
            let h = *msg.header();
            let at = TickInfo {
                tick: h.tick,
                t_origin_ns: h.t_origin_ns,
                t_recv_ns: t_recv,
            };
            task.tick(&msg, &at).map_err(task_err)?;
            let t_done = clock::now_ns();
            ticks += 1;
            if self.settings.lockstep {
                self.finish_tick(&h, t_recv, t_done, &mut receive, &mut work)?;
                waiter.after_message(trigger)?;
            } else {
                deferred = Some((h, t_recv, t_done));
            }
        }
        if let Some((h, t_recv, t_done)) = deferred.take() {
            self.finish_tick(&h, t_recv, t_done, &mut receive, &mut work)?;
        }
        let report = TaskReport {
            ticks,
            receive: receive.summary(),
            work: work.summary(),
            waits: waiter.counts(),
            lost: trigger.lost(),
        };
        task.stop(&report).map_err(task_err)?;
        Ok(report)
    }
}

/// What every loop does before its first wait: applies the realtime settings (realtime runs
/// only), removes the timer slack where sleeps must end on time (`precise`), and reports ready
/// with the wait strategy and what the OS granted.
pub(crate) fn enter_loop(
    s: &TaskSettings,
    life: &mut Lifecycle,
    precise: bool,
) -> Result<Waiter, RuntimeError> {
    let granted = if s.lockstep {
        crate::Granted::current()
    } else {
        s.realtime.apply()
    };
    if precise {
        remove_timer_slack();
    }
    life.ready(s.wait.code(), &granted)?;
    Ok(Waiter::new(s.wait, s.period_ns, s.lockstep))
}

impl Executor {
    /// The done report and statistics of one tick.
    fn finish_tick(
        &mut self,
        h: &Header,
        t_recv: u64,
        t_done: u64,
        receive: &mut LatencyHistogram,
        work: &mut LatencyHistogram,
    ) -> Result<(), RuntimeError> {
        self.life.tick_done(h.tick, h.t_origin_ns, t_recv, t_done)?;
        self.life.deliver_history_now_and_then(h.tick)?;
        receive.record_ns(t_recv.saturating_sub(h.t_pub_ns));
        work.record_ns(t_done.saturating_sub(t_recv));
        Ok(())
    }
}

impl Drop for Executor {
    fn drop(&mut self) {
        // Setup failed before `run`: say so, so the launcher does not wait for readiness.
        if !self.finished {
            let _ = self.life.failed();
        }
    }
}
