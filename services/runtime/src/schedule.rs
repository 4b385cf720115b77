//! When the next message of a periodic publisher is due, estimated from the ticks and sampling
//! instants seen so far.
//!
//! A real plant's clock is no metronome: its period may be off nominal by a percent or more,
//! and its sampling instant jitters (a fieldbus cycle, an interrupt). Predicting from the
//! nominal period alone drifts by that error every tick, so a `deadline` waiter would soon wake
//! far too early and fall back to the listener on every message. So the period is estimated
//! (least squares over the last [`WINDOW`] ticks), and the next instant is the *earliest* one
//! consistent with every tick in the window at that period: a tick is never early, only late,
//! so one late tick does not shift the prediction, and a jittered schedule is predicted at its
//! earliest edge. Fixed size, allocation free.

/// Ticks the estimate remembers.
pub const WINDOW: usize = 256;
/// Fewest ticks the period is estimated from; before that the nominal one is used.
const MIN_FOR_PERIOD: usize = 8;
/// The estimated period stays within this fraction of the nominal one.
const MAX_PERIOD_ERROR: f64 = 0.1;

/// The publisher's schedule as seen so far.
#[derive(Debug, Clone)]
pub struct Schedule {
    nominal_ns: u64,
    /// (tick, sampling instant) of the last `len` ticks, oldest at `head`.
    seen: [(u64, u64); WINDOW],
    head: usize,
    len: usize,
    period_ns: f64,
}

impl Schedule {
    /// A schedule whose period is nominally `nominal_ns`.
    pub fn new(nominal_ns: u64) -> Self {
        Schedule {
            nominal_ns,
            seen: [(0, 0); WINDOW],
            head: 0,
            len: 0,
            period_ns: nominal_ns as f64,
        }
    }

    /// The period [ns] estimated so far (the nominal one until enough ticks were seen).
    pub fn period_ns(&self) -> f64 {
        self.period_ns
    }

    /// Takes in tick `tick`, sampled at `origin_ns`, and returns the instant tick `tick + 1`
    /// is due.
    pub fn observe(&mut self, tick: u64, origin_ns: u64) -> u64 {
        if let Some(&(last_tick, last_origin)) = self.newest() {
            let restarted = tick <= last_tick || origin_ns < last_origin;
            // Later than the schedule allows by more than a period: the publisher started a
            // new schedule (or stalled): start over from here.
            let shifted = origin_ns > self.due(tick).saturating_add(self.nominal_ns);
            if restarted || shifted {
                self.len = 0;
                self.head = 0;
                self.period_ns = self.nominal_ns as f64;
            }
        }
        if self.len == WINDOW {
            self.seen[self.head] = (tick, origin_ns);
            self.head = (self.head + 1) % WINDOW;
        } else {
            self.seen[(self.head + self.len) % WINDOW] = (tick, origin_ns);
            self.len += 1;
        }
        if self.len >= MIN_FOR_PERIOD {
            self.period_ns = self.fit_period();
        }
        self.due(tick.saturating_add(1))
    }

    fn newest(&self) -> Option<&(u64, u64)> {
        (self.len > 0).then(|| &self.seen[(self.head + self.len - 1) % WINDOW])
    }

    fn iter(&self) -> impl Iterator<Item = &(u64, u64)> {
        (0..self.len).map(move |i| &self.seen[(self.head + i) % WINDOW])
    }

    /// The earliest instant tick `tick` can come, given every tick seen and the period.
    fn due(&self, tick: u64) -> u64 {
        self.iter()
            .map(|&(k, origin)| {
                let ahead = tick.saturating_sub(k) as f64 * self.period_ns;
                origin.saturating_add(ahead as u64)
            })
            .min()
            .unwrap_or(0)
    }

