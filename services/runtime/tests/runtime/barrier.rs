//! The lockstep barrier allocates nothing per tick: begin, offer every participant's ack,
//! complete — for a thousand ticks, with a participant dropped on the way.

use shm_types::{Header, Name32, TickDone};
use xcav_runtime::{Barrier, BarrierOutcome};

fn ack(name: &Name32, tick: u64) -> TickDone {
    TickDone {
        header: Header {
            tick,
            ..Header::default()
        },
        participant: *name,
        t_done_ns: 0,
    }
}

#[test]
fn the_barrier_allocates_nothing_per_tick() {
    let names: Vec<Name32> = [
        "planner",
        "ctrl-boom",
        "ctrl-arm",
        "ctrl-bucket",
        "learner",
        "recorder",
    ]
    .iter()
    .map(|n| Name32::new(n))
    .collect();
    let acks: Vec<Vec<TickDone>> = (0..1000u64)
        .map(|k| names.iter().map(|n| ack(n, k)).collect())
        .collect();
    let mut barrier = Barrier::new(names.len());
    // Warm-up tick: the participants become known.
    barrier.begin(0);
    for a in &acks[0] {
        barrier.offer(a);
    }
    assert!(barrier.complete());
    let (completed, n) = testkit::count_allocations(|| {
        let mut completed = 0;
        for k in 1..1000u64 {
            barrier.begin(k);
            for a in &acks[k as usize] {
                barrier.offer(a);
            }
            completed += usize::from(barrier.complete());
        }
        completed
    });
    assert_eq!(completed, 999, "every tick completes");
    assert_eq!(n, 0, "allocations in 999 ticks of the barrier");
    // A participant goes silent: the time-out (not the tick path) may allocate its report.
    barrier.begin(1000);
    for a in acks[999].iter().skip(1) {
        barrier.offer(&ack(&a.participant, 1000));
    }
    assert!(!barrier.complete());
    match barrier.time_out() {
        BarrierOutcome::Dropped(who) => assert_eq!(who, ["planner"]),
        other => panic!("{other:?}"),
    }
    assert_eq!(barrier.expected(), 5);
}
