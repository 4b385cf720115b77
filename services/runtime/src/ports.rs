//! The process node and typed ports.

use std::time::Duration;

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shm_types::{Message, EVENT_SUFFIX};

use crate::{clock, Domain, RuntimeError, Shutdown};

pub use shm_types::qos::ServiceQos;
use shm_types::qos::{EVENT_QOS, PUBLISHER_MAX_LOANED_SAMPLES};

/// Publishers whose sequence numbers a subscriber tracks without reallocating.
const MAX_PUBLISHERS_TRACKED: usize = 16;

/// A data service and the event service that wakes its subscribers.
type ServicePair<T> = (
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
);

/// One iceoryx2 node per process, inside a [`Domain`].
pub struct Runtime {
    node: Node<ipc::Service>,
    domain: Domain,
    role: String,
    shutdown: Shutdown,
}

impl Runtime {
    /// Creates the node `role` in `domain` and installs SIGINT/SIGTERM handling.
    pub fn new(domain: &Domain, role: &str) -> Result<Self, RuntimeError> {
        Self::with_shutdown(domain, role, Shutdown::install()?)
    }

    /// Like [`Runtime::new`] with a caller-provided shutdown flag.
    pub fn with_shutdown(
        domain: &Domain,
        role: &str,
        shutdown: Shutdown,
    ) -> Result<Self, RuntimeError> {
        let node_err = |reason: String| RuntimeError::Node {
            node: role.to_string(),
            reason,
        };
        let name: NodeName = role.try_into().map_err(|e| node_err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(domain.config())
            // Signals are ours (see `Shutdown`); iceoryx2 must not install a second handler.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| node_err(format!("{e:?}")))?;
        Ok(Self {
            node,
            domain: domain.clone(),
            role: role.to_string(),
            shutdown,
        })
    }

    /// The process role (node name).
    pub fn role(&self) -> &str {
        &self.role
    }

    /// The domain this node lives in.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// The shutdown flag of this process.
    pub fn shutdown(&self) -> &Shutdown {
        &self.shutdown
    }

    fn service<T: Message>(
        &self,
        name: &str,
        qos: ServiceQos,
    ) -> Result<ServicePair<T>, RuntimeError> {
        let err = |service: &str, reason: String| RuntimeError::Service {
            service: service.to_string(),
            reason,
        };
        let sname: ServiceName = name.try_into().map_err(|e| err(name, format!("{e:?}")))?;
        let data = self
            .node
            .service_builder(&sname)
            .publish_subscribe::<T>()
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .history_size(qos.history_size)
            .subscriber_max_buffer_size(qos.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(qos.subscriber_max_borrowed_samples)
            .enable_safe_overflow(qos.safe_overflow)
            .open_or_create()
            .map_err(|e| err(name, explain(&format!("{e:?}"), T::TYPE_NAME)))?;
        let ev_name = format!("{name}{EVENT_SUFFIX}");
        let ev_sname: ServiceName = ev_name
            .as_str()
            .try_into()
            .map_err(|e| err(&ev_name, format!("{e:?}")))?;
        let event = self
            .node
            .service_builder(&ev_sname)
            .event()
            .max_notifiers(EVENT_QOS.max_notifiers)
            .max_listeners(EVENT_QOS.max_listeners)
            .max_nodes(EVENT_QOS.max_nodes)
            .open_or_create()
            .map_err(|e| err(&ev_name, explain(&format!("{e:?}"), "event")))?;
        Ok((data, event))
    }

    /// Creates (or opens) every service of the contract with its settings and holds them while
    /// the result lives, so that the stack's processes and foreign clients may start in any
    /// order. A service that exists with other settings is an error naming the service and the
    /// setting.
    pub fn create_contract_services(&self) -> Result<HeldServices, RuntimeError> {
        struct Create<'a> {
            rt: &'a Runtime,
            spec: &'a shm_types::qos::ServiceSpec,
        }
        impl shm_types::ForMessage for Create<'_> {
            type Output = Result<Box<dyn std::any::Any>, RuntimeError>;
            fn run<T: Message>(self) -> Self::Output {
                let pair = self.rt.service::<T>(&self.spec.name, self.spec.qos)?;
                Ok(Box::new(pair))
            }
        }
        let mut held = Vec::new();
        for spec in shm_types::qos::services() {
            let created = shm_types::for_message(
                spec.payload,
                Create {
                    rt: self,
                    spec: &spec,
                },
            )
            .ok_or_else(|| RuntimeError::Service {
                service: spec.name.clone(),
                reason: format!("no message type {} in this build", spec.payload),
            })?;
            held.push(created?);
        }
        Ok(HeldServices { _held: held })
    }

