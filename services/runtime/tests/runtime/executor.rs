//! The executor's loop with every wait strategy (lockstep runs turn `deadline` and `after` into
//! `block`, so these run on a periodic publisher): each tick is delivered once, in order, stamped,
//! and the steady-state loop (wait, receive, tick, done report, statistics) allocates nothing of
//! its own. iceoryx2 0.10 allocates one small reference-counted block per loaned sample (its
//! `ChunkMutSharedState`, freed at send), so the count is pinned at exactly one per send.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use shm_types::{Command, Header, PlantState, PLANT_STATE};
use xcav_runtime::{
    clock, Domain, Executor, Publisher, RemovedOnDrop, Runtime, ServiceQos, Shutdown, Task,
    TaskError, TaskSettings, TickInfo, WaitStrategy,
};

const TICKS: u64 = 400;
const PERIOD_NS: u64 = 1_000_000;
/// Ticks before the allocation count starts (ports connect, histograms warm up).
const WARMUP: u64 = 50;
// The counted ticks include those on which the loop hands its life cycle's history to late
// subscribers: that must not allocate either.
const _: () = assert!(
    WARMUP < xcav_runtime::HISTORY_EVERY_TICKS && 2 * xcav_runtime::HISTORY_EVERY_TICKS < TICKS - 1
);

/// Answers every state with a command, counts allocations between WARMUP and the last tick.
struct Echo {
    out: Publisher<Command>,
    shutdown: Shutdown,
    seen: Vec<u64>,
    stamps_ok: bool,
    armed_at: usize,
    allocations: Arc<Mutex<Option<usize>>>,
}

impl Task for Echo {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        self.stamps_ok &= at.tick == st.header.tick
            && at.t_origin_ns == st.header.t_origin_ns
            && at.t_recv_ns >= st.header.t_pub_ns;
        // `seen` has its capacity already: pushing does not allocate.
        self.seen.push(at.tick);
        self.out.publish(Command {
            header: at.header(),
            u: 1.0,
            ..Command::default()
        })?;
        if at.tick == WARMUP {
            self.armed_at = testkit::arm();
        }
        if at.tick == TICKS - 1 {
            let n = testkit::disarm(self.armed_at);
            *self.allocations.lock().expect("lock") = Some(n);
            self.shutdown.request();
        }
        Ok(())
    }
}

fn run_with(strategy: WaitStrategy, tag: &str) {
    let domain = Domain::new(&format!("x{}_{tag}", std::process::id())).expect("domain");
    let _gone = RemovedOnDrop(domain.clone());
    let shutdown = Shutdown::manual();
    let rt = Runtime::with_shutdown(&domain, "echo", shutdown.clone()).expect("node");
    let settings = TaskSettings {
        wait: strategy,
        period_ns: PERIOD_NS,
        ..TaskSettings::default()
    };
    let exec = Executor::with_runtime(rt, settings).expect("executor");
    // Buffers deep enough that a test thread descheduled for a while on a loaded machine still
    // finds every tick (losses would be counted in `report.lost`).
    let states = exec
        .runtime()
        .subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 256)
        .expect("trigger");
    let allocations = Arc::new(Mutex::new(None));
    let mut task = Echo {
        out: exec
            .runtime()
            .publisher::<Command>("xcav/ctrl/boom/command", ServiceQos::SINGLE)
            .expect("out"),
        shutdown: shutdown.clone(),
        seen: Vec::with_capacity(TICKS as usize),
        stamps_ok: true,
        armed_at: 0,
        allocations: Arc::clone(&allocations),
    };

    // The "plant": a thread publishing one state per period on absolute deadlines.
    let plant_domain = domain.clone();
    let plant_shutdown = shutdown.clone();
    let plant = std::thread::spawn(move || {
        let rt = Runtime::with_shutdown(&plant_domain, "plant", plant_shutdown.clone())
            .expect("plant node");
        let mut out = rt
            .publisher::<PlantState>(PLANT_STATE, ServiceQos::SINGLE)
            .expect("state publisher");
        let mut cmds = rt
            .subscriber::<Command>("xcav/ctrl/boom/command", ServiceQos::SINGLE, 256)
            .expect("command subscriber");
        // Give the executor time to report ready and start waiting.
        std::thread::sleep(Duration::from_millis(50));
        let t0 = clock::now_ns();
        let mut answered = 0u64;
        for tick in 0..TICKS {
            let deadline = t0 + tick * PERIOD_NS;
            clock::sleep_until_ns(deadline);
            out.publish(PlantState {
                header: Header {
                    tick,
                    t_origin_ns: clock::now_ns(),
                    ..Header::default()
                },
                ..PlantState::default()
            })
            .expect("publish");
            while cmds.try_recv().expect("receive").is_some() {
                answered += 1;
            }
        }
        // Unblock a loop that missed the last tick, so the test fails instead of hanging.
        std::thread::sleep(Duration::from_millis(200));
        plant_shutdown.request();
        while cmds.try_recv().expect("receive").is_some() {
            answered += 1;
        }
        answered
    });

    let report = exec.run(states, &mut task).expect("loop");
    let answered = plant.join().expect("plant thread");
    let expected: Vec<u64> = (0..TICKS).collect();
    assert_eq!(
        task.seen, expected,
        "{strategy:?}: every tick once, in order"
    );
    assert!(
        task.stamps_ok,
        "{strategy:?}: tick info matches the trigger"
    );
    assert_eq!(
        answered, TICKS,
        "{strategy:?}: every command reached the plant"
    );
    assert_eq!(report.ticks, TICKS);
    assert_eq!(report.lost, 0);
    let w = report.waits;
    assert_eq!(w.ready + w.polled + w.fell_back, TICKS, "{w:?}");
    let n = allocations
        .lock()
        .expect("lock")
        .expect("the loop reached its last tick");
    // Counted from after tick WARMUP's command to after the last tick's: per tick one command
    // and one done report, each one iceoryx2 loan.
    let sends = 2 * (TICKS - 1 - WARMUP) as usize;
    assert_eq!(
        n, sends,
        "{strategy:?}: the loop allocated {n} times for {sends} sends (iceoryx2: one per loan)"
    );
}

#[test]
fn block_delivers_every_tick_allocating_only_in_iceoryx2_loans() {
    run_with(WaitStrategy::Block, "block");
}

#[test]
fn spin_delivers_every_tick_allocating_only_in_iceoryx2_loans() {
    run_with(WaitStrategy::Spin { max_spin_us: 2000 }, "spin");
}

#[test]
fn spin_yield_delivers_every_tick_allocating_only_in_iceoryx2_loans() {
    run_with(WaitStrategy::SpinYield { max_spin_us: 2000 }, "yield");
}

#[test]
fn deadline_delivers_every_tick_allocating_only_in_iceoryx2_loans() {
    run_with(
        WaitStrategy::Deadline {
            wake_early_us: 200,
            max_spin_us: 500,
            yield_to_peers: true,
        },
        "deadline",
    );
}

#[test]
fn after_delivers_every_tick_allocating_only_in_iceoryx2_loans() {
    // Wakes 0.3 ms after each state is due (the non-critical processes' strategy).
    run_with(WaitStrategy::After { delay_us: 300 }, "after");
}
