//! Latency statistics: one histogram type for the tick path of every process and for the
//! offline analysis of recordings, so both report the same quantiles the same way.

use serde::Serialize;

/// Largest latency a histogram resolves (100 s); larger values are recorded as this value.
const MAX_NS: u64 = 100_000_000_000;
/// Significant decimal digits: quantiles are exact to 0.1 %.
const DIGITS: u8 = 3;

/// A latency histogram in nanoseconds, allocated once: [`record_ns`](Self::record_ns) never
/// allocates, so it may run on a realtime path.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    h: hdrhistogram::Histogram<u64>,
    misses: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram covering 1 ns to 100 s.
    pub fn new() -> Self {
        Self {
            // The bounds are constants that hdrhistogram accepts, so this cannot fail.
            h: hdrhistogram::Histogram::new_with_bounds(1, MAX_NS, DIGITS)
                .expect("constant histogram bounds are valid"),
            misses: 0,
        }
    }

    /// Records one latency [ns]; 0 counts as 1 ns and values above 100 s as 100 s.
    pub fn record_ns(&mut self, ns: u64) {
        self.h.saturating_record(ns.clamp(1, MAX_NS));
    }

    /// Counts one event that has no latency because it did not happen in time (a late or
    /// missing message). Misses are reported beside the quantiles, never folded into them.
    pub fn miss(&mut self) {
        self.misses += 1;
    }

    /// Number of recorded latencies (misses not included).
    pub fn len(&self) -> u64 {
        self.h.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }

    /// Adds every sample and miss of `other`.
    pub fn merge(&mut self, other: &LatencyHistogram) {
        // Same bounds on both sides, so adding cannot fail.
        let _ = self.h.add(&other.h);
        self.misses += other.misses;
    }

    /// The latency at quantile `q` (0..=1) [ns]; 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.h.is_empty() {
            0
        } else {
            self.h.value_at_quantile(q.clamp(0.0, 1.0))
        }
    }

    /// Points of the cumulative distribution: (latency [ns], fraction of samples ≤ it), one per
    /// distinct histogram bucket, for plotting.
    pub fn cdf(&self) -> Vec<(u64, f64)> {
        let n = self.h.len() as f64;
        let mut out = Vec::new();
        let mut seen = 0u64;
        for v in self.h.iter_recorded() {
            seen += v.count_at_value();
            out.push((
                self.h.highest_equivalent(v.value_iterated_to()),
                seen as f64 / n,
            ));
        }
        out
    }

    /// p50 / p90 / p99 / p99.9 / max and counts.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            n: self.h.len(),
            misses: self.misses,
            p50_ns: self.quantile_ns(0.5),
            p90_ns: self.quantile_ns(0.9),
            p99_ns: self.quantile_ns(0.99),
            p999_ns: self.quantile_ns(0.999),
            max_ns: if self.h.is_empty() { 0 } else { self.h.max() },
        }
    }
}

/// Quantiles of a [`LatencyHistogram`] [ns].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LatencySummary {
    /// Samples recorded.
    pub n: u64,
    /// Events that missed (late or missing), not part of the quantiles.
    pub misses: u64,
    /// Median.
    pub p50_ns: u64,
    /// 90th percentile.
    pub p90_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Largest sample (to the histogram's resolution).
    pub max_ns: u64,
}

impl std::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let us = |ns: u64| ns as f64 / 1000.0;
        write!(
            f,
            "n {} p50 {:.1} µs p90 {:.1} µs p99 {:.1} µs p99.9 {:.1} µs max {:.1} µs misses {}",
            self.n,
            us(self.p50_ns),
            us(self.p90_ns),
            us(self.p99_ns),
            us(self.p999_ns),
            us(self.max_ns),
            self.misses
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = LatencyHistogram::new();
        for us in 1..=1000u64 {
            h.record_ns(us * 1000);
        }
        h.miss();
        let s = h.summary();
        assert_eq!((s.n, s.misses), (1000, 1));
        // 3 significant digits: within 0.1 % of the exact nearest-rank values.
        for (got, exact) in [
            (s.p50_ns, 500_000),
            (s.p90_ns, 900_000),
            (s.p99_ns, 990_000),
            (s.p999_ns, 999_000),
            (s.max_ns, 1_000_000),
        ] {
            let rel = (got as f64 - exact as f64).abs() / exact as f64;
            assert!(rel <= 1e-3, "{got} vs {exact}");
        }
        let cdf = h.cdf();
        assert!((cdf.last().map(|p| p.1).unwrap_or(0.0) - 1.0).abs() < 1e-12);
        assert!(cdf.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1));
    }

    #[test]
    fn out_of_range_values_saturate_and_empty_is_zero() {
        let mut h = LatencyHistogram::new();
        assert_eq!(h.summary(), LatencySummary::default());
        h.record_ns(0);
        h.record_ns(u64::MAX);
        assert_eq!(h.len(), 2);
        assert!(h.summary().max_ns >= MAX_NS);
    }
}
