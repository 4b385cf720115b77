//! The xcav wire contract.
//!
//! Every message exchanged between xcav processes over iceoryx2 shared memory is defined here:
//! `#[repr(C)]`, [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend), fixed size, with a stable
//! cross-language type name (`#[type_name]`) so that C, C++ or Python iceoryx2 clients can open
//! the same services. `CONTRACT.md` in this crate documents every field, unit and byte offset; the
//! `layout` test pins them.
//!
//! Conventions: cylinders are indexed boom = 0, arm = 1, bucket = 2; lengths in m, speeds in m/s,
//! accelerations in m/s², pressures in bar, joystick commands in percent of full deflection
//! (−100..100). Booleans are `u32` (0 / 1) for C compatibility. Every message starts with a
//! [`Header`].

#![warn(missing_docs)]

mod messages;
mod names;

pub use messages::*;
pub use names::*;

/// Version of the wire contract. Bumped on any change of layout or meaning; services with a
/// different contract version refuse to talk (the version is part of every type name).
pub const CONTRACT_VERSION: u32 = 2;

/// Number of actuated cylinders (boom, arm, bucket; the tab cylinder is held fixed).
pub const N_CYLINDERS: usize = 3;

/// Maximum number of local linear models a [`Weights`] message carries.
pub const MAX_WEIGHT_MODELS: usize = 128;

/// Maximum number of parameters per local linear model on the wire (offset + up to 3 inputs).
pub const MAX_WEIGHT_PARAMS: usize = 4;

/// Maximum number of model features a [`Command`] reports.
pub const MAX_FEATURES: usize = 4;
