//! What every xcav process shares.
//!
//! - [`Domain`]: the iceoryx2 configuration of one stack (its own file prefix), so that several
//!   stacks on one machine never see each other, plus removal of stale resources of dead nodes.
//! - [`Runtime`]: one iceoryx2 node per process and typed ports ([`Publisher`], [`Subscriber`])
//!   that stamp headers and pair every data service with an event service for sleeping waits.
//! - [`clock`]: CLOCK_MONOTONIC stamps and absolute-deadline sleeping for periodic loops.
//! - [`Shutdown`]: SIGINT/SIGTERM turned into a flag every loop checks.
//! - [`Lifecycle`]: readiness and life-cycle reporting plus the per-tick done reports (the
//!   lockstep acknowledgements).
//! - [`Task`] and [`Executor`]: the process loop, written once. A service supplies its tick
//!   logic; the executor owns realtime settings, readiness, waiting, receive stamps, done
//!   reports, latency statistics and shutdown.
//! - [`PlantTask`] and [`PlantRunner`]: the same for the plant, which owns the clock
//!   ([`PeriodicClock`] deadlines or the lockstep [`Barrier`]) and applies each tick's commands
//!   as soon as all three are in ([`CommandGate`]).
//! - [`WaitStrategy`] / [`Waiter`]: `block`, `spin`, `spin-yield` or `deadline`, per process.
//! - [`RealtimeSettings`]: scheduling policy and priority, affinity, `mlockall`, pre-faulted
//!   stack; refusals are reported, never fatal ([`Granted`]).
//! - [`LatencyHistogram`]: the one latency histogram (allocation free when recording).

#![warn(missing_docs)]

mod child;
pub mod clock;
mod domain;
pub mod introspect;
mod lifecycle;
mod plant;
mod ports;
mod realtime;
pub mod schedule;
mod shutdown;
pub mod stats;
mod task;
mod tick;
mod wait;

pub use child::die_with_parent;
pub use domain::{
    is_iceoryx2_name, owner_of, Cleanup, Domain, DomainError, NodeListError, RemovedOnDrop,
};
pub use lifecycle::{Lifecycle, HISTORY_EVERY_TICKS};
pub use plant::{
    CommandGate, PlantReport, PlantRunner, PlantSettings, PlantTask, PlantTick, Selection,
};
pub use ports::{listener_can_serve, HeldServices, Publisher, Runtime, ServiceQos, Subscriber};
pub use realtime::{remove_timer_slack, Granted, RealtimeSettings, SchedPolicy, MAX_PREFAULT_KIB};
pub use shutdown::Shutdown;
pub use stats::{LatencyHistogram, LatencySummary};
pub use task::{Executor, Task, TaskError, TaskReport, TaskSettings, TickInfo};
pub use tick::{
    tick_jitter, Barrier, BarrierOutcome, ClockImperfection, PeriodicClock, MAX_PARTICIPANTS,
};
pub use wait::{WaitCounts, WaitStrategy, Waiter};

/// Errors of the runtime layer. Every variant names the service or node concerned.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The domain name is not usable as an iceoryx2 prefix.
    #[error(transparent)]
    Domain(#[from] DomainError),
    /// Creating the node failed.
    #[error("cannot create iceoryx2 node `{node}`: {reason}")]
    Node {
        /// Node name.
        node: String,
        /// What iceoryx2 reported.
        reason: String,
    },
    /// Opening or creating a service or port failed.
    #[error("service `{service}`: {reason}")]
    Service {
        /// Service name.
        service: String,
        /// What iceoryx2 reported.
        reason: String,
    },
    /// Sending or receiving on a port failed.
    #[error("service `{service}`: {op} failed: {reason}")]
    Io {
        /// Service name.
        service: String,
        /// `send`, `receive`, `notify` or `wait`.
        op: &'static str,
        /// What iceoryx2 reported.
        reason: String,
    },
    /// Installing the signal handlers failed.
    #[error("cannot install signal handlers: {0}")]
    Signals(#[from] std::io::Error),
    /// The task's own logic failed.
    #[error("{0}")]
    Task(TaskError),
}
