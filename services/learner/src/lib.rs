//! `xcav learner`: online adaptation of the three cylinder models.
//!
//! Per cylinder, [`CylinderLearner`] turns measured positions into the inverse-model sample the
//! controller's LMN stands for — (speed, acceleration, Δp_sys) → the command that produced them —
//! by estimating v and a with the causal filter, aligning the command by the model's dead time
//! plus the filter lag, and gating bad data (non-finite, inside the dead band, saturated, outside
//! the training box, missing command). Good samples update the local weighted RLS on the frozen
//! partition. [`run`] publishes the weights at a fixed tick rate and checkpoints them atomically.

#![warn(missing_docs)]

mod core;
pub mod guard;
mod service;

pub use crate::core::{CylinderLearner, Gate, GateCounts};
pub use guard::{GuardCounts, RollbackGuard, Scores, Verdict};
pub use service::{run, LearnerArgs};
