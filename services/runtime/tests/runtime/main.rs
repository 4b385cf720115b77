//! The runtime's integration tests: one binary with a module per subject, so the crate's
//! dependencies are linked once. The counting allocator counts per thread, so the
//! allocation-free claims hold with the tests running side by side.

#[global_allocator]
static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

mod barrier;
mod executor;
mod plant_loop;
mod ports;
