//! Raw iceoryx2: one publish-subscribe service per direction (`<stem>/ping`, `<stem>/pong`),
//! plus an event service per direction for the modes that sleep. Every frame is written in
//! place in the loaned sample and read in place from the received one: a 1 MiB frame is never
//! copied, only its 24-byte head is touched.

use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use xcav_runtime::{clock, Domain, Shutdown};

use crate::frame::{Frame, Payload, Stamps, SEQ_STOP};
use crate::measure::{ping_pong, spin_until, Echo, Recorded};
use crate::{signal_ready, BenchError, Ctx, PeerArgs, Transport};

type Svc = ipc::Service;

/// Longest single listener sleep, so shutdown and the overall bound are checked regularly.
const WAIT_SLICE: Duration = Duration::from_millis(50);
/// Subscriber buffer: one frame is in flight per direction; one more slot is slack.
const BUFFER: usize = 2;

/// An iceoryx2 node in `domain` that leaves signals to us (our `Shutdown` flag).
pub fn node(domain: &Domain, name: &str) -> Result<Node<Svc>, BenchError> {
    let what = format!("node `{name}` in domain `{}`", domain.name());
    let n: NodeName = name.try_into().map_err(BenchError::iox(&what))?;
    NodeBuilder::new()
        .name(&n)
        .config(domain.config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(BenchError::iox(what))
}

/// What [`clean_up`] removed.
#[derive(Debug, Default)]
pub struct Leftovers {
    /// Dead nodes whose resources iceoryx2 removed.
    pub stale_nodes: usize,
    /// Dead nodes whose resources iceoryx2 could not remove (their files go with `paths`).
    pub failed_nodes: usize,
    /// Files or directories with the domain's prefix removed afterwards.
    pub paths: Vec<std::path::PathBuf>,
}

/// Removes what a killed peer left in `domain`: stale nodes (and their services) through
/// iceoryx2, then any file still carrying the domain's prefix (it is unique to this run).
pub fn clean_up(domain: &Domain) -> Leftovers {
    // Should iceoryx2 fail to list the nodes, the prefix sweep below still removes the files.
    let nodes = domain.remove_stale_resources().unwrap_or_else(|e| {
        eprintln!("xcav bench: {e}; removing the domain's files directly");
        xcav_runtime::Cleanup::default()
    });
    let paths = domain.remove_leftover_files();
    Leftovers {
        stale_nodes: nodes.removed,
        failed_nodes: nodes.failed,
        paths,
    }
}

/// Cleans up after earlier benchmark runs whose side A was killed (SIGKILL leaves its node and
/// the domain's files behind): for every domain `bench<pid>` whose pid is gone, iceoryx2
/// removes the dead nodes, and the files (and the run's temporary directory) go only once no
/// live node is left in it. Returns the domains cleaned.
pub fn clean_dead_runs() -> Vec<String> {
    let mut names = std::collections::BTreeSet::new();
    let root =
        String::from_utf8_lossy(Config::default().global.root_path().as_bytes()).into_owned();
    let nodes = std::path::Path::new(&root).join("nodes");
    for dir in [std::path::Path::new("/dev/shm"), nodes.as_path()] {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        for e in entries.flatten() {
            let file = e.file_name().to_string_lossy().into_owned();
            // Exactly `bench<pid>`'s files: a domain `bench<pid>_x` is someone else's.
            let pid = xcav_runtime::owner_of(&file).and_then(|d| {
                let pid = d.strip_prefix("bench")?.parse::<u32>().ok()?;
                (d == format!("bench{pid}")).then_some(pid)
            });
            if let Some(pid) = pid.filter(|&p| p != std::process::id()) {
                names.insert(pid);
            }
        }
    }
    let mut cleaned = Vec::new();
    for pid in names {
        if std::path::Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        let Ok(domain) = Domain::new(&format!("bench{pid}")) else {
            continue;
        };
        if let Err(e) = domain.remove_stale_resources() {
            eprintln!("xcav bench: {e}");
        }
        if domain.live_nodes() == Some(0) {
            clean_up(&domain);
            // The run's socket directory (see `TempDir`), if it is still there.
            let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("xcav-bench-{pid}")));
            cleaned.push(domain.name().to_string());
        }
    }
    cleaned
}

