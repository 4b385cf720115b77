//! What every xcav process shares.
//!
//! - [`Domain`]: the iceoryx2 configuration of one stack (its own file prefix), so that several
//!   stacks on one machine never see each other, plus removal of stale resources of dead nodes.
//! - [`Runtime`]: one iceoryx2 node per process and typed ports ([`Publisher`], [`Subscriber`])
//!   that stamp headers and pair every data service with an event service for sleeping waits.
//! - [`clock`]: CLOCK_MONOTONIC stamps and absolute-deadline sleeping for periodic loops.
//! - [`Shutdown`]: SIGINT/SIGTERM turned into a flag every loop checks.
//! - [`Lifecycle`]: readiness and life-cycle reporting plus lockstep tick acknowledgements.
//! - [`PeriodicClock`] and [`Barrier`]: a plant's two clock modes (realtime / lockstep).
//!
//! Waiting is event based: a subscriber sleeps on its listener with a timeout, so idle processes
//! burn no CPU on a 2-core machine; the compute on the tick path itself never blocks.

#![warn(missing_docs)]

pub mod clock;
mod domain;
mod lifecycle;
mod ports;
mod shutdown;
mod tick;

pub use domain::{Domain, DomainError};
pub use lifecycle::Lifecycle;
pub use ports::{Publisher, Runtime, ServiceQos, Subscriber};
pub use shutdown::Shutdown;
pub use tick::{Barrier, BarrierOutcome, PeriodicClock};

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
}

/// Initialises `tracing` for a process: human-readable lines on stderr, prefixed with the role,
/// filtered by `RUST_LOG` (default `info`).
pub fn init_logging(role: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .without_time()
        .try_init();
    tracing::debug!(role, "logging initialised");
}

/// Command-line arguments every stack process takes (the launcher passes them as environment).
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// The (resolved) stack file.
    #[arg(long, env = "XCAV_STACK")]
    pub stack: std::path::PathBuf,
    /// iceoryx2 domain of the stack.
    #[arg(long, env = "XCAV_DOMAIN")]
    pub domain: String,
    /// Acknowledge every tick on `xcav/sys/done` (lockstep mode).
    #[arg(long, env = "XCAV_LOCKSTEP", default_value_t = false)]
    pub lockstep: bool,
}
