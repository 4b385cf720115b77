//! How a process waits for its next message: the wait strategies of the stack file.
//!
//! | strategy | how | CPU it costs |
//! | --- | --- | --- |
//! | `block` | sleeps on the topic's event listener | none while idle; each message costs a wake-up (tens of µs on a VM whose vCPU halted) |
//! | `spin` | busy-polls the subscriber for up to `max_spin_us`, then blocks | one core per process while data flows |
//! | `spin-yield` | polls with `sched_yield` between polls, then blocks | like `spin`, but gives the core to runnable peers of equal priority |
//! | `deadline` | sleeps on an absolute deadline until `wake_early_us` before the next message is due (the last one's sampling instant + one period), polls for up to `max_spin_us`, then blocks | about `wake_early_us` per period |
//! | `after` | sleeps on an absolute deadline until `delay_us` after the next message is due, then takes it (or blocks until it comes) | none; for processes off the critical path, so they never wake (and interrupt the controllers) when the state arrives |
//!
//! Every strategy first takes a message that is already there, and every spin is bounded: after
//! `max_spin_us` without data the wait falls back to the listener, so a stalled stack never
//! burns a core. In lockstep mode there is no period to predict, so `deadline` and `after` wait
//! as `block`.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use shm_types::{
    Message, WAIT_AFTER, WAIT_BLOCK, WAIT_DEADLINE, WAIT_NONE, WAIT_SPIN, WAIT_SPIN_YIELD,
};

use crate::schedule::Schedule;
use crate::{clock, RuntimeError, Subscriber};

fn default_max_spin_us() -> u64 {
    1_000
}
fn default_long_spin_us() -> u64 {
    20_000
}
fn default_wake_early_us() -> u64 {
    200
}
fn default_delay_us() -> u64 {
    1_000
}

/// A wait strategy (`wait = { strategy = "deadline", wake_early_us = 200 }` in the stack file).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "strategy", rename_all = "kebab-case", deny_unknown_fields)]
pub enum WaitStrategy {
    /// Sleep on the event listener.
    #[default]
    Block,
    /// Busy-poll for up to `max_spin_us`, then sleep on the listener.
    Spin {
        /// Longest spin without data [µs] (default 20 000, two 100 Hz periods).
        #[serde(default = "default_long_spin_us")]
        max_spin_us: u64,
    },
    /// Poll with `sched_yield` between polls for up to `max_spin_us`, then the listener.
    SpinYield {
        /// Longest spin without data [µs] (default 20 000).
        #[serde(default = "default_long_spin_us")]
        max_spin_us: u64,
    },
    /// Sleep until `wake_early_us` before the next message is due, poll for up to
    /// `max_spin_us`, then sleep on the listener.
    Deadline {
        /// How long before the expected arrival to wake [µs] (default 200): must cover the
        /// OS's wake-up latency.
        #[serde(default = "default_wake_early_us")]
        wake_early_us: u64,
        /// Longest poll after waking [µs] (default 1000).
        #[serde(default = "default_max_spin_us")]
        max_spin_us: u64,
        /// `sched_yield` between polls until the message is due (default false), so processes
        /// of one FIFO priority that share a CPU take turns and each does its deferred work
        /// before it comes, instead of the first holding the CPU until it has ticked.
        #[serde(default)]
        yield_to_peers: bool,
    },
    /// Sleep until `delay_us` after the next message is due, then take it (block if it is not
    /// there yet).
    After {
        /// How long after the expected arrival to wake [µs] (default 1000).
        #[serde(default = "default_delay_us")]
        delay_us: u64,
    },
}

impl WaitStrategy {
    /// The strategy of wire value `code` (`WAIT_*`) with its default parameters, as a stack
    /// file naming only the strategy gets it; `None` for `WAIT_NONE` or an unknown code.
    pub fn with_defaults(code: u32) -> Option<Self> {
        Some(match code {
            WAIT_BLOCK => Self::Block,
            WAIT_SPIN => Self::Spin {
                max_spin_us: default_long_spin_us(),
            },
            WAIT_SPIN_YIELD => Self::SpinYield {
                max_spin_us: default_long_spin_us(),
            },
            WAIT_DEADLINE => Self::Deadline {
                wake_early_us: default_wake_early_us(),
                max_spin_us: default_max_spin_us(),
                yield_to_peers: false,
            },
            WAIT_AFTER => Self::After {
                delay_us: default_delay_us(),
            },
            _ => return None,
        })
    }

    /// The wire value (`WAIT_*`) reported in `Status`.
    pub fn code(&self) -> u32 {
        match self {
            Self::Block => WAIT_BLOCK,
            Self::Spin { .. } => WAIT_SPIN,
            Self::SpinYield { .. } => WAIT_SPIN_YIELD,
            Self::Deadline { .. } => WAIT_DEADLINE,
            Self::After { .. } => WAIT_AFTER,
        }
    }