/// One side's ports of a cell.
pub struct Ports<const N: usize> {
    what: String,
    tx: Publisher<Svc, Frame<N>, ()>,
    rx: Subscriber<Svc, Frame<N>, ()>,
    notifier: Option<Notifier<Svc>>,
    listener: Option<Listener<Svc>>,
}

fn service_name(name: &str) -> Result<ServiceName, BenchError> {
    name.try_into()
        .map_err(BenchError::iox(format!("service name `{name}`")))
}

impl<const N: usize> Ports<N> {
    /// Opens (side A creates) `<stem>/ping` and `<stem>/pong`: A publishes pings and
    /// subscribes to pongs, B the other way round. With `events`, each direction also gets an
    /// event service whose notifier wakes the receiver's listener.
    pub fn open(
        node: &Node<Svc>,
        stem: &str,
        side_a: bool,
        events: bool,
    ) -> Result<Self, BenchError> {
        let (out, inn) = if side_a {
            ("ping", "pong")
        } else {
            ("pong", "ping")
        };
        let pubsub = |dir: &str| {
            let name = format!("{stem}/{dir}");
            node.service_builder(&service_name(&name)?)
                .publish_subscribe::<Frame<N>>()
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(2)
                .history_size(0)
                .subscriber_max_buffer_size(BUFFER)
                .subscriber_max_borrowed_samples(1)
                .open_or_create()
                .map_err(BenchError::iox(format!(
                    "service `{name}` ({} B)",
                    size_of::<Frame<N>>()
                )))
        };
        let tx = pubsub(out)?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(BenchError::iox(format!("publisher on `{stem}/{out}`")))?;
        let rx = pubsub(inn)?
            .subscriber_builder()
            .buffer_size(BUFFER)
            .create()
            .map_err(BenchError::iox(format!("subscriber on `{stem}/{inn}`")))?;
        let (mut notifier, mut listener) = (None, None);
        if events {
            let event = |dir: &str| {
                let name = format!("{stem}/{dir}/event");
                node.service_builder(&service_name(&name)?)
                    .event()
                    .max_notifiers(1)
                    .max_listeners(1)
                    .max_nodes(2)
                    .open_or_create()
                    .map_err(BenchError::iox(format!("event service `{name}`")))
            };
            notifier = Some(
                event(out)?
                    .notifier_builder()
                    .create()
                    .map_err(BenchError::iox(format!("notifier on `{stem}/{out}/event`")))?,
            );
            listener = Some(
                event(inn)?
                    .listener_builder()
                    .create()
                    .map_err(BenchError::iox(format!("listener on `{stem}/{inn}/event`")))?,
            );
        }
        Ok(Self {
            what: stem.to_string(),
            tx,
            rx,
            notifier,
            listener,
        })
    }

    /// Sends a frame whose head is `s`, written in place; notifies when events are on.
    pub fn send(&self, s: Stamps) -> Result<(), BenchError> {
        let mut sample = self
            .tx
            .loan_uninit()
            .map_err(BenchError::iox(format!("{}: loan", self.what)))?;
        let frame: *mut Frame<N> = sample.payload_mut().as_mut_ptr();
        // SAFETY: `frame` points to the aligned payload of the chunk we hold on loan, valid for
        // writes of `Frame<N>`.
        unsafe { Frame::write_head(frame, s) };
        // SAFETY: the chunk lies in a shared-memory segment the OS mapped zero-filled, so every
        // byte is initialised memory (zeros or an earlier frame), and every bit pattern is a
        // valid `Frame` (u64 head, u8 filler). The head was just written; the filler is left as
        // it is on purpose: writing it would be the copy zero-copy avoids.
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(BenchError::iox(format!("{}: send", self.what)))?;
        if let Some(n) = &self.notifier {
            n.notify()
                .map_err(BenchError::iox(format!("{}: notify", self.what)))?;
        }
        Ok(())
    }

