//! The controller crate's integration tests, one binary (one link step) with a module per
//! subject: `cargo test -p xcav-controller --test controller -- MODULE::` runs one subject.

mod dead_band;
mod feedback;
mod inputs;
mod no_alloc;