    /// Opens (or creates) `service` and a publisher on it.
    pub fn publisher<T: Message>(
        &self,
        service: &str,
        qos: ServiceQos,
    ) -> Result<Publisher<T>, RuntimeError> {
        let (data, event) = self.service::<T>(service, qos)?;
        let err = |reason: String| RuntimeError::Service {
            service: service.to_string(),
            reason,
        };
        let publisher = data
            .publisher_builder()
            .max_loaned_samples(PUBLISHER_MAX_LOANED_SAMPLES)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| err(format!("cannot create publisher: {e:?}")))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| err(format!("cannot create notifier: {e:?}")))?;
        Ok(Publisher {
            service: service.to_string(),
            publisher,
            notifier,
            notify: true,
            notified: 0,
            seq: 0,
        })
    }

    /// Opens (or creates) `service` and a subscriber on it that buffers up to `buffer` samples
    /// (older ones are overwritten when the subscriber falls behind; header `seq` gaps show it)
    /// and can sleep until the next one arrives: the subscriber of a process's trigger.
    pub fn subscriber<T: Message>(
        &self,
        service: &str,
        qos: ServiceQos,
        buffer: usize,
    ) -> Result<Subscriber<T>, RuntimeError> {
        self.subscriber_with(service, qos, buffer, true)
    }

    /// Like [`subscriber`](Self::subscriber), for a topic that is only drained when something
    /// else woke the process (setpoints and weights in a controller, every tap of the
    /// recorder), or whose waits are too short for a listener ([`listener_can_serve`]). It has
    /// no listener, so its publisher's notifications cost nothing for it; waiting on it polls
    /// (see [`Subscriber::block_until`]).
    pub fn polled_subscriber<T: Message>(
        &self,
        service: &str,
        qos: ServiceQos,
        buffer: usize,
    ) -> Result<Subscriber<T>, RuntimeError> {
        self.subscriber_with(service, qos, buffer, false)
    }

    fn subscriber_with<T: Message>(
        &self,
        service: &str,
        qos: ServiceQos,
        buffer: usize,
        wakeups: bool,
    ) -> Result<Subscriber<T>, RuntimeError> {
        let (data, event) = self.service::<T>(service, qos)?;
        let err = |reason: String| RuntimeError::Service {
            service: service.to_string(),
            reason,
        };
        let subscriber = data
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, qos.subscriber_max_buffer_size))
            .create()
            .map_err(|e| err(format!("cannot create subscriber: {e:?}")))?;
        let listener = if wakeups {
            Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| err(format!("cannot create listener: {e:?}")))?,
            )
        } else {
            None
        };
        Ok(Subscriber {
            service: service.to_string(),
            subscriber,
            listener,
            shutdown: self.shutdown.clone(),
            next_seq: Vec::with_capacity(MAX_PUBLISHERS_TRACKED),
            ahead: None,
            lost: 0,
        })
    }
}

/// The contract's services, held open by [`Runtime::create_contract_services`].
pub struct HeldServices {
    _held: Vec<Box<dyn std::any::Any>>,
}

/// An iceoryx2 open error, with the contract setting it is about when it is one.
fn explain(error: &str, payload: &str) -> String {
    const SETTINGS: &[(&str, &str)] = &[
        (
            "DoesNotSupportRequestedAmountOfPublishers",
            "max_publishers",
        ),
        (
            "DoesNotSupportRequestedAmountOfSubscribers",
            "max_subscribers",
        ),
        ("DoesNotSupportRequestedAmountOfNodes", "max_nodes"),
        ("DoesNotSupportRequestedMinHistorySize", "history_size"),
        (
            "DoesNotSupportRequestedMinBufferSize",
            "subscriber_max_buffer_size",
        ),
        (
            "DoesNotSupportRequestedMinSubscriberBorrowedSamples",
            "subscriber_max_borrowed_samples",
        ),
        ("IncompatibleOverflowBehavior", "enable_safe_overflow"),
        (
            "IncompatibleTypes",
            "the payload type (name, size or alignment)",
        ),
        ("DoesNotSupportRequestedAmountOfNotifiers", "max_notifiers"),
        ("DoesNotSupportRequestedAmountOfListeners", "max_listeners"),
    ];
    match SETTINGS.iter().find(|(variant, _)| error.contains(variant)) {
        Some((_, setting)) => format!(
            "{error}: the service exists with another `{setting}` than the contract's \
             (payload {payload}; see CONTRACT.md, Services)"
        ),
        None => format!("{error} (payload {payload})"),
    }
}

