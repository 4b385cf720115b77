//! `xcav plant-sim`: the `excavator` plant model behind the plant contract.
//!
//! The plant's loop is the runtime's [`PlantRunner`](xcav_runtime::PlantRunner), the same one
//! a hardware plant uses: it owns the clock, collects each tick's commands and applies them as
//! soon as all three are in (or at the fallback deadline), with staleness. This crate adds only
//! the model: each tick it samples the simulated sensors, publishes `PlantState(k)` and
//! `PlantTruth(k)`, then applies the chosen commands and integrates one period at h = 1 ms.

#![warn(missing_docs)]

mod service;

pub use service::{measured_state, run, simulated_plant, PlantArgs};
