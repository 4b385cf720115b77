//! The ping-pong loop every transport shares, and what it records.

use serde::Serialize;
use xcav_runtime::{clock, LatencyHistogram, LatencySummary, Shutdown};

use crate::frame::Stamps;
use crate::BenchError;

/// What side A learned from one echo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Echo {
    /// The echo's head: the ping's `seq` and `t_send_ns`, and B's `t_recv_b_ns`.
    pub stamps: Stamps,
    /// When A had the echo (ns).
    pub t_back_ns: u64,
}

/// How side A paces its pings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// The next ping right after the previous echo.
    AsFastAsPossible,
    /// Ping k at `t0 + k·period` on absolute CLOCK_MONOTONIC deadlines.
    Periodic {
        /// Period (ns).
        period_ns: u64,
    },
}

/// One-way and round-trip histograms of one matrix cell.
#[derive(Debug, Clone, Default)]
pub struct Recorded {
    /// B's receive stamp − A's send stamp.
    pub one_way: LatencyHistogram,
    /// A's receive stamp − A's send stamp.
    pub round_trip: LatencyHistogram,
    /// Periodic pace only: how late A's send stamp was against the ping's deadline.
    pub send_late: LatencyHistogram,
    /// Periodic pace only: periods skipped because an exchange overran into them.
    pub skipped: u64,
}

/// Quantiles of one cell (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct CellSummary {
    /// One way.
    pub one_way: LatencySummary,
    /// Round trip.
    pub round_trip: LatencySummary,
    /// Periodic cells: lateness of A's sends against their deadlines (a late sender shifts
    /// the receiver's prediction of the next ping); `None` for as-fast-as-possible cells.
    pub send_late: Option<LatencySummary>,
    /// Periodic cells: periods skipped because an exchange overran into them.
    pub skipped_periods: u64,
}

impl Recorded {
    /// Adds one echo, after checking that its stamps are consistent.
    pub fn record(&mut self, transport: &str, echo: &Echo) -> Result<(), BenchError> {
        let s = echo.stamps;
        if s.t_recv_b_ns < s.t_send_ns || echo.t_back_ns < s.t_recv_b_ns {
            return Err(BenchError::Stamps {
                transport: transport.to_string(),
                t_send_ns: s.t_send_ns,
                t_recv_b_ns: s.t_recv_b_ns,
                t_back_ns: echo.t_back_ns,
            });
        }
        self.one_way.record_ns(s.t_recv_b_ns - s.t_send_ns);
        self.round_trip.record_ns(echo.t_back_ns - s.t_send_ns);
        Ok(())
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.one_way.is_empty() && self.round_trip.is_empty()
    }

    /// The quantiles.
    pub fn summary(&self) -> CellSummary {
        CellSummary {
            one_way: self.one_way.summary(),
            round_trip: self.round_trip.summary(),
            send_late: (!self.send_late.is_empty()).then(|| self.send_late.summary()),
            skipped_periods: self.skipped,
        }
    }
}

/// Removes the calling thread's timer slack until dropped (then the default is back).
struct NoTimerSlack;

impl NoTimerSlack {
    fn new() -> Self {
        xcav_runtime::remove_timer_slack();
        Self
    }
}

impl Drop for NoTimerSlack {
    fn drop(&mut self) {
        // SAFETY: plain prctl; 0 restores the thread's default slack.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 0 as libc::c_ulong) };
    }
}

/// Busy-polls `take` until it yields a message or `until_ns` passes (`None`); the one polling
/// loop of every polled transport, so all of them cost the same per poll.
pub fn spin_until<T>(
    mut take: impl FnMut() -> Result<Option<T>, BenchError>,
    until_ns: u64,
    shutdown: &Shutdown,
) -> Result<Option<T>, BenchError> {
    let mut polls = 0u32;
    loop {
        if let Some(x) = take()? {
            return Ok(Some(x));
        }
        polls = polls.wrapping_add(1);
        // The clock costs about as much as a poll; look at it every 64 polls.
        if polls & 63 == 0 {
            if clock::now_ns() >= until_ns {
                return Ok(None);
            }
            if shutdown.requested() {
                return Err(BenchError::Interrupted);
            }
        }
        std::hint::spin_loop();
    }
}

