//! One imported topic: frames from the topic's Zenoh key, checked and handed on unchanged
//! (sequence and stamps the original publisher's) by an iceoryx2 publisher in this host's
//! domain, with the contract's settings.

use std::sync::Arc;
use std::time::{Duration, Instant};

use shm_types::Message;
use xcav_runtime::{Runtime, RuntimeError};
use zenoh::handlers::{FifoChannel, RingChannel};
use zenoh::sample::Sample;
use zenoh::Wait;

use crate::frame::{self, Source};
use crate::route::{Delivery, RouteStats, Throttle};
use crate::BridgeError;

/// How long one wait for a frame lasts (a shutdown request is seen within it).
const WAIT: Duration = Duration::from_millis(50);
/// At most one warning per second and route.
const WARN_EVERY: Duration = Duration::from_secs(1);

/// What an import thread needs.
pub struct Import {
    /// The contract's service.
    pub spec: shm_types::qos::ServiceSpec,
    /// Its Zenoh key.
    pub key: String,
    /// This bridge (its own frames are never taken back).
    pub me: Source,
    /// How long a single-publisher topic's source must be silent before another may take it.
    pub takeover: Duration,
    /// Its counters.
    pub stats: Arc<RouteStats>,
}

/// The one source a single-publisher topic accepts at a time.
#[derive(Debug)]
pub struct SourceLock {
    takeover: Duration,
    holder: Option<(Source, Instant)>,
}

/// What the lock says about a frame.
#[derive(Debug, PartialEq, Eq)]
pub enum Admission {
    /// From the holder (or the first source).
    Admitted,
    /// From a new source after the holder fell silent: it holds the topic now.
    TookOver {
        /// The source that held it.
        from: Source,
    },
    /// From a second source while the holder is alive.
    Refused {
        /// The holder.
        holder: Source,
    },
}

impl SourceLock {
    /// A lock that passes to a new source once the holder was silent for `takeover`.
    pub fn new(takeover: Duration) -> Self {
        Self {
            takeover,
            holder: None,
        }
    }

    /// Whether a frame of `source` arriving at `now` is taken.
    pub fn admit(&mut self, source: Source, now: Instant) -> Admission {
        match self.holder {
            Some((h, seen)) if h.id != source.id => {
                if now.duration_since(seen) < self.takeover {
                    return Admission::Refused { holder: h };
                }
                self.holder = Some((source, now));
                Admission::TookOver { from: h }
            }
            _ => {
                self.holder = Some((source, now));
                Admission::Admitted
            }
        }
    }
}

/// The messages handed on lately, by (source, seq, t_pub_ns): what a resent frame repeats.
#[derive(Debug, Default)]
struct Recent {
    ids: [(u64, u64, u64); 32],
    next: usize,
    len: usize,
}

impl Recent {
    /// True when `id` is not among the recent ones (and remembers it).
    fn first_time(&mut self, id: (u64, u64, u64)) -> bool {
        if self.ids[..self.len].contains(&id) {
            return false;
        }
        self.ids[self.next] = id;
        self.next = (self.next + 1) % self.ids.len();
        self.len = (self.len + 1).min(self.ids.len());
        true
    }
}

enum Frames {
    Latest(zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<Sample>>),
    Every(zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<Sample>>),
}

impl Frames {
    fn recv(&self, timeout: Duration) -> Option<Result<Sample, ()>> {
        let r = match self {
            Frames::Latest(s) => s.recv_timeout(timeout),
            Frames::Every(s) => s.recv_timeout(timeout),
        };
        match r {
            Ok(Some(s)) => Some(Ok(s)),
            Ok(None) => None,
            Err(_) => Some(Err(())),
        }
    }
}