    /// Least-squares slope of sampling instant over tick, within the allowed error.
    fn fit_period(&self) -> f64 {
        let &(k0, t0) = &self.seen[self.head];
        let n = self.len as f64;
        let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for &(k, t) in self.iter() {
            let x = (k - k0) as f64;
            let y = t.saturating_sub(t0) as f64;
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        let var = n * sxx - sx * sx;
        let nominal = self.nominal_ns as f64;
        if var <= 0.0 {
            return nominal;
        }
        let slope = (n * sxy - sx * sy) / var;
        if slope.is_finite() {
            slope.clamp(
                nominal * (1.0 - MAX_PERIOD_ERROR),
                nominal * (1.0 + MAX_PERIOD_ERROR),
            )
        } else {
            nominal
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 10_000_000;

    #[test]
    fn a_late_tick_does_not_shift_the_prediction() {
        let mut s = Schedule::new(P);
        assert_eq!(s.observe(0, 1_000), 1_000 + P);
        // Tick 1 is 3000 ns late: tick 2 is still due on the schedule.
        assert_eq!(s.observe(1, 1_000 + P + 3_000), 1_000 + 2 * P);
        // An earlier-than-estimated tick refines the schedule.
        assert_eq!(s.observe(2, 900 + 2 * P), 900 + 3 * P);
        // A restart of the schedule (more than a period later) starts over.
        assert_eq!(s.observe(3, 900 + 8 * P), 900 + 9 * P);
        // So do tick numbers that go backwards (the publisher restarted).
        assert_eq!(s.observe(0, 900 + 20 * P), 900 + 21 * P);
    }

    /// Over `ticks` ticks of a clock `rate` times the nominal period with up to `jitter_ns` of
    /// sampling jitter, the worst (earliest, latest) of prediction − arrival [ns] after the
    /// estimate has settled.
    fn prediction_error(rate: f64, jitter_ns: u64, ticks: u64) -> (i64, i64) {
        let mut s = Schedule::new(P);
        let period = P as f64 * rate;
        let at =
            |k: u64| 5_000_000_000 + (k as f64 * period) as u64 + crate::tick_jitter(k, jitter_ns);
        let mut worst = (0i64, 0i64);
        let mut predicted = 0;
        for k in 0..ticks {
            let arrival = at(k);
            if k > WINDOW as u64 {
                let e = predicted as i64 - arrival as i64;
                worst = (worst.0.min(e), worst.1.max(e));
            }
            predicted = s.observe(k, arrival);
        }
        worst
    }

    #[test]
    fn a_clock_off_nominal_is_predicted_at_its_own_period() {
        // Punctual: exact.
        assert_eq!(prediction_error(1.0, 0, 2000), (0, 0));
        // 1 % slow or fast, no jitter: within a microsecond (the nominal period alone would be
        // 100 µs further off every tick).
        for rate in [0.99, 1.01] {
            let (early, late) = prediction_error(rate, 0, 2000);
            assert!(
                early > -1_000 && late < 1_000,
                "{rate}: {early} / {late} ns"
            );
        }
    }

    #[test]
    fn a_jittered_clock_is_predicted_at_its_earliest_edge() {
        // 2 ms of jitter, 1 % off either way: the prediction is less than the default
        // `wake_early_us` (200 µs) after the message, so the waiter is polling when it comes,
        // and at most the jitter (plus the slope's error) before it.
        for rate in [0.99, 1.0, 1.01] {
            let (early, late) = prediction_error(rate, 2_000_000, 5000);
            assert!(
                late <= 150_000,
                "{rate}: predicted {late} ns after the message"
            );
            assert!(
                early >= -2_300_000,
                "{rate}: predicted {early} ns before it"
            );
        }
    }

    #[test]
    fn the_period_estimate_stays_within_ten_percent_of_nominal() {
        let mut s = Schedule::new(P);
        for k in 0..100 {
            s.observe(k, k * 3 * P / 2);
            assert!(s.period_ns() <= P as f64 * 1.1, "{}", s.period_ns());
        }
    }
}
