//! Readiness / life-cycle reports and lockstep acknowledgements.

use shm_types::{
    Header, Name32, Status, TickDone, STATE_DONE, STATE_FAILED, STATE_READY, STATE_STARTING,
    STATUS, TICK_DONE,
};

use crate::{Publisher, Runtime, RuntimeError, ServiceQos};

/// Reports this process's life cycle on `xcav/sys/status` and, in lockstep mode, acknowledges
/// finished ticks on `xcav/sys/done`.
pub struct Lifecycle {
    role: Name32,
    lockstep: bool,
    status: Publisher<Status>,
    done: Publisher<TickDone>,
}

impl Lifecycle {
    /// Creates the ports and reports `STATE_STARTING`.
    pub fn new(rt: &Runtime, lockstep: bool) -> Result<Self, RuntimeError> {
        let mut me = Self {
            role: Name32::new(rt.role()),
            lockstep,
            status: rt.publisher(STATUS, ServiceQos::SHARED)?,
            done: rt.publisher(TICK_DONE, ServiceQos::SHARED)?,
        };
        me.report(STATE_STARTING)?;
        Ok(me)
    }

    fn report(&mut self, state: u32) -> Result<(), RuntimeError> {
        self.status.publish(Status {
            header: Header::default(),
            role: self.role,
            pid: std::process::id(),
            state,
            lockstep: u32::from(self.lockstep),
            reserved: 0,
        })
    }

    /// All ports exist; the process is waiting for data.
    pub fn ready(&mut self) -> Result<(), RuntimeError> {
        self.report(STATE_READY)
    }

    /// The process finished its work.
    pub fn done(&mut self) -> Result<(), RuntimeError> {
        self.report(STATE_DONE)
    }

    /// The process is leaving because of an error.
    pub fn failed(&mut self) -> Result<(), RuntimeError> {
        self.report(STATE_FAILED)
    }

    /// Acknowledges tick `tick` (only in lockstep mode; a no-op in realtime mode).
    pub fn ack(&mut self, tick: u64, t_origin_ns: u64) -> Result<(), RuntimeError> {
        if !self.lockstep {
            return Ok(());
        }
        self.done.publish(TickDone {
            header: Header {
                tick,
                t_origin_ns,
                ..Header::default()
            },
            participant: self.role,
        })
    }

    /// True when this process takes part in the lockstep barrier.
    pub fn lockstep(&self) -> bool {
        self.lockstep
    }
}
