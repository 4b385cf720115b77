//! Life-cycle reports and per-tick done reports.

use shm_types::{
    Header, Name32, Status, TickDone, STATE_DONE, STATE_FAILED, STATE_READY, STATE_STARTING,
    STATUS, TICK_DONE, WAIT_NONE,
};

use crate::{Granted, Publisher, Runtime, RuntimeError, ServiceQos};

/// How often a running process hands its life cycle's history to late subscribers [ticks].
pub const HISTORY_EVERY_TICKS: u64 = 100;

/// Reports this process's life cycle on `xcav/sys/status` and every finished tick on
/// `xcav/sys/done`.
pub struct Lifecycle {
    role: Name32,
    lockstep: bool,
    wait: u32,
    granted: Granted,
    status: Publisher<Status>,
    done: Publisher<TickDone>,
}

impl Lifecycle {
    /// Creates the ports and reports `STATE_STARTING`.
    pub fn new(rt: &Runtime, lockstep: bool) -> Result<Self, RuntimeError> {
        let mut done = rt.publisher(TICK_DONE, ServiceQos::SHARED)?;
        // Only the lockstep barrier waits for done reports; in realtime mode they are records.
        done.set_notify(lockstep);
        let mut me = Self {
            role: Name32::new(rt.role()),
            lockstep,
            wait: WAIT_NONE,
            granted: Granted::current(),
            status: rt.publisher(STATUS, ServiceQos::LIFECYCLE)?,
            done,
        };
        me.report(STATE_STARTING)?;
        Ok(me)
    }

    fn report(&mut self, state: u32) -> Result<(), RuntimeError> {
        let g = &self.granted;
        self.status.publish(Status {
            header: Header::default(),
            role: self.role,
            pid: std::process::id(),
            state,
            lockstep: u32::from(self.lockstep),
            wait: self.wait,
            sched_policy: g.policy.code(),
            sched_priority: u32::from(g.priority),
            rt_granted: g.granted,
            rt_refused: g.refused,
            cpu_mask: g.cpu_mask,
        })
    }

    /// All ports exist and the settings are applied: reports `STATE_READY` with the wait
    /// strategy (`WAIT_*`) and what the OS granted.
    pub fn ready(&mut self, wait: u32, granted: &Granted) -> Result<(), RuntimeError> {
        self.wait = wait;
        self.granted = granted.clone();
        self.report(STATE_READY)
    }

    /// Shows the reports so far to subscribers that joined since (see
    /// [`Publisher::deliver_history`]); called while the process waits to start.
    pub fn deliver_history(&self) -> Result<(), RuntimeError> {
        self.status.deliver_history()
    }

    /// While running: [`Lifecycle::deliver_history`] every [`HISTORY_EVERY_TICKS`] ticks, so
    /// a tool or bridge that subscribes mid-run sees every process's READY (within a second at
    /// the default 100 Hz). Called after a tick's work, off the critical path; with no new
    /// subscriber it is a counter comparison (no allocation, no system call: the executor's
    /// and the plant loop's counting-allocator tests span such ticks), and a new one costs its
    /// connection once, as on any other topic.
    pub fn deliver_history_now_and_then(&self, tick: u64) -> Result<(), RuntimeError> {
        match tick % HISTORY_EVERY_TICKS {
            0 => self.deliver_history(),
            _ => Ok(()),
        }
    }

    /// The process finished its work.
    pub fn done(&mut self) -> Result<(), RuntimeError> {
        self.report(STATE_DONE)
    }

    /// The process is leaving because of an error.
    pub fn failed(&mut self) -> Result<(), RuntimeError> {
        self.report(STATE_FAILED)
    }

    /// Reports that the work for `tick` (triggered by a message received at `t_recv_ns`) was
    /// done at `t_done_ns`. In lockstep mode this is the acknowledgement the plant's barrier
    /// waits for.
    pub fn tick_done(
        &mut self,
        tick: u64,
        t_origin_ns: u64,
        t_recv_ns: u64,
        t_done_ns: u64,
    ) -> Result<(), RuntimeError> {
        self.done.publish(TickDone {
            header: Header {
                tick,
                t_origin_ns,
                t_recv_ns,
                ..Header::default()
            },
            participant: self.role,
            t_done_ns,
        })
    }

    /// True when this process takes part in the lockstep barrier.
    pub fn lockstep(&self) -> bool {
        self.lockstep
    }
}