    /// True when it busy-polls without giving the CPU to peers of its priority (`spin`, and
    /// `deadline` without `yield_to_peers`).
    pub fn polls_without_yield(&self) -> bool {
        matches!(
            self,
            Self::Spin { .. }
                | Self::Deadline {
                    yield_to_peers: false,
                    ..
                }
        )
    }

    /// The stack-file name.
    pub fn name(&self) -> &'static str {
        Self::name_of_code(self.code())
    }

    /// The stack-file name of a wire value (`WAIT_*`): `-` for `WAIT_NONE`, `?` if unknown.
    pub fn name_of_code(code: u32) -> &'static str {
        match code {
            WAIT_BLOCK => "block",
            WAIT_SPIN => "spin",
            WAIT_SPIN_YIELD => "spin-yield",
            WAIT_DEADLINE => "deadline",
            WAIT_AFTER => "after",
            WAIT_NONE => "-",
            _ => "?",
        }
    }

    /// Checks the bounds; returns what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        let (spin, early) = match *self {
            Self::Block => return Ok(()),
            Self::After { delay_us } if delay_us > 1_000_000 => {
                return Err(format!("delay_us must be ≤ 1000000, got {delay_us}"))
            }
            Self::After { .. } => return Ok(()),
            Self::Spin { max_spin_us } | Self::SpinYield { max_spin_us } => (max_spin_us, 0),
            Self::Deadline {
                wake_early_us,
                max_spin_us,
                ..
            } => (max_spin_us, wake_early_us),
        };
        // A spin longer than a second cannot be meant and would starve a small machine.
        if spin == 0 || spin > 1_000_000 {
            return Err(format!("max_spin_us must be in 1..=1000000, got {spin}"));
        }
        if early > 1_000_000 {
            return Err(format!("wake_early_us must be ≤ 1000000, got {early}"));
        }
        Ok(())
    }
}

/// What a [`Waiter`] saw, for the process's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WaitCounts {
    /// Messages that were already there when the wait began.
    pub ready: u64,
    /// Messages caught while polling.
    pub polled: u64,
    /// Messages that arrived only after the poll budget ran out (the listener woke us).
    pub fell_back: u64,
}

/// Waits for messages with one [`WaitStrategy`]; it remembers when the next message is due.
#[derive(Debug, Clone)]
pub struct Waiter {
    strategy: WaitStrategy,
    /// The publisher's schedule as seen: its period and earliest instants.
    schedule: Schedule,
    /// The last message's (tick, sampling instant), not yet in `schedule`.
    seen: Option<(u64, u64)>,
    expected_ns: Option<u64>,
    counts: WaitCounts,
}

impl Waiter {
    /// A waiter for messages that arrive every `period_ns` (realtime) or as fast as the stack
    /// runs (`lockstep`, where `deadline` becomes `block`).
    pub fn new(strategy: WaitStrategy, period_ns: u64, lockstep: bool) -> Self {
        let strategy = match strategy {
            WaitStrategy::Deadline { .. } | WaitStrategy::After { .. } if lockstep => {
                WaitStrategy::Block
            }
            s => s,
        };
        Self {
            strategy,
            schedule: Schedule::new(period_ns),
            seen: None,
            expected_ns: None,
            counts: WaitCounts::default(),
        }
    }

    /// The strategy in effect.
    pub fn strategy(&self) -> WaitStrategy {
        self.strategy
    }

    /// What this waiter saw so far.
    pub fn counts(&self) -> WaitCounts {
        self.counts
    }

    /// Waits up to `timeout` for the next message of `sub` (oldest first). `None` on timeout or
    /// shutdown. The next arrival is predicted from the publisher's schedule, estimated from
    /// the ticks and sampling instants seen so far.
    pub fn next<T: Message>(
        &mut self,
        sub: &mut Subscriber<T>,
        timeout: Duration,
    ) -> Result<Option<T>, RuntimeError> {
        self.settle();
        let until = clock::now_ns().saturating_add(timeout.as_nanos() as u64);
        let msg = self.next_until(sub, self.expected_ns, until)?;
        if let Some(m) = &msg {
            let h = m.header();
            let origin = if h.t_origin_ns > 0 {
                h.t_origin_ns
            } else {
                clock::now_ns()
            };
            // Taken into the schedule before the next wait, not here: the caller's tick comes
            // first.
            self.seen = Some((h.tick, origin));
        }
        Ok(msg)
    }

    /// Takes the last message's tick into the publisher's schedule ([`Schedule`]: its own
    /// period, the earliest instant every tick seen allows) and predicts the next.
    fn settle(&mut self) {
        if let Some((tick, origin)) = self.seen.take() {
            self.expected_ns = Some(self.schedule.observe(tick, origin));
        }
    }