/// A typed publisher that stamps `seq` and `t_pub_ns` and wakes subscribers after each send.
pub struct Publisher<T: Message> {
    service: String,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    notify: bool,
    /// Listeners the last send woke.
    notified: usize,
    seq: u64,
}

impl<T: Message> Publisher<T> {
    /// Publishes `msg` after stamping its header's `seq` and `t_pub_ns`; `tick` and
    /// `t_origin_ns` are the caller's. The message is written straight into shared memory.
    pub fn publish(&mut self, mut msg: T) -> Result<(), RuntimeError> {
        let h = msg.header_mut();
        h.seq = self.seq;
        h.t_pub_ns = clock::now_ns();
        self.send(msg)
    }

    /// Publishes `msg` as it is, its header's `seq` and stamps those of the publisher it came
    /// from: how a bridge hands on a message another host published, so that sequence gaps and
    /// latencies stay the original publisher's.
    pub fn forward(&mut self, msg: T) -> Result<(), RuntimeError> {
        self.send(msg)
    }

    fn send(&mut self, msg: T) -> Result<(), RuntimeError> {
        self.seq = self.seq.wrapping_add(1);
        let io = |op, reason: String| RuntimeError::Io {
            service: self.service.clone(),
            op,
            reason,
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| io("loan", format!("{e:?}")))?;
        sample
            .write_payload(msg)
            .send()
            .map_err(|e| io("send", format!("{e:?}")))?;
        if self.notify {
            self.notified = self
                .notifier
                .notify()
                .map_err(|e| io("notify", format!("{e:?}")))?;
        }
        Ok(())
    }

    /// Hands the history (the service's last `history_size` messages) to subscribers that
    /// joined since the last send. iceoryx2 does that only when the publisher sends or is asked
    /// to: a process that reported READY and then waits would otherwise never show its READY
    /// to a tool or a bridge that subscribes later.
    pub fn deliver_history(&self) -> Result<(), RuntimeError> {
        self.publisher
            .update_connections()
            .map_err(|e| RuntimeError::Io {
                service: self.service.clone(),
                op: "update connections",
                reason: format!("{e:?}"),
            })
    }

    /// Whether each send wakes the subscribers' listeners (default on). Off for messages that
    /// nobody waits for, so they cost no wake-up.
    pub fn set_notify(&mut self, on: bool) {
        self.notify = on;
    }

    /// How many subscribers' listeners the last send woke (0 when none listens, as where
    /// every reader polls: no system call was made).
    pub fn notified(&self) -> usize {
        self.notified
    }

