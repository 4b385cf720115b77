//! The plant's loop (`PlantRunner`) in both clock modes: every tick sampled once and answered,
//! the commands applied as soon as all three are in, and the steady-state loop (deadline
//! sleep, sampling, command wait, barrier, selection, actuation, statistics) allocating nothing
//! of its own: one allocation per state sent, iceoryx2's per-loan block (see `executor.rs`).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use shm_types::*;
use xcav_runtime::{
    clock, Domain, PlantRunner, PlantSettings, PlantTask, PlantTick, Publisher, RemovedOnDrop,
    Runtime, ServiceQos, Shutdown, TaskError, TaskSettings, WaitStrategy,
};

const TICKS: u64 = 300;
const PERIOD_NS: u64 = 2_000_000;
/// Ticks before the allocation count starts.
const WARMUP: u64 = 50;
// The counted ticks include those on which the loop hands its life cycle's history to late
// subscribers: that must not allocate either.
const _: () = assert!(
    WARMUP < xcav_runtime::HISTORY_EVERY_TICKS && 2 * xcav_runtime::HISTORY_EVERY_TICKS < TICKS - 1
);

/// Publishes a state per tick; counts allocations from tick WARMUP's state to the last one's.
struct Plant {
    out: Publisher<PlantState>,
    applied: Vec<[u64; N_CYLINDERS]>,
    armed_at: usize,
    allocations: Arc<Mutex<Option<usize>>>,
}

impl PlantTask for Plant {
    fn sample(&mut self, tick: &PlantTick, faults: u32) -> Result<(), TaskError> {
        let mut state = PlantState {
            faults,
            ..PlantState::default()
        };
        tick.stamp(&mut state);
        // `applied` has its capacity already: pushing does not allocate.
        self.applied.push(state.cmd_tick_applied);
        self.out
            .publish(state)
            .map_err(|e| -> TaskError { Box::new(e) })?;
        if tick.tick == WARMUP {
            self.armed_at = testkit::arm();
        }
        if tick.tick == TICKS - 1 {
            *self.allocations.lock().expect("lock") = Some(testkit::disarm(self.armed_at));
        }
        Ok(())
    }

    fn actuate(&mut self, _tick: u64, _u: &[f64; N_CYLINDERS]) -> Result<(), TaskError> {
        Ok(())
    }
}