/// Runs `warmup + samples` pings through `exchange` (send ping `seq`, wait for its echo) and
/// records the last `samples`. The first pings fault in pages, fill caches and wake the
/// peer's CPU, so they are not representative.
pub fn ping_pong(
    transport: &str,
    samples: usize,
    warmup: usize,
    pace: Pace,
    shutdown: &Shutdown,
    mut exchange: impl FnMut(u64) -> Result<Echo, BenchError>,
) -> Result<Recorded, BenchError> {
    let mut rec = Recorded::default();
    // Like the stack's plant: a periodic sender sleeps without timer slack.
    let _slack = matches!(pace, Pace::Periodic { .. }).then(NoTimerSlack::new);
    // The first deadline one period out, so the peer is settled in its wait.
    let t0 = clock::now_ns();
    let mut slot = 0u64;
    for i in 0..(warmup + samples) as u64 {
        if shutdown.requested() {
            return Err(BenchError::Interrupted);
        }
        let mut deadline = None;
        if let Pace::Periodic { period_ns } = pace {
            slot += 1;
            let now = clock::now_ns();
            if now > t0 + slot * period_ns {
                // The last exchange overran this slot. Skip to the next free one instead of
                // catching up with back-to-back pings, which would not be periodic.
                let next = (now - t0) / period_ns + 1;
                if i >= warmup as u64 {
                    rec.skipped += next - slot;
                }
                slot = next;
            }
            let d = t0 + slot * period_ns;
            clock::sleep_until_ns(d);
            deadline = Some(d);
        }
        let echo = exchange(i)?;
        if echo.stamps.seq != i {
            return Err(BenchError::Sequence {
                transport: transport.to_string(),
                expected: i,
                got: echo.stamps.seq,
            });
        }
        if i >= warmup as u64 {
            rec.record(transport, &echo)?;
            if let Some(d) = deadline {
                rec.send_late
                    .record_ns(echo.stamps.t_send_ns.saturating_sub(d));
            }
        }
    }
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn echo(seq: u64, send: u64, recv: u64, back: u64) -> Echo {
        Echo {
            stamps: Stamps {
                seq,
                t_send_ns: send,
                t_recv_b_ns: recv,
            },
            t_back_ns: back,
        }
    }

    #[test]
    fn records_only_after_warmup_and_both_latencies() {
        let shutdown = Shutdown::manual();
        let rec = ping_pong("fake", 50, 10, Pace::AsFastAsPossible, &shutdown, |seq| {
            // One way 1 µs, round trip 3 µs, whatever the clock says.
            Ok(echo(seq, 1_000, 2_000, 4_000))
        })
        .expect("fake transport");
        let s = rec.summary();
        assert_eq!((s.one_way.n, s.round_trip.n), (50, 50));
        assert_eq!(s.one_way.p50_ns, 1_000);
        // Within the histogram's 0.1 % resolution.
        assert!(
            s.round_trip.max_ns.abs_diff(3_000) <= 3,
            "{:?}",
            s.round_trip
        );
        assert!(s.one_way.p50_ns <= s.one_way.p99_ns && s.one_way.p99_ns <= s.one_way.max_ns);
        assert_eq!(s.send_late, None, "not periodic");
    }

    #[test]
    fn a_wrong_echo_or_inconsistent_stamps_are_errors() {
        let shutdown = Shutdown::manual();
        let e = ping_pong("fake", 5, 0, Pace::AsFastAsPossible, &shutdown, |seq| {
            Ok(echo(seq + u64::from(seq == 3), 1, 2, 3))
        })
        .expect_err("seq 3 is echoed as 4");
        assert!(
            matches!(
                e,
                BenchError::Sequence {
                    expected: 3,
                    got: 4,
                    ..
                }
            ),
            "{e}"
        );

        let mut rec = Recorded::default();
        assert!(
            rec.record("fake", &echo(0, 10, 5, 20)).is_err(),
            "received before sent"
        );
        assert!(
            rec.record("fake", &echo(0, 10, 15, 12)).is_err(),
            "back before received"
        );
        assert!(rec.is_empty());
    }

    #[test]
    fn shutdown_stops_the_loop() {
        let shutdown = Shutdown::manual();
        shutdown.request();
        let e = ping_pong("fake", 5, 0, Pace::AsFastAsPossible, &shutdown, |seq| {
            Ok(echo(seq, 1, 2, 3))
        })
        .expect_err("interrupted");
        assert!(matches!(e, BenchError::Interrupted));
    }

    #[test]
    fn periodic_pace_spaces_the_pings() {
        let shutdown = Shutdown::manual();
        let mut sent = Vec::new();
        let before = clock::now_ns();
        ping_pong(
            "fake",
            5,
            0,
            Pace::Periodic {
                period_ns: 1_000_000,
            },
            &shutdown,
            |seq| {
                let t = clock::now_ns();
                sent.push(t);
                Ok(echo(seq, t, t, t))
            },
        )
        .map(|rec| {
            assert_eq!(rec.summary().send_late.map(|l| l.n), Some(5));
        })
        .expect("fake transport");
        // Ping k goes out no earlier than its absolute deadline, k + 1 periods after the start.
        for (k, t) in sent.iter().enumerate() {
            assert!(
                *t >= before + (k as u64 + 1) * 1_000_000,
                "ping {k}: {sent:?}"
            );
        }
    }

    #[test]
    fn an_overrun_skips_periods_instead_of_catching_up() {
        let shutdown = Shutdown::manual();
        // 20 ms: the margins below (a quarter and a half period) must outlast a wake-up that a
        // busy 2-core machine delays by a few milliseconds (3 ms seen at a 1 ms period).
        let period = 20_000_000;
        let mut sent = Vec::new();
        let rec = ping_pong(
            "fake",
            4,
            0,
            Pace::Periodic { period_ns: period },
            &shutdown,
            |seq| {
                let t = clock::now_ns();
                sent.push(t);
                if seq == 1 {
                    // This exchange takes 2.5 periods.
                    clock::sleep_until_ns(t + 5 * period / 2);
                }
                Ok(echo(seq, t, t, clock::now_ns()))
            },
        )
        .expect("fake transport");
        assert!(rec.skipped >= 2, "skipped {}", rec.skipped);
        // No back-to-back catch-up: the ping after the overrun waits for the next deadline
        // (3 periods after ping 1 was due; catching up would send it 2.5 periods after ping 1
        // was sent). The margin between the two is what ping 1's own wake-up may be late by.
        assert!(sent[2] - sent[1] >= 11 * period / 4, "{sent:?}");
        assert!(sent[3] - sent[2] >= period / 2, "{sent:?}");
    }
}