    /// Number of messages published (or forwarded) so far.
    pub fn published(&self) -> u64 {
        self.seq
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

/// A typed subscriber with an event listener to sleep on.
pub struct Subscriber<T: Message> {
    service: String,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    listener: Option<Listener<ipc::Service>>,
    shutdown: Shutdown,
    next_seq: Vec<(UniquePublisherId, u64)>,
    ahead: Option<T>,
    lost: u64,
}

/// Longest single sleep, so that a shutdown request is seen within this time.
const WAIT_SLICE: Duration = Duration::from_millis(50);
/// How often a subscriber without a listener polls while waiting.
const POLL_SLICE: Duration = Duration::from_millis(1);
/// How late an iceoryx2 listener's timed wait may return: it is a socket receive timeout
/// (`SO_RCVTIMEO`), which Linux counts in jiffies — 4 ms at CONFIG_HZ=250, 10 ms at 100. A
/// 9 ms wait measured 12 ms here. Within this much of the deadline, the wait polls instead.
const LISTENER_TIMEOUT_SLACK: Duration = Duration::from_millis(10);
/// Poll step of that last stretch (a precise sleep where the timer slack was removed).
const DEADLINE_POLL: Duration = Duration::from_micros(100);

/// Whether a subscriber's listener could ever wake a wait of at most `longest_wait`: the last
/// [`LISTENER_TIMEOUT_SLACK`] of every wait is polled, so for shorter waits a listener only
/// costs each publish a notification (a system call) and each reader a clean-up.
pub fn listener_can_serve(longest_wait: Duration) -> bool {
    longest_wait > LISTENER_TIMEOUT_SLACK
}

impl<T: Message> Subscriber<T> {
    /// The next buffered message, if any (oldest first).
    pub fn try_recv(&mut self) -> Result<Option<T>, RuntimeError> {
        let sample = self.subscriber.receive().map_err(|e| RuntimeError::Io {
            service: self.service.clone(),
            op: "receive",
            reason: format!("{e:?}"),
        })?;
        let Some(sample) = sample else {
            return Ok(None);
        };
        let msg = *sample;
        let publisher = sample.header().publisher_id();
        let seq = msg.header().seq;
        // Sequence numbers are per publisher: track each one (few publishers per service). A
        // foreign publisher may send any `seq`, u64::MAX included: after it comes 0.
        let next = seq.wrapping_add(1);
        match self.next_seq.iter_mut().find(|(p, _)| *p == publisher) {
            Some((_, expected)) => {
                // A restarted publisher starts again at 0; only forward gaps are losses.
                if seq > *expected {
                    self.lost = self.lost.saturating_add(seq - *expected);
                }
                *expected = next;
            }
            None => {
                // Every restart of a publisher is a new one: forget the longest-tracked, so
                // the list never outgrows its capacity (no allocation on the receive path).
                if self.next_seq.len() == MAX_PUBLISHERS_TRACKED {
                    self.next_seq.remove(0);
                }
                self.next_seq.push((publisher, next));
            }
        }
        Ok(Some(msg))
    }

    /// Drains the buffer and returns the newest message, if any arrived.
    pub fn latest(&mut self) -> Result<Option<T>, RuntimeError> {
        let mut newest = None;
        while let Some(m) = self.try_recv()? {
            newest = Some(m);
        }
        Ok(newest)
    }

    /// Waits up to `timeout` for the next message (oldest first). Returns `None` on timeout or
    /// when shutdown was requested. Sleeps on the event listener, never spins.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<T>, RuntimeError> {
        if let Some(m) = self.try_recv()? {
            return Ok(Some(m));
        }
        self.block_until(clock::now_ns().saturating_add(timeout.as_nanos() as u64))
    }

    /// Sleeps on the event listener until a message arrives, the absolute CLOCK_MONOTONIC
    /// instant `until_ns` passes, or shutdown is requested. Without a listener it polls every
    /// millisecond; the last [`LISTENER_TIMEOUT_SLACK`] before `until_ns` is polled every
    /// 100 µs either way ([`listener_can_serve`]).
    pub fn block_until(&mut self, until_ns: u64) -> Result<Option<T>, RuntimeError> {
        loop {
            if let Some(m) = self.try_recv()? {
                return Ok(Some(m));
            }
            let now = clock::now_ns();
            if self.shutdown.requested() || now >= until_ns {
                return Ok(None);
            }
            let left = Duration::from_nanos(until_ns - now);
            if left <= LISTENER_TIMEOUT_SLACK {
                // Polled to the deadline, with or without a listener: the listener's timeout
                // would overshoot it by up to a jiffy.
                std::thread::sleep(left.min(DEADLINE_POLL));
                continue;
            }
            let slice = left.min(WAIT_SLICE).min(left - LISTENER_TIMEOUT_SLACK);
            let Some(listener) = &self.listener else {
                std::thread::sleep(slice.min(POLL_SLICE));
                continue;
            };
            match listener.timed_wait(|_| {}, slice) {
                Ok(_) => {}
                // A signal woke us: loop, and the shutdown flag decides.
                Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => {
                    return Err(RuntimeError::Io {
                        service: self.service.clone(),
                        op: "wait",
                        reason: format!("{e:?}"),
                    })
                }
            }
        }
    }

    /// Drops queued wake-up notifications without waiting (after messages were taken by
    /// polling, their notifications are stale).
    pub fn clear_wakeups(&mut self) -> Result<(), RuntimeError> {
        let Some(listener) = &self.listener else {
            return Ok(());
        };
        match listener.try_wait(|_| {}) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(RuntimeError::Io {
                service: self.service.clone(),
                op: "wait",
                reason: format!("{e:?}"),
            }),
        }
    }