fn run(lockstep: bool, tag: &str) {
    let domain = Domain::new(&format!("pl{}_{tag}", std::process::id())).expect("domain");
    let _gone = RemovedOnDrop(domain.clone());
    let settings = PlantSettings {
        task: TaskSettings {
            wait: WaitStrategy::Block,
            period_ns: PERIOD_NS,
            lockstep,
            ..TaskSettings::default()
        },
        ticks: TICKS,
        stale_ticks: 5,
        command_deadline: 0.9,
        barrier_timeout: Duration::from_secs(10),
        clock: Default::default(),
    };
    let runner = PlantRunner::new(&domain, "plant", settings).expect("plant");
    let allocations = Arc::new(Mutex::new(None));
    let mut plant = Plant {
        out: runner
            .runtime()
            .publisher(PLANT_STATE, ServiceQos::SINGLE)
            .expect("state publisher"),
        applied: Vec::with_capacity(TICKS as usize),
        armed_at: 0,
        allocations: Arc::clone(&allocations),
    };

    // Three controllers in one thread: a command per cylinder for every state, then (lockstep)
    // the done report; it starts the run as the launcher does.
    let stop = Shutdown::manual();
    let controllers = {
        let domain = domain.clone();
        let stop = stop.clone();
        std::thread::spawn(move || {
            let rt = Runtime::with_shutdown(&domain, "controllers", stop.clone()).expect("node");
            let mut states = rt
                .subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 256)
                .expect("states");
            let mut commands: Vec<Publisher<Command>> = (0..N_CYLINDERS)
                .map(|c| {
                    rt.publisher(&command_service(c), ServiceQos::SINGLE)
                        .expect("cmd")
                })
                .collect();
            let mut done = rt
                .publisher::<TickDone>(TICK_DONE, ServiceQos::SHARED)
                .expect("done");
            let mut control = rt
                .publisher::<RunControl>(RUN_CONTROL, ServiceQos::SINGLE)
                .expect("control");
            std::thread::sleep(Duration::from_millis(100));
            control
                .publish(RunControl {
                    command: RUN_START,
                    participants: u32::from(lockstep),
                    ..RunControl::default()
                })
                .expect("start");
            let mut answered = 0;
            while answered < TICKS && !stop.requested() {
                let Some(s) = states
                    .recv_timeout(Duration::from_secs(5))
                    .expect("receive")
                else {
                    break;
                };
                let header = Header {
                    tick: s.header.tick,
                    t_origin_ns: s.header.t_origin_ns,
                    t_recv_ns: clock::now_ns(),
                    ..Header::default()
                };
                for (c, out) in commands.iter_mut().enumerate() {
                    out.publish(Command {
                        header,
                        cylinder: c as u32,
                        setpoint_tick: TICK_NONE,
                        ..Command::default()
                    })
                    .expect("command");
                }
                if lockstep {
                    done.publish(TickDone {
                        header,
                        participant: Name32::new("controllers"),
                        t_done_ns: clock::now_ns(),
                    })
                    .expect("done");
                }
                answered += 1;
            }
            answered
        })
    };

    let report = runner.run(&mut plant).expect("plant loop");
    stop.request();
    let answered = controllers.join().expect("controllers");
    assert_eq!((report.ticks, answered), (TICKS, TICKS), "{tag}");
    assert_eq!(report.bad_commands, 0);
    // Each state reports the previous tick's commands applied, for every cylinder.
    let late = plant
        .applied
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(k, a)| a.iter().any(|t| *t != *k as u64 - 1))
        .count();
    if lockstep {
        assert_eq!(late, 0, "lockstep applies every tick's own commands");
    } else {
        // Realtime on a shared machine: a descheduled controller thread may miss a tick.
        assert!(
            late < 10,
            "{late} of {TICKS} ticks without their own commands"
        );
    }
    let n = allocations
        .lock()
        .expect("lock")
        .expect("the loop reached its last tick");
    let sends = (TICKS - 1 - WARMUP) as usize;
    assert_eq!(
        n, sends,
        "{tag}: the plant loop allocated {n} times for {sends} states sent (iceoryx2: one per loan)"
    );
    drop(plant);
    domain.remove_management_segment();
}

#[test]
fn the_realtime_plant_loop_applies_commands_and_allocates_only_in_iceoryx2_loans() {
    run(false, "rt");
}

#[test]
fn the_lockstep_plant_loop_applies_commands_and_allocates_only_in_iceoryx2_loans() {
    run(true, "ls");
}

/// Where the plant's wait for commands is polled to its end (a fallback deadline of ≤ 10 ms,
/// or lockstep), its command subscribers have no listener, so a controller's publish wakes
/// nobody — no system call on the controller's critical path; where the wait can sleep on a
/// listener (a 20 ms period), the listener is there.
#[test]
fn commands_wake_the_plant_only_where_its_wait_can_sleep_on_them() {
    for (period_ms, lockstep, listeners) in [(10, false, 0), (10, true, 0), (20, false, 1)] {
        let tag = format!("pw{}_{period_ms}_{lockstep}", std::process::id());
        let domain = Domain::new(&tag).expect("domain");
        let settings = PlantSettings {
            task: TaskSettings {
                period_ns: period_ms * 1_000_000,
                lockstep,
                ..TaskSettings::default()
            },
            ticks: 1,
            stale_ticks: 5,
            command_deadline: 0.9,
            barrier_timeout: Duration::from_secs(1),
            clock: Default::default(),
        };
        let runner = PlantRunner::new(&domain, "plant", settings).expect("plant");
        let rt = Runtime::new(&domain, "ctrl").expect("node");
        let mut out = rt
            .publisher::<Command>(&command_service(0), ServiceQos::SINGLE)
            .expect("command publisher");
        out.publish(Command::default()).expect("publish");
        assert_eq!(out.notified(), listeners, "{tag}: listeners woken");
        drop((out, rt, runner));
        domain.remove_management_segment();
    }
}
