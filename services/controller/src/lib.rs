//! `xcav controller --cylinder boom|arm|bucket`: u = LMN(features) + P feedback, ±100 %.
//!
//! [`CylinderController`] is the pure, allocation-free tick computation (tested with a counting
//! allocator); [`run`] wires it to the ports: it evaluates on each plant state, swaps in learner
//! weights between ticks after a fingerprint check, and stamps every command with the weights
//! version it used.

#![warn(missing_docs)]

mod core;
mod service;

pub use crate::core::{CylinderController, Feature, ModelCheckError};
pub use service::{load_model, run, ControllerArgs};