    /// Waits until the absolute instant `until_ns` for the next message of `sub`, expecting it
    /// at `expected_ns` (`None`: unknown, so `deadline` waits as `block`).
    pub fn next_until<T: Message>(
        &mut self,
        sub: &mut Subscriber<T>,
        expected_ns: Option<u64>,
        until_ns: u64,
    ) -> Result<Option<T>, RuntimeError> {
        if let Some(m) = sub.try_recv()? {
            self.counts.ready += 1;
            return Ok(Some(m));
        }
        let now = clock::now_ns();
        let polled = match self.strategy {
            WaitStrategy::Block => None,
            WaitStrategy::Spin { max_spin_us } => poll(sub, now + max_spin_us * 1000, until_ns, 0)?,
            WaitStrategy::SpinYield { max_spin_us } => {
                poll(sub, now + max_spin_us * 1000, until_ns, u64::MAX)?
            }
            WaitStrategy::Deadline {
                wake_early_us,
                max_spin_us,
                yield_to_peers,
            } => match expected_ns {
                Some(expected) => {
                    let wake = expected.saturating_sub(wake_early_us * 1000);
                    if now < wake {
                        clock::sleep_until_ns(wake.min(until_ns));
                    }
                    let start = clock::now_ns();
                    // Peers take turns until the message is due (each does its deferred work
                    // and is ready), then whoever runs spins for it.
                    let yield_until = if yield_to_peers { expected } else { 0 };
                    poll(sub, start + max_spin_us * 1000, until_ns, yield_until)?
                }
                None => None,
            },
            WaitStrategy::After { delay_us } => {
                if let Some(expected) = expected_ns {
                    let wake = expected.saturating_add(delay_us * 1000);
                    if now < wake {
                        clock::sleep_until_ns(wake.min(until_ns));
                    }
                    sub.try_recv()?
                } else {
                    None
                }
            }
        };
        if let Some(m) = polled {
            self.counts.polled += 1;
            return Ok(Some(m));
        }
        let m = sub.block_until(until_ns)?;
        if m.is_some() {
            self.counts.fell_back += 1;
        }
        Ok(m)
    }

    /// Sleeps until the strategy's wake instant for the next message (`deadline`: `wake_early_us`
    /// before it is due; `after`: `delay_us` after), so the caller can do deferred work before
    /// [`next`](Self::next) polls. No-op for the other strategies or without a prediction.
    pub fn doze(&mut self) {
        self.settle();
        let Some(expected) = self.expected_ns else {
            return;
        };
        let wake = match self.strategy {
            WaitStrategy::Deadline { wake_early_us, .. } => {
                expected.saturating_sub(wake_early_us * 1000)
            }
            WaitStrategy::After { delay_us } => expected.saturating_add(delay_us * 1000),
            _ => return,
        };
        if clock::now_ns() < wake {
            clock::sleep_until_ns(wake);
        }
    }

    /// Sleeps until the absolute instant `deadline_ns` as precisely as the strategy allows:
    /// `block` sleeps to it; `deadline` sleeps to `wake_early_us` before it and spins the
    /// rest; `spin`/`spin-yield` sleep to `max_spin_us` before it and poll the clock.
    pub fn sleep_until(&self, deadline_ns: u64) {
        let early_ns = match self.strategy {
            WaitStrategy::Block | WaitStrategy::After { .. } => 0,
            WaitStrategy::Deadline { wake_early_us, .. } => wake_early_us * 1000,
            WaitStrategy::Spin { max_spin_us } | WaitStrategy::SpinYield { max_spin_us } => {
                max_spin_us * 1000
            }
        };
        let wake = deadline_ns.saturating_sub(early_ns);
        if clock::now_ns() < wake {
            clock::sleep_until_ns(wake);
        }
        if early_ns == 0 {
            // A signal may end the sleep early; the caller checks its shutdown flag.
            return;
        }
        let yield_between = matches!(
            self.strategy,
            WaitStrategy::SpinYield { .. }
                | WaitStrategy::Deadline {
                    yield_to_peers: true,
                    ..
                }
        );
        while clock::now_ns() < deadline_ns {
            relax(yield_between);
        }
    }

    /// Called after each handled message: drops the wake-up notifications that polling left
    /// queued in the listener, so a later blocking wait does not wake for nothing.
    pub fn after_message<T: Message>(&self, sub: &mut Subscriber<T>) -> Result<(), RuntimeError> {
        if self.strategy != WaitStrategy::Block {
            sub.clear_wakeups()?;
        }
        Ok(())
    }
}

fn relax(yield_between: bool) {
    if yield_between {
        // SAFETY: sched_yield has no preconditions.
        unsafe { libc::sched_yield() };
    } else {
        std::hint::spin_loop();
    }
}