    /// True once shutdown was requested for this process.
    pub fn shutdown_requested(&self) -> bool {
        self.shutdown.requested()
    }

    /// The newest message whose `header.tick` is below `tick_limit`, leaving messages of later
    /// ticks queued for later calls.
    ///
    /// This is what keeps lockstep runs deterministic: a message stamped for tick k+1 may or may
    /// not have arrived when tick k is processed (the publisher races ahead), so it is only
    /// used from tick k+1 on, whenever it arrived.
    pub fn latest_before(&mut self, tick_limit: u64) -> Result<Option<T>, RuntimeError> {
        let mut newest = None;
        loop {
            let next = match self.ahead.take() {
                Some(m) => m,
                None => match self.try_recv()? {
                    Some(m) => m,
                    None => break,
                },
            };
            if next.header().tick < tick_limit {
                newest = Some(next);
            } else {
                self.ahead = Some(next);
                break;
            }
        }
        Ok(newest)
    }

    /// Samples lost so far to buffer overflow (gaps in the publisher's `seq`).
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{Header, PlantState};

    /// A runtime and a subscriber in a domain of their own, with the domain's guard (bound
    /// first, so dropped last).
    fn pair(tag: &str) -> (crate::RemovedOnDrop, Runtime, Subscriber<PlantState>) {
        let d = Domain::new(&format!("seq{tag}{}", std::process::id())).expect("domain");
        let rt = Runtime::with_shutdown(&d, "test", Shutdown::manual()).expect("node");
        let sub = rt
            .subscriber::<PlantState>("xcav/plant/state", ServiceQos::SINGLE, 8)
            .expect("sub");
        (crate::RemovedOnDrop(d), rt, sub)
    }

    fn send(p: &mut Publisher<PlantState>, seq: u64) {
        p.seq = seq;
        p.publish(PlantState {
            header: Header::default(),
            ..PlantState::default()
        })
        .expect("send");
    }

    /// A foreign publisher's `seq = u64::MAX` overflowed `seq + 1` (a panic with overflow
    /// checks); after it comes 0, which is no loss, and losses saturate.
    #[test]
    fn a_sequence_number_at_u64_max_is_followed_by_zero_without_overflow() {
        let (_gone, rt, mut sub) = pair("max");
        let mut p = rt
            .publisher::<PlantState>("xcav/plant/state", ServiceQos::SINGLE)
            .expect("pub");
        for seq in [u64::MAX - 1, u64::MAX, 0, 1] {
            send(&mut p, seq);
            assert_eq!(
                sub.try_recv().expect("recv").map(|m| m.header.seq),
                Some(seq)
            );
        }
        assert_eq!(sub.lost(), 0);
        assert_eq!(p.published(), 2, "the publisher's own count wraps too");
        send(&mut p, u64::MAX);
        sub.try_recv().expect("recv");
        assert_eq!(sub.lost(), u64::MAX - 2, "the gap from 2 to u64::MAX");
        send(&mut p, 5);
        sub.try_recv().expect("recv");
        send(&mut p, u64::MAX);
        sub.try_recv().expect("recv");
        assert_eq!(sub.lost(), u64::MAX, "saturated, not wrapped");
    }

    /// Each restart of a publisher is a new publisher id: the tracked list once grew by one per
    /// restart; it now stays within its capacity.
    #[test]
    fn publisher_restarts_do_not_grow_the_tracking_list() {
        let (_gone, rt, mut sub) = pair("restart");
        let cap = sub.next_seq.capacity();
        for _ in 0..3 * MAX_PUBLISHERS_TRACKED {
            let mut p = rt
                .publisher::<PlantState>("xcav/plant/state", ServiceQos::SINGLE)
                .expect("pub");
            send(&mut p, 0);
            assert!(sub.try_recv().expect("recv").is_some());
        }
        assert_eq!(sub.next_seq.len(), MAX_PUBLISHERS_TRACKED);
        assert_eq!(sub.next_seq.capacity(), cap, "never reallocated");
        assert_eq!(sub.lost(), 0);
    }
}
