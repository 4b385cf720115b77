//! The counter counts what the armed thread allocates, and nothing of other threads.

#[global_allocator]
static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

#[test]
fn counts_the_armed_thread_only() {
    let (v, n) = testkit::count_allocations(|| vec![1u8; 64]);
    assert_eq!(v.len(), 64);
    assert_eq!(n, 1, "one allocation for one vector");
    let ((), n) = testkit::count_allocations(|| {
        std::thread::scope(|s| {
            s.spawn(|| vec![0u64; 1000]).join().ok();
        });
    });
    // Spawning allocates on this thread; the vector inside the other thread is not counted.
    let (_, spawn_only) = testkit::count_allocations(|| {
        std::thread::scope(|s| {
            s.spawn(|| ()).join().ok();
        })
    });
    assert_eq!(
        n, spawn_only,
        "the other thread's allocation was not counted"
    );
    let (x, n) = testkit::count_allocations(|| 2.0f64.sqrt());
    assert!(x > 1.4);
    assert_eq!(n, 0);
}
