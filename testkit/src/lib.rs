//! Test support shared by the xcav crates.
//!
//! [`CountingAllocator`] proves that a realtime path does not allocate. Install it as the global
//! allocator of a test binary and measure a closure with [`count_allocations`]:
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;
//!
//! let (_, n) = testkit::count_allocations(|| model.predict(&x));
//! assert_eq!(n, 0);
//! ```
//!
//! Only the thread inside `count_allocations` is counted, so the test harness and tests running
//! in parallel threads cannot disturb the result.
//!
//! [`fuzz`] holds what the crates' `tests/fuzz.rs` share: the case count, the mutations of real
//! input files and the check that an error names its file. [`contract_section`] reads a
//! section of the wire contract for the tests that check it against the code. [`Tmpfs`] is a
//! small file system that fills, for full-disk tests.

#![warn(missing_docs)]

mod contract;
pub mod fuzz;
mod tmpfs;

pub use contract::contract_section;
pub use tmpfs::Tmpfs;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    // Per thread, so that tests measuring in parallel threads never see each other's counts.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn armed() -> bool {
    ARMED.try_with(Cell::get).unwrap_or(false)
}

fn count_one() {
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

/// The system allocator, counting allocations and reallocations made by armed threads.
pub struct CountingAllocator;

// SAFETY: every call is forwarded unchanged to the system allocator; only a counter is added.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if armed() {
            count_one();
        }
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if armed() {
            count_one();
        }
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Runs `f` and returns its result with the number of heap allocations it made on this thread.
/// Only meaningful when [`CountingAllocator`] is the global allocator.
pub fn count_allocations<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = allocations();
    // Nested inside `arm`/`disarm` (or another count), counting goes on afterwards.
    let was_armed = ARMED.with(|a| a.replace(true));
    let result = f();
    ARMED.with(|a| a.set(was_armed));
    (result, allocations() - before)
}

/// Starts counting this thread's allocations (for loops whose steady state begins and ends
/// inside code under test). Returns the count so far; [`disarm`] returns the count since.
pub fn arm() -> usize {
    ARMED.with(|a| a.set(true));
    allocations()
}

/// Stops counting this thread's allocations; returns how many were made since `since` (the
/// value [`arm`] returned).
pub fn disarm(since: usize) -> usize {
    ARMED.with(|a| a.set(false));
    allocations() - since
}
