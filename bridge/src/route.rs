//! What every bridged topic shares: how it is delivered, its counters, and a warning that
//! cannot flood the log.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use shm_types::qos::ServiceSpec;
use shm_types::{Command, Message, PlantState, PlantTruth, Setpoint, TickDone};

/// How a topic crosses the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// A message every tick, where only the newest matters (states, setpoints, commands, done
    /// reports): sent at once (batched only under back-pressure), dropped rather than queued when the link is
    /// congested, the importer's buffer overwriting its oldest (the contract's safe overflow).
    Latest,
    /// Seldom and each one matters (weights, status, run control, the operator): queued and
    /// never dropped by the bridge.
    Every,
}

impl Delivery {
    /// The delivery of a topic.
    pub fn of(spec: &ServiceSpec) -> Self {
        let periodic = [
            PlantState::TYPE_NAME,
            PlantTruth::TYPE_NAME,
            Setpoint::TYPE_NAME,
            Command::TYPE_NAME,
            TickDone::TYPE_NAME,
        ];
        if periodic.contains(&spec.payload) {
            Delivery::Latest
        } else {
            Delivery::Every
        }
    }

    /// Whether the last message is sent again while nothing new comes: a topic that is
    /// published seldom and has one publisher (weights, run control), whose iceoryx2 history
    /// a bridge joining later would otherwise miss; and the life cycle, per process role (a
    /// stack that joins later still sees a remote plant's READY).
    pub fn resends(self, spec: &ServiceSpec) -> bool {
        self == Delivery::Every
            && (spec.qos.max_publishers == 1 || spec.payload == shm_types::Status::TYPE_NAME)
    }
}

/// Counters of one route, read by the runner for its summary.
#[derive(Debug, Default)]
pub struct RouteStats {
    /// Messages handed on.
    pub forwarded: AtomicU64,
    /// Frames refused (wrong type, size, a second source).
    pub refused: AtomicU64,
    /// Repeats of a message handed on already (exporter: sent; importer: dropped).
    pub repeats: AtomicU64,
}

impl RouteStats {
    /// Adds one to `counter`.
    pub fn bump(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }
}

/// Logs the first of a kind of warning at once and then at most once per interval, with the
/// number left out in between.
#[derive(Debug)]
pub struct Throttle {
    every: Duration,
    last: Option<Instant>,
    left_out: u64,
}

impl Throttle {
    /// At most one warning per `every`.
    pub fn new(every: Duration) -> Self {
        Self {
            every,
            last: None,
            left_out: 0,
        }
    }

    /// `Some(n)` when a warning should be logged now (`n` left out since the last one).
    pub fn admit(&mut self, now: Instant) -> Option<u64> {
        match self.last {
            Some(t) if now.duration_since(t) < self.every => {
                self.left_out += 1;
                None
            }
            _ => {
                self.last = Some(now);
                Some(std::mem::take(&mut self.left_out))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_tick_topics_are_latest_and_only_single_publisher_reports_resend() {
        let d = |name: &str| {
            let s = shm_types::qos::service(name).unwrap();
            (Delivery::of(&s), Delivery::of(&s).resends(&s))
        };
        assert_eq!(d("xcav/plant/state"), (Delivery::Latest, false));
        assert_eq!(d("xcav/ctrl/boom/command"), (Delivery::Latest, false));
        assert_eq!(d("xcav/learn/arm/weights"), (Delivery::Every, true));
        assert_eq!(d("xcav/sys/control"), (Delivery::Every, true));
        assert_eq!(d("xcav/sys/status"), (Delivery::Every, true));
        assert_eq!(d("xcav/operator"), (Delivery::Every, false));
    }

    #[test]
    fn a_throttle_counts_what_it_left_out() {
        let t0 = Instant::now();
        let mut t = Throttle::new(Duration::from_secs(1));
        assert_eq!(t.admit(t0), Some(0));
        assert_eq!(t.admit(t0 + Duration::from_millis(10)), None);
        assert_eq!(t.admit(t0 + Duration::from_millis(20)), None);
        assert_eq!(t.admit(t0 + Duration::from_millis(1001)), Some(2));
    }
}