/// Polls `sub` until `spin_end_ns` (bounded by `until_ns`) or shutdown, with `sched_yield`
/// between polls until `yield_until_ns` (0: never; `u64::MAX`: always).
fn poll<T: Message>(
    sub: &mut Subscriber<T>,
    spin_end_ns: u64,
    until_ns: u64,
    yield_until_ns: u64,
) -> Result<Option<T>, RuntimeError> {
    let end = spin_end_ns.min(until_ns);
    loop {
        if let Some(m) = sub.try_recv()? {
            return Ok(Some(m));
        }
        let now = clock::now_ns();
        if now >= end || sub.shutdown_requested() {
            return Ok(None);
        }
        relax(now < yield_until_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize)]
    struct Holder {
        wait: WaitStrategy,
    }

    fn parse(s: &str) -> Result<WaitStrategy, toml::de::Error> {
        toml::from_str::<Holder>(s).map(|h| h.wait)
    }

    /// `--wait NAME` means what a stack file naming only the strategy means.
    #[test]
    fn with_defaults_is_the_stack_files_strategy_without_parameters() {
        for code in [
            WAIT_BLOCK,
            WAIT_SPIN,
            WAIT_SPIN_YIELD,
            WAIT_DEADLINE,
            WAIT_AFTER,
        ] {
            let name = WaitStrategy::name_of_code(code);
            let parsed = parse(&format!("wait = {{ strategy = \"{name}\" }}")).unwrap();
            assert_eq!(WaitStrategy::with_defaults(code), Some(parsed), "{name}");
            assert_eq!(parsed.code(), code);
        }
        assert_eq!(WaitStrategy::with_defaults(WAIT_NONE), None);
    }

    #[test]
    fn strategies_parse_with_defaults_and_refuse_unknown_keys() {
        assert_eq!(
            parse(r#"wait = { strategy = "block" }"#).ok(),
            Some(WaitStrategy::Block)
        );
        assert_eq!(
            parse(r#"wait = { strategy = "deadline" }"#).ok(),
            Some(WaitStrategy::Deadline {
                wake_early_us: 200,
                max_spin_us: 1000,
                yield_to_peers: false,
            })
        );
        assert_eq!(
            parse(r#"wait = { strategy = "deadline", yield_to_peers = true }"#).ok(),
            Some(WaitStrategy::Deadline {
                wake_early_us: 200,
                max_spin_us: 1000,
                yield_to_peers: true,
            })
        );
        assert_eq!(
            parse(r#"wait = { strategy = "spin-yield", max_spin_us = 50 }"#).ok(),
            Some(WaitStrategy::SpinYield { max_spin_us: 50 })
        );
        let e = parse(r#"wait = { strategy = "spin", bogus = 1 }"#)
            .expect_err("unknown key refused")
            .to_string();
        assert!(e.contains("bogus"), "{e}");
        assert!(parse(r#"wait = { strategy = "nap" }"#).is_err());
    }

    #[test]
    fn bounds_are_checked() {
        assert!(WaitStrategy::Spin { max_spin_us: 0 }.validate().is_err());
        assert!(WaitStrategy::Deadline {
            wake_early_us: 2_000_000,
            max_spin_us: 10,
            yield_to_peers: false,
        }
        .validate()
        .is_err());
        assert!(WaitStrategy::Block.validate().is_ok());
    }

    #[test]
    fn lockstep_turns_deadline_and_after_into_block() {
        let d = WaitStrategy::Deadline {
            wake_early_us: 100,
            max_spin_us: 100,
            yield_to_peers: false,
        };
        let a = WaitStrategy::After { delay_us: 500 };
        for s in [d, a] {
            assert_eq!(
                Waiter::new(s, 10_000_000, true).strategy(),
                WaitStrategy::Block
            );
            assert_eq!(Waiter::new(s, 10_000_000, false).strategy(), s);
        }
        // The others keep their strategy in lockstep.
        let spin = WaitStrategy::Spin { max_spin_us: 300 };
        assert_eq!(Waiter::new(spin, 10_000_000, true).strategy(), spin);
    }

    #[test]
    fn sleep_until_reaches_the_deadline_with_every_strategy() {
        for s in [
            WaitStrategy::Block,
            WaitStrategy::Spin { max_spin_us: 300 },
            WaitStrategy::SpinYield { max_spin_us: 300 },
            WaitStrategy::Deadline {
                wake_early_us: 300,
                max_spin_us: 300,
                yield_to_peers: false,
            },
        ] {
            let w = Waiter::new(s, 1_000_000, false);
            let deadline = clock::now_ns() + 2_000_000;
            w.sleep_until(deadline);
            assert!(clock::now_ns() >= deadline, "{s:?} woke early");
        }
    }
}
