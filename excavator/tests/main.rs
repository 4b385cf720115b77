//! The excavator crate's integration tests, one binary (one link step) with a module per
//! subject: `cargo test -p excavator --test excavator -- MODULE::` runs one subject.

mod default_machines;
mod dynamics;
mod estimation;
mod fuzz;
mod kinematics;
mod no_alloc;
mod plant;
