//! The learner crate's integration tests, one binary (one link step) with a module per
//! subject: `cargo test -p xcav-learner --test learner -- MODULE::` runs one subject.

mod common;

mod guard;
mod no_alloc;
mod wire;
