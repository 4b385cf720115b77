//! `xcav controller --cylinder boom|arm|bucket`: u = LMN(features) + position feedback, ±100 %.
//!
//! [`CylinderController`] is the pure, allocation-free tick computation (tested with a counting
//! allocator); [`run`] wires it to the ports: it evaluates on each plant state, swaps in learner
//! weights between ticks after a fingerprint check, and stamps every command with the weights
//! version it used. Inputs are checked against the machine file's sensor ranges first
//! ([`InputLimits`]): an implausible state is held for `plant.stale_ticks`, then the command is 0;
//! an unusable setpoint gives 0; every command says which in `input_faults`.

#![warn(missing_docs)]

mod core;
pub mod inverse;
pub mod pressure;
mod service;
pub mod time_warp;

pub use crate::core::{
    speed_loop_gain, CylinderController, Feature, InputFaultCounts, InputLimits, LoopSettings,
    ModelCheckError, WEIGHT_LIMIT_FACTOR,
};
pub use service::{guarded_command, load_model, run, ControllerArgs, Cylinder};
