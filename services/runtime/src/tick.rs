//! The two clock modes of a plant: an absolute-deadline periodic clock (realtime) and the tick
//! barrier on done-acks (lockstep). Any plant process — simulator or hardware — uses these.

use shm_types::{Name32, TickDone};

use crate::clock;

/// Realtime clock: tick k starts at `t0 + k·period` on CLOCK_MONOTONIC. Absolute deadlines
/// keep the loop from drifting by the time spent computing.
#[derive(Debug, Clone, Copy)]
pub struct PeriodicClock {
    t0_ns: u64,
    period_ns: u64,
    imperfection: ClockImperfection,
}

/// How a plant's clock differs from a metronome, to test a stack against one: a real plant's
/// period is off nominal (a crystal, a fieldbus master's cycle) and its sampling instants
/// jitter. The default is punctual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockImperfection {
    /// The period as a multiple of the nominal one (1.01: 1 % slow).
    pub rate: f64,
    /// Each tick starts up to this much [ns] late, deterministically per tick.
    pub jitter_ns: u64,
}

impl Default for ClockImperfection {
    fn default() -> Self {
        ClockImperfection {
            rate: 1.0,
            jitter_ns: 0,
        }
    }
}

/// A deterministic pseudo-random value in `[0, max)` for tick `k` (splitmix64).
pub fn tick_jitter(k: u64, max: u64) -> u64 {
    if max == 0 {
        return 0;
    }
    let mut z = k.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    (z ^ (z >> 31)) % max
}

impl PeriodicClock {
    /// A clock whose tick 0 starts one period from now.
    pub fn start(period_ns: u64) -> Self {
        Self::start_imperfect(period_ns, ClockImperfection::default())
    }

    /// As [`start`](Self::start), with the period and jitter of `imperfection`.
    pub fn start_imperfect(period_ns: u64, imperfection: ClockImperfection) -> Self {
        Self {
            t0_ns: clock::now_ns() + period_ns,
            period_ns,
            imperfection,
        }
    }

    /// Start of tick `tick` [ns, CLOCK_MONOTONIC].
    pub fn deadline(&self, tick: u64) -> u64 {
        let ClockImperfection { rate, jitter_ns } = self.imperfection;
        let offset = if rate == 1.0 {
            tick.saturating_mul(self.period_ns)
        } else {
            (tick as f64 * self.period_ns as f64 * rate) as u64
        };
        self.t0_ns
            .saturating_add(offset)
            .saturating_add(tick_jitter(tick, jitter_ns))
    }

    /// Sleeps until tick `tick` starts. Returns true when the tick started more than half a
    /// period late (an overrun: the previous period's work did not fit).
    pub fn wait_for(&self, tick: u64) -> bool {
        let deadline = self.deadline(tick);
        let now = clock::now_ns();
        if now < deadline {
            clock::sleep_until_ns(deadline);
            false
        } else {
            now > deadline + self.period_ns / 2
        }
    }

    /// Sleeps until `fraction` (0..1) of tick `tick`'s period has passed.
    pub fn wait_within(&self, tick: u64, fraction: f64) {
        let at = self.deadline(tick) + (self.period_ns as f64 * fraction.clamp(0.0, 1.0)) as u64;
        if clock::now_ns() < at {
            clock::sleep_until_ns(at);
        }
    }
}

/// Result of waiting for one tick.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BarrierOutcome {
    /// Every expected participant acknowledged.
    Complete,
    /// The timeout passed; these participants (if known) were dropped from the barrier.
    Dropped(Vec<String>),
}

/// Most distinct participants a barrier tracks (the node limit of a service is 32).
pub const MAX_PARTICIPANTS: usize = 32;

/// A fixed-capacity set of participant names: the barrier's per-tick bookkeeping never
/// allocates.
#[derive(Debug, Clone, Copy)]
struct NameSet {
    names: [Name32; MAX_PARTICIPANTS],
    len: usize,
}

impl NameSet {
    fn new() -> Self {
        Self {
            names: [Name32::default(); MAX_PARTICIPANTS],
            len: 0,
        }
    }
    fn contains(&self, n: &Name32) -> bool {
        self.names[..self.len].contains(n)
    }
    /// Adds `n`; a name beyond the capacity is ignored (more than 32 participants cannot
    /// open the services anyway).
    fn insert(&mut self, n: Name32) {
        if !self.contains(&n) && self.len < MAX_PARTICIPANTS {
            self.names[self.len] = n;
            self.len += 1;
        }
    }
    fn remove(&mut self, n: &Name32) {
        if let Some(i) = self.names[..self.len].iter().position(|m| m == n) {
            self.names.copy_within(i + 1..self.len, i);
            self.len -= 1;
        }
    }
    fn clear(&mut self) {
        self.len = 0;
    }
    fn iter(&self) -> impl Iterator<Item = &Name32> {
        self.names[..self.len].iter()
    }
}

/// Counts distinct acknowledgements per tick. Participants that stop acknowledging (a dead
/// process) are dropped after a timeout so the rest of the stack keeps running; the plant
/// reports that as a fault. Offering and completing allocate nothing.
#[derive(Debug, Clone)]
pub struct Barrier {
    expected: usize,
    tick: u64,
    acked: NameSet,
    known: NameSet,
}

impl Barrier {
    /// A barrier over `expected` participants.
    pub fn new(expected: usize) -> Self {
        Self {
            expected,
            tick: 0,
            acked: NameSet::new(),
            known: NameSet::new(),
        }
    }

    /// Starts waiting for `tick`.
    pub fn begin(&mut self, tick: u64) {
        self.tick = tick;
        self.acked.clear();
    }

    /// Feeds an acknowledgement; returns true once the tick is complete.
    pub fn offer(&mut self, ack: &TickDone) -> bool {
        self.known.insert(ack.participant);
        if ack.header.tick == self.tick {
            self.acked.insert(ack.participant);
        }
        self.complete()
    }

    /// True when every expected participant acknowledged the current tick.
    pub fn complete(&self) -> bool {
        self.acked.len >= self.expected
    }

    /// Gives up on the current tick: participants that acknowledged before but not now are
    /// dropped; the barrier continues with those that did acknowledge.
    pub fn time_out(&mut self) -> BarrierOutcome {
        let missing: Vec<Name32> = self
            .known
            .iter()
            .filter(|n| !self.acked.contains(n))
            .copied()
            .collect();
        for m in &missing {
            self.known.remove(m);
        }
        self.expected = self.acked.len;
        BarrierOutcome::Dropped(missing.iter().map(|n| n.as_str().to_string()).collect())
    }

    /// Participants still expected.
    pub fn expected(&self) -> usize {
        self.expected
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::Header;

    fn ack(who: &str, tick: u64) -> TickDone {
        TickDone {
            header: Header {
                tick,
                ..Header::default()
            },
            participant: Name32::new(who),
            t_done_ns: 0,
        }
    }

    #[test]
    fn completes_on_distinct_acks_of_the_current_tick_and_drops_the_silent() {
        let mut b = Barrier::new(2);
        b.begin(0);
        assert!(!b.offer(&ack("a", 0)));
        assert!(!b.offer(&ack("a", 0)), "a duplicate does not count twice");
        assert!(b.offer(&ack("b", 0)));
        b.begin(1);
        assert!(!b.offer(&ack("b", 0)), "an old tick does not count");
        assert!(!b.offer(&ack("a", 1)));
        assert_eq!(b.time_out(), BarrierOutcome::Dropped(vec!["b".into()]));
        assert_eq!(b.expected(), 1);
        b.begin(2);
        assert!(b.offer(&ack("a", 2)));
    }
}