    /// The next frame's head and when we had it, if one is there. Reads only the head, in
    /// place, and releases the sample at once.
    pub fn try_take(&self) -> Result<Option<(Stamps, u64)>, BenchError> {
        let sample = self
            .rx
            .receive()
            .map_err(BenchError::iox(format!("{}: receive", self.what)))?;
        Ok(sample.map(|s| {
            let t = clock::now_ns();
            (s.stamps(), t)
        }))
    }

    /// Busy-polls until a frame arrives or `until_ns` passes (`None`).
    pub fn recv_spin(
        &self,
        until_ns: u64,
        shutdown: &Shutdown,
    ) -> Result<Option<(Stamps, u64)>, BenchError> {
        spin_until(|| self.try_take(), until_ns, shutdown)
    }

    /// Sleeps on the listener until a frame arrives or `until_ns` passes (`None`).
    pub fn recv_block(
        &self,
        until_ns: u64,
        shutdown: &Shutdown,
    ) -> Result<Option<(Stamps, u64)>, BenchError> {
        let listener = self.listener.as_ref().ok_or_else(|| {
            BenchError::Args(format!("{}: blocking wait without a listener", self.what))
        })?;
        loop {
            if let Some(x) = self.try_take()? {
                return Ok(Some(x));
            }
            let now = clock::now_ns();
            if now >= until_ns {
                return Ok(None);
            }
            if shutdown.requested() {
                return Err(BenchError::Interrupted);
            }
            let slice = Duration::from_nanos(until_ns - now).min(WAIT_SLICE);
            match listener.timed_wait(|_| {}, slice) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(BenchError::iox(format!("{}: wait", self.what))(e)),
            }
        }
    }

    /// The deadline strategy: sleep (absolute CLOCK_MONOTONIC) to `wake_early_ns` before the
    /// frame `expected_ns`, poll for up to `max_spin_ns`, then sleep on the listener. Without
    /// an expectation (the first frame) it blocks.
    pub fn recv_deadline(
        &self,
        expected_ns: Option<u64>,
        wake_early_ns: u64,
        max_spin_ns: u64,
        until_ns: u64,
        shutdown: &Shutdown,
    ) -> Result<Option<(Stamps, u64)>, BenchError> {
        if let Some(x) = self.try_take()? {
            return Ok(Some(x));
        }
        if let Some(expected) = expected_ns {
            let wake = expected.saturating_sub(wake_early_ns).min(until_ns);
            if clock::now_ns() < wake {
                clock::sleep_until_ns(wake);
            }
            let spin_end = clock::now_ns().saturating_add(max_spin_ns).min(until_ns);
            if let Some(x) = self.recv_spin(spin_end, shutdown)? {
                return Ok(Some(x));
            }
        }
        self.recv_block(until_ns, shutdown)
    }

    /// Drops notifications left queued by frames that were taken by polling, so the next
    /// blocking wait does not return for nothing.
    pub fn clear_wakeups(&self) -> Result<(), BenchError> {
        if let Some(l) = &self.listener {
            match l.try_wait(|_| {}) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(BenchError::iox(format!("{}: try_wait", self.what))(e)),
            }
        }
        Ok(())
    }
}

/// Side A of a raw iceoryx2 cell.
pub fn drive<const N: usize>(
    ctx: &Ctx,
    t: Transport,
    p: Payload,
    n: usize,
) -> Result<Recorded, BenchError> {
    let events = t != Transport::IoxPoll;
    let stem = ctx.stem(t, p);
    let ports = Ports::<N>::open(ctx.node, &stem, true, events)?;
    let peer = ctx.spawn_shm_peer(t, p, &stem, n)?;
    let timeout = ctx.timeout();
    let pace = ctx.pace(t);
    let rec = ping_pong(t.name(), n, ctx.args.warmup, pace, ctx.shutdown, |seq| {
        let t_send_ns = clock::now_ns();
        ports.send(Stamps {
            seq,
            t_send_ns,
            t_recv_b_ns: 0,
        })?;
        let until = clock::now_ns().saturating_add(timeout.as_nanos() as u64);
        let got = if events {
            ports.recv_block(until, ctx.shutdown)?
        } else {
            ports.recv_spin(until, ctx.shutdown)?
        };
        let (stamps, t_back_ns) = got.ok_or_else(|| BenchError::Timeout {
            what: format!("{stem}: echo of ping {seq}"),
            after: timeout,
        })?;
        Ok(Echo { stamps, t_back_ns })
    })
    .map_err(|e| peer.explain(e))?;
    ports.send(Stamps {
        seq: SEQ_STOP,
        ..Stamps::default()
    })?;
    peer.finish()?;
    Ok(rec)
}

