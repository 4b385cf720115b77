//! The lomonet crate's integration tests, one binary (one link step) with a module per
//! subject: `cargo test -p lomonet --test lomonet -- MODULE::` runs one subject.

mod common;

mod accuracy;
mod alloc;
mod cli;
mod files;
mod fuzz;
mod props;
mod rls;
mod wls_nalgebra;