impl Import {
    /// Creates the ports (then calls `ready`) and runs until shutdown.
    pub fn run<T: Message>(
        self,
        rt: &Runtime,
        session: &zenoh::Session,
        ready: impl FnOnce(),
    ) -> Result<(), BridgeError> {
        let single = self.spec.qos.max_publishers == 1;
        let mut publisher =
            rt.publisher::<T>(&self.spec.name, self.spec.qos)
                .map_err(|e| match e {
                    RuntimeError::Service { reason, .. } if single => BridgeError::SecondSource {
                        topic: self.spec.name.clone(),
                        reason,
                    },
                    e => e.into(),
                })?;
        let declare = session.declare_subscriber(self.key.clone());
        let zerr = |e: zenoh::Error| BridgeError::Zenoh {
            what: "declaring a subscriber",
            reason: format!("{}: {e}", self.key),
        };
        // As deep as the contract's subscriber buffers (a moment's stall loses nothing); when
        // it is full, a per-tick topic overwrites its oldest frame, the others hold the network
        // back.
        let depth = self.spec.qos.subscriber_max_buffer_size;
        let frames = match Delivery::of(&self.spec) {
            Delivery::Latest => {
                Frames::Latest(declare.with(RingChannel::new(depth)).wait().map_err(zerr)?)
            }
            Delivery::Every => {
                Frames::Every(declare.with(FifoChannel::new(depth)).wait().map_err(zerr)?)
            }
        };
        ready();
        let mut lock = SourceLock::new(self.takeover);
        let mut recent = Recent::default();
        let mut bad_frames = Throttle::new(WARN_EVERY);
        let mut second_source = Throttle::new(WARN_EVERY);
        let topic = self.spec.name.as_str();
        while !rt.shutdown().requested() {
            let sample = match frames.recv(WAIT) {
                None => continue,
                Some(Ok(s)) => s,
                // The session closed under us: nothing more will come.
                Some(Err(())) => break,
            };
            let bytes = sample.payload().to_bytes();
            let now = Instant::now();
            let (source, msg) = match frame::decode::<T>(&bytes) {
                Ok(x) => x,
                Err(e) => {
                    RouteStats::bump(&self.stats.refused);
                    if let Some(n) = bad_frames.admit(now) {
                        tracing::warn!(topic, key = %sample.key_expr(), left_out = n, "frame refused: {e}");
                    }
                    continue;
                }
            };
            if source.id == self.me.id {
                continue;
            }
            if single {
                match lock.admit(source, now) {
                    Admission::Admitted => {}
                    Admission::TookOver { from } => tracing::info!(
                        topic,
                        from = from.name.as_str(),
                        to = source.name.as_str(),
                        "the topic's source changed (the last one fell silent)"
                    ),
                    Admission::Refused { holder } => {
                        RouteStats::bump(&self.stats.refused);
                        if let Some(n) = second_source.admit(now) {
                            tracing::warn!(
                                topic,
                                holder = holder.name.as_str(),
                                refused = source.name.as_str(),
                                left_out = n,
                                "a second source for a single-publisher topic: refused"
                            );
                        }
                        continue;
                    }
                }
            }
            let h = msg.header();
            if !recent.first_time((source.id, h.seq, h.t_pub_ns)) {
                RouteStats::bump(&self.stats.repeats);
                continue;
            }
            publisher.forward(msg)?;
            RouteStats::bump(&self.stats.forwarded);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::Name32;

    fn src(id: u64) -> Source {
        Source {
            id,
            name: Name32::new(&format!("b{id}")),
        }
    }

    #[test]
    fn a_repeat_is_recognised_among_the_recent_messages() {
        let mut r = Recent::default();
        assert!(r.first_time((1, 0, 10)));
        assert!(r.first_time((1, 1, 20)));
        assert!(!r.first_time((1, 0, 10)));
        for i in 2..40 {
            assert!(r.first_time((1, i, i * 10)));
        }
        // 32 remembered: the oldest are forgotten.
        assert!(r.first_time((1, 0, 10)));
        assert!(!r.first_time((1, 39, 390)));
    }

    #[test]
    fn a_second_source_is_refused_until_the_first_falls_silent() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut lock = SourceLock::new(ms(100));
        assert_eq!(lock.admit(src(1), t0), Admission::Admitted);
        assert_eq!(
            lock.admit(src(2), t0 + ms(50)),
            Admission::Refused { holder: src(1) }
        );
        assert_eq!(lock.admit(src(1), t0 + ms(90)), Admission::Admitted);
        // 100 ms after the holder's last frame, not its first.
        assert_eq!(
            lock.admit(src(2), t0 + ms(180)),
            Admission::Refused { holder: src(1) }
        );
        assert_eq!(
            lock.admit(src(2), t0 + ms(191)),
            Admission::TookOver { from: src(1) }
        );
        assert_eq!(
            lock.admit(src(1), t0 + ms(200)),
            Admission::Refused { holder: src(2) }
        );
    }
}