/// Side B of a raw iceoryx2 cell: echoes every ping until the stop frame.
pub fn echo<const N: usize>(args: &PeerArgs) -> Result<(), BenchError> {
    let shutdown = xcav_runtime::Shutdown::install().map_err(BenchError::io("signal handlers"))?;
    let domain = Domain::new(&args.domain).map_err(|e| BenchError::Args(e.to_string()))?;
    let node = node(&domain, "bench-b")?;
    let events = args.transport != Transport::IoxPoll;
    let ports = Ports::<N>::open(&node, &args.stem, false, events)?;
    if args.transport == Transport::IoxDeadline {
        // As the stack's executor does for the deadline strategy.
        xcav_runtime::remove_timer_slack();
    }
    signal_ready()?;
    let timeout = args.timeout();
    let period_ns = args.period_us * 1000;
    let mut expected = None;
    loop {
        let until = clock::now_ns().saturating_add(timeout.as_nanos() as u64);
        let got = match args.transport {
            Transport::IoxPoll => ports.recv_spin(until, &shutdown)?,
            Transport::IoxEvent => ports.recv_block(until, &shutdown)?,
            Transport::IoxDeadline => ports.recv_deadline(
                expected,
                args.wake_early_us * 1000,
                args.max_spin_us * 1000,
                until,
                &shutdown,
            )?,
            other => {
                return Err(BenchError::Args(format!(
                    "{} is not a raw iceoryx2 transport",
                    other.name()
                )))
            }
        };
        let (s, t_recv_b_ns) = got.ok_or_else(|| BenchError::Timeout {
            what: format!("{}: next ping", args.stem),
            after: timeout,
        })?;
        if s.seq == SEQ_STOP {
            return Ok(());
        }
        ports.send(Stamps {
            seq: s.seq,
            t_send_ns: s.t_send_ns,
            t_recv_b_ns,
        })?;
        if args.transport == Transport::IoxDeadline {
            // After the echo, off the measured path.
            ports.clear_wakeups()?;
            expected = Some(s.t_send_ns.saturating_add(period_ns));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pid that no process has now (a child that has exited and been reaped).
    fn dead_pid() -> u32 {
        let mut child = std::process::Command::new("true").spawn().expect("spawn");
        let pid = child.id();
        child.wait().expect("wait");
        pid
    }

    #[test]
    fn dead_runs_cleanup_spares_a_live_domain_whose_name_extends_a_dead_runs() {
        let pid = dead_pid();
        let dead = Domain::new(&format!("bench{pid}")).expect("domain");
        let live =
            xcav_runtime::RemovedOnDrop(Domain::new(&format!("bench{pid}_x")).expect("domain"));
        let _node = node(&live, "live").expect("node");
        let kept = live.own_files();
        assert!(kept.len() >= 3, "{kept:?}");
        // A file of the dead run (a service's dynamic config), as SIGKILL would leave it.
        let leftover = std::path::PathBuf::from(format!(
            "/dev/shm/xcav_{}_{}_{}.dynamic",
            dead.name(),
            "112437a14a36c452eeea7e2aefc2af954fc5a3f2",
            u128::MAX
        ));
        std::fs::write(&leftover, b"").expect("leftover");
        let cleaned = clean_dead_runs();
        assert!(cleaned.contains(&dead.name().to_string()), "{cleaned:?}");
        assert!(!cleaned.contains(&live.name().to_string()), "{cleaned:?}");
        assert!(!leftover.exists(), "the dead run's file goes");
        let mut after = live.own_files();
        after.sort();
        let mut kept = kept;
        kept.sort();
        assert_eq!(after, kept, "every file of the live domain stays");
    }
}
