//! One exported topic: an iceoryx2 subscriber in this host's domain, its messages sent as
//! frames under the topic's Zenoh key.

use std::sync::Arc;
use std::time::{Duration, Instant};

use shm_types::{Message, Name32};
use xcav_runtime::Runtime;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Locality;
use zenoh::Wait;

use crate::frame::{self, Source};
use crate::route::{Delivery, RouteStats};
use crate::BridgeError;

/// How long one wait for a message lasts (a shutdown request is seen within it).
const WAIT: Duration = Duration::from_millis(50);
/// How often a held topic looks for a remote subscriber.
const MATCH_POLL: Duration = Duration::from_millis(5);

/// A bridge does not export its own life cycle: on the other host it would be a READY that
/// belongs to no process there.
fn is_own_status<T: Message>(msg: &T) -> bool {
    (msg as &dyn std::any::Any)
        .downcast_ref::<shm_types::Status>()
        .is_some_and(|s| s.pid == std::process::id())
}

/// The most keys a resent topic keeps a last frame for (a service's publishers at most).
const MAX_RESEND_KEYS: usize = 16;

/// Which earlier frame a message replaces for resending: the life cycle's last report per
/// role, else the topic's last message.
fn resend_key<T: Message>(msg: &T) -> Name32 {
    (msg as &dyn std::any::Any)
        .downcast_ref::<shm_types::Status>()
        .map_or(Name32::default(), |s| s.role)
}

/// What an export thread needs.
pub struct Export {
    /// The contract's service.
    pub spec: shm_types::qos::ServiceSpec,
    /// Its Zenoh key.
    pub key: String,
    /// This bridge.
    pub source: Source,
    /// How often a resent topic's last message goes out again.
    pub resend: Duration,
    /// Its counters.
    pub stats: Arc<RouteStats>,
}

impl Export {
    /// Creates the ports (then calls `ready`) and runs until shutdown.
    pub fn run<T: Message>(
        self,
        rt: &Runtime,
        session: &zenoh::Session,
        ready: impl FnOnce(),
    ) -> Result<(), BridgeError> {
        let delivery = Delivery::of(&self.spec);
        let resends = delivery.resends(&self.spec);
        // As deep as the contract allows: a bridge stalled for a moment (a SCHED_OTHER thread
        // beside realtime processes) catches up instead of losing messages.
        let buffer = self.spec.qos.subscriber_max_buffer_size;
        let mut sub = rt.subscriber::<T>(&self.spec.name, self.spec.qos, buffer)?;
        let (congestion, priority) = match delivery {
            Delivery::Latest => (CongestionControl::Drop, Priority::InteractiveHigh),
            Delivery::Every => (CongestionControl::Block, Priority::Data),
        };
        let publisher = session
            .declare_publisher(self.key.clone())
            .congestion_control(congestion)
            .priority(priority)
            // Only other hosts: this bridge's own importer would drop its frames anyway, and a
            // local match would make a held topic look heard.
            .allowed_destination(Locality::Remote)
            // Not `express`: an express message needs a batch of its own, so a moment's stall of
            // Zenoh's sending task (two batches per priority) dropped states at a stack's start;
            // batched, they wait in one batch. Zenoh batches only under back-pressure, so an
            // idle link sends each message at once either way.
            .wait()
            .map_err(|e| BridgeError::Zenoh {
                what: "declaring a publisher",
                reason: format!("{}: {e}", self.key),
            })?;
        ready();
        let mut frame_buf = Vec::with_capacity(frame::HEADER_LEN + size_of::<T>());
        // The last frame per resend key (one for a single-publisher topic, one per role for
        // the life cycle), and when anything was last sent.
        let mut last: Vec<(Name32, Vec<u8>)> = Vec::new();
        let mut sent_at = Instant::now();
        // A resent topic is held (in the subscriber's buffer) until someone on the network
        // listens: Zenoh drops a put that no remote subscriber matches yet, and the resend
        // repeats only the last report per role, so a READY sent in the moment before the
        // remote's declarations arrived would be lost for good. Per-tick topics are not held:
        // for them only the newest matters.
        let mut heard = !resends;
        let send = |bytes: Vec<u8>| {
            publisher.put(bytes).wait().map_err(|e| BridgeError::Zenoh {
                what: "sending",
                reason: format!("{}: {e}", self.key),
            })
        };
        loop {
            let stopping = rt.shutdown().requested();
            heard = heard
                || publisher
                    .matching_status()
                    .wait()
                    .is_ok_and(|m| m.matching());
            if !heard {
                if stopping {
                    break;
                }
                std::thread::sleep(MATCH_POLL);
                continue;
            }
            // On shutdown, what already arrived still goes out (a plant's last state, published
            // just before the stack stopped), then the thread ends.
            let next = match stopping {
                true => sub.try_recv()?,
                false => sub.recv_timeout(WAIT)?,
            };
            if stopping && next.is_none() {
                break;
            }
            let Some(msg) = next else {
                if resends && sent_at.elapsed() >= self.resend {
                    for (_, bytes) in &last {
                        send(bytes.clone())?;
                        RouteStats::bump(&self.stats.repeats);
                    }
                    sent_at = Instant::now();
                }
                continue;
            };
            if is_own_status(&msg) {
                continue;
            }
            frame::encode(&msg, &self.source, &mut frame_buf);
            send(frame_buf.clone())?;
            sent_at = Instant::now();
            RouteStats::bump(&self.stats.forwarded);
            if resends {
                let key = resend_key(&msg);
                match last.iter().position(|(k, _)| *k == key) {
                    Some(i) => last[i].1.clone_from(&frame_buf),
                    // Bounded: one per role of a stack (the contract allows 16 publishers).
                    None if last.len() < MAX_RESEND_KEYS => last.push((key, frame_buf.clone())),
                    None => {}
                }
            }
        }
        Ok(())
    }
}
