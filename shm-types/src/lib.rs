//! The xcav wire contract.
//!
//! Every message exchanged between xcav processes over iceoryx2 shared memory is defined here:
//! `#[repr(C)]`, [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend), fixed size, with a stable
//! cross-language type name (`xcav.v<CONTRACT_VERSION>.<Name>`) so that C, C++ or Python
//! iceoryx2 clients can open the same services, and the settings every service is created with
//! ([`qos`]). The definitions describe themselves ([`describe`]); `CONTRACT.md`, the C header
//! `include/xcav.h` and the Python module `python/xcav_contract.py` are generated from that
//! description ([`generate`]) and a test fails when a committed copy differs.
//!
//! Conventions: cylinders are indexed boom = 0, arm = 1, bucket = 2; lengths in m, speeds in m/s,
//! accelerations in m/s², pressures in bar, joystick commands in percent of full deflection
//! (−100..100). Booleans are `u32` (0 / 1) for C compatibility. Every message starts with a
//! [`Header`].

#![warn(missing_docs)]

/// The contract version as a literal, for `concat!` (type names).
#[doc(hidden)]
#[macro_export]
macro_rules! version {
    () => {
        5
    };
}

pub mod describe;
pub mod generate;
pub mod json;
mod messages;
mod names;
pub mod qos;

pub use messages::*;
pub use names::*;

describe::wire_consts! { LIMITS:
    /// Version of the wire contract. Bumped on any change of layout or meaning; it is part of
    /// every type name, so services of another version refuse to connect.
    pub const CONTRACT_VERSION: u32 = version!();
    /// Number of actuated cylinders (boom, arm, bucket; the tab cylinder is held fixed).
    pub const N_CYLINDERS: usize = 3;
    /// Maximum number of local linear models a [`Weights`] message carries.
    pub const MAX_WEIGHT_MODELS: usize = 128;
    /// Maximum number of parameters per local linear model on the wire (offset + up to 3 inputs).
    pub const MAX_WEIGHT_PARAMS: usize = 4;
    /// Maximum number of model features a [`Command`] reports.
    pub const MAX_FEATURES: usize = 4;
    /// "None" in a tick field (`PlantState::cmd_tick_applied`, `Command::setpoint_tick`).
    pub const TICK_NONE: u64 = u64::MAX;
}
