//! The end-to-end tests: real processes over iceoryx2, each test in its own domain and temp
//! dir. One binary with a module per subject, so the stack is linked once and the default
//! `cargo test` keeps two tests running at a time; the long runs (`soak`) are `#[ignore]`d and
//! run by CI in a step of their own (`.ci/run`).

#[path = "../common/mod.rs"]
mod common;

mod anywhere;
mod bad_data;
mod bench_ipc;
mod bridge;
mod bringup;
mod conformance;
mod domains;
mod envelope;
mod evaluate;
mod examples;
mod faults;
mod foxglove;
mod latency;
mod pipeline;
mod soak;
mod stack;
mod start_order;
mod tools;
mod wire_faults;
mod wrappers;
