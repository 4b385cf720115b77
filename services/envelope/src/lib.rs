//! The safety envelope: what every process that publishes commands (the controllers, the
//! exciter) applies to each command before it leaves, whatever computed it.
//!
//! - [`WorkspaceCheck`]: the machine description's `[workspace]` (stroke margins, the TCP above
//!   the ground plane, the TCP and the bucket pin clear of the cab, the reach). A command whose
//!   motion takes the measured pose further out of it is zeroed: the sign of the cylinder's
//!   contribution to the violated coordinate, through the kinematics' Jacobian, decides. The
//!   planner checks whole plans against it ([`WorkspaceCheck::check_pose`]).
//! - [`CommandLimiter`]: the description's `[limits]` (|command|, its slew, the ramp-in after
//!   the run starts and after the enable returns) and the operator's gate (commands are 0 while
//!   disabled or after an emergency stop).
//!
//! Each event is a bit of `ENVELOPE_*` in the command's `envelope` field. Everything on the
//! tick path is allocation free (`tests/no_alloc.rs`).

#![warn(missing_docs)]

mod limiter;
mod workspace;

pub use limiter::{CommandLimiter, Gate, OperatorGate};
pub use workspace::{Violation, WorkspaceCheck};

use excavator::MachineDescription;
use shm_types::{Operator, N_CYLINDERS};

/// Number of `ENVELOPE_*` bits.
pub const ENVELOPE_BIT_COUNT: usize = 9;

/// The names of the `ENVELOPE_*` bits, lowest first (for logs and summaries).
pub const ENVELOPE_BIT_NAMES: [&str; ENVELOPE_BIT_COUNT] = [
    "command limit",
    "slew limit",
    "ramp-in",
    "stroke margin",
    "ground",
    "cab",
    "reach",
    "disabled",
    "e-stop",
];

/// The whole safety envelope of one command publisher, for any of the three cylinders: the
/// workspace, each cylinder's command limits and the operator's gate. The one mechanism every
/// process that publishes commands applies. Allocation free.
#[derive(Debug, Clone)]
pub struct Envelope {
    workspace: WorkspaceCheck,
    limiters: [CommandLimiter; N_CYLINDERS],
    gate: OperatorGate,
    counts: [u64; ENVELOPE_BIT_COUNT],
}

impl Envelope {
    /// The envelope of `machine` at the stack's period [s]; `operator_timeout_s`: the
    /// dead-man's timeout when the stack requires the operator's enable (`[operator]`).
    pub fn new(
        machine: &MachineDescription,
        period_s: f64,
        operator_timeout_s: Option<f64>,
    ) -> Self {
        Envelope {
            workspace: WorkspaceCheck::new(machine),
            limiters: std::array::from_fn(|_| CommandLimiter::new(&machine.limits, period_s)),
            gate: OperatorGate::new(operator_timeout_s),
            counts: [0; ENVELOPE_BIT_COUNT],
        }
    }

    /// The workspace shrunk by `margin_m` [m] ([`WorkspaceCheck::with_margin`]).
    pub fn with_margin(mut self, margin_m: f64) -> Self {
        self.workspace = self.workspace.with_margin(margin_m);
        self
    }

    /// Takes in an operator message received at `now_ns` [CLOCK_MONOTONIC ns].
    pub fn offer_operator(&mut self, msg: &Operator, now_ns: u64) {
        self.gate.offer(msg, now_ns);
    }

    /// The command to publish for cylinder `i` wanting `u` [%] at the measured lengths `s` [m]
    /// at `now_ns`, and the `ENVELOPE_*` bits of what the envelope did (0: `u` unchanged). Call
    /// it once per tick per cylinder.
    pub fn apply(&mut self, i: usize, s: [f64; 3], u: f64, now_ns: u64) -> (f64, u32) {
        let blocked = self.workspace.blocks(s, i, u);
        let wanted = if blocked != 0 { 0.0 } else { u };
        let gate = self.gate.gate(now_ns);
        let (out, limited) = match self.limiters.get_mut(i) {
            Some(l) => l.limit(wanted, gate),
            None => (0.0, shm_types::ENVELOPE_STROKE),
        };
        let flags = blocked | limited;
        for (bit, count) in self.counts.iter_mut().enumerate() {
            if flags & (1 << bit) != 0 {
                *count += 1;
            }
        }
        (out, flags)
    }

    /// The counts as `name: n` for the bits that acted (`none` when none did), for the stop
    /// message.
    pub fn summary(&self) -> String {
        let acted: Vec<String> = ENVELOPE_BIT_NAMES
            .iter()
            .zip(&self.counts)
            .filter(|(_, n)| **n > 0)
            .map(|(name, n)| format!("{name}: {n}"))
            .collect();
        if acted.is_empty() {
            "none".into()
        } else {
            acted.join(", ")
        }
    }

    /// Commands changed per `ENVELOPE_*` bit (in [`ENVELOPE_BIT_NAMES`] order).
    pub fn counts(&self) -> &[u64; ENVELOPE_BIT_COUNT] {
        &self.counts
    }
}
