//! The benchmark's error type: every variant names what failed.

use std::time::Duration;

/// Errors of the benchmark library.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// An argument is out of range.
    #[error("invalid argument: {0}")]
    Args(String),
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {what}: {reason}")]
    Iceoryx {
        /// What was being done, naming the service or port.
        what: String,
        /// What iceoryx2 reported.
        reason: String,
    },
    /// A stack port failed.
    #[error(transparent)]
    Runtime(#[from] xcav_runtime::RuntimeError),
    /// An operating-system call failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A message did not arrive in time.
    #[error("{what}: nothing arrived within {after:?}")]
    Timeout {
        /// What was awaited.
        what: String,
        /// The bound that passed.
        after: Duration,
    },
    /// An echo carried the wrong sequence number (a lost or reordered message).
    #[error("{transport}: expected the echo of ping {expected}, got {got}")]
    Sequence {
        /// Transport name.
        transport: String,
        /// The ping sent.
        expected: u64,
        /// The echo received.
        got: u64,
    },
    /// The stamps of an echo are out of order (they share one clock, so this is a bug).
    #[error(
        "{transport}: stamps out of order: sent {t_send_ns} ns, received by the peer {t_recv_b_ns} ns, back {t_back_ns} ns"
    )]
    Stamps {
        /// Transport name.
        transport: String,
        /// Side A's send stamp.
        t_send_ns: u64,
        /// Side B's receive stamp.
        t_recv_b_ns: u64,
        /// Side A's receive stamp.
        t_back_ns: u64,
    },
    /// The peer process failed or misbehaved.
    #[error("peer `{command}`: {reason}")]
    Peer {
        /// The peer's command line.
        command: String,
        /// What went wrong.
        reason: String,
    },
    /// SIGINT or SIGTERM arrived.
    #[error("interrupted by a termination signal")]
    Interrupted,
}

impl BenchError {
    /// An `Io` error for `what`.
    pub fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> Self {
        let what = what.into();
        move |source| Self::Io { what, source }
    }

    /// An `Iceoryx` error for `what`, keeping iceoryx2's `Debug` text.
    pub fn iox<E: std::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> Self {
        let what = what.into();
        move |e| Self::Iceoryx {
            what,
            reason: format!("{e:?}"),
        }
    }
}
