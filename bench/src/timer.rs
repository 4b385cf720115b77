//! `xcav bench timer`: how late a lone realtime thread wakes from an absolute-deadline sleep on
//! this machine, without the stack (in the manner of `cyclictest`). The stack's plant sleeps the
//! same way, so stalls that show here come from below the stack (kernel, hypervisor), not from
//! it.

use std::time::Duration;

use serde::Serialize;
use xcav_runtime::{clock, LatencyHistogram, LatencySummary, RealtimeSettings, SchedPolicy};

use crate::BenchError;

/// A wake-up later than this is a stall.
const STALL_NS: u64 = 1_000_000;
/// Stalls listed individually (the largest).
const LISTED_STALLS: usize = 10;

/// `xcav bench timer`.
#[derive(Debug, Clone, clap::Args)]
pub struct TimerArgs {
    /// How long to measure [s].
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Sleep period [µs] (the stack's default period is 10 000).
    #[arg(long, default_value_t = 10_000)]
    pub period_us: u64,
    /// SCHED_FIFO priority (the stack's plant has 90); 0 measures a time-shared thread.
    #[arg(long, default_value_t = 90)]
    pub priority: u8,
    /// The CPU to run on (the stack's plant has CPU 1); none: any.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Print the result as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

impl TimerArgs {
    /// Checks the values, naming the bad option.
    pub fn validate(&self) -> Result<(), BenchError> {
        let bad = |option: &str, reason: String| BenchError::Args(format!("{option}: {reason}"));
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 86_400.0) {
            return Err(bad(
                "--duration",
                format!("must be in (0, 86400] s, got {}", self.duration),
            ));
        }
        if !(100..=1_000_000).contains(&self.period_us) {
            return Err(bad(
                "--period-us",
                format!("must be in 100..=1000000 µs, got {}", self.period_us),
            ));
        }
        self.realtime().validate().map_err(|(field, reason)| {
            bad(
                if field == "cpus" {
                    "--cpu"
                } else {
                    "--priority"
                },
                reason,
            )
        })
    }

    fn realtime(&self) -> RealtimeSettings {
        RealtimeSettings {
            policy: if self.priority == 0 {
                SchedPolicy::Other
            } else {
                SchedPolicy::Fifo
            },
            priority: self.priority,
            cpus: self.cpu.into_iter().collect(),
            mlockall: true,
            prefault_stack_kib: 256,
        }
    }
}

/// One wake-up later than [`STALL_NS`].
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Stall {
    /// Seconds since the start of the measurement.
    pub at_s: f64,
    /// How late [ms].
    pub late_ms: f64,
}

/// What `xcav bench timer` measured.
#[derive(Debug, Clone, Serialize)]
pub struct TimerReport {
    /// Sleep period [µs].
    pub period_us: u64,
    /// What the OS granted (policy, priority, CPUs, mlockall), and what it refused.
    pub granted: String,
    /// Wake-up lateness: actual − scheduled wake-up.
    pub lateness: LatencySummary,
    /// Wake-ups later than 1 ms.
    pub stalls: u64,
    /// Separate stalls: a run of consecutive late wake-ups (one stall that spans several
    /// periods) counts once.
    pub stall_events: u64,
    /// The largest of them, largest first.
    pub largest_stalls: Vec<Stall>,
    /// CPU time stolen by the hypervisor during the measurement, all CPUs (`/proc/stat`), [ms];
    /// `None` where the kernel does not say.
    pub steal_ms: Option<f64>,
}

impl std::fmt::Display for TimerReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "timer wake-up lateness, {} µs period ({})",
            self.period_us, self.granted
        )?;
        writeln!(f, "  {}", self.lateness)?;
        write!(
            f,
            "  wake-ups > 1 ms late: {} in {} separate stalls",
            self.stalls, self.stall_events
        )?;
        for s in &self.largest_stalls {
            write!(f, "; {:.2} ms at {:.1} s", s.late_ms, s.at_s)?;
        }
        writeln!(f)?;
        match self.steal_ms {
            Some(ms) => write!(f, "  hypervisor steal during the run: {ms:.1} ms"),
            None => write!(f, "  hypervisor steal: not reported by this kernel"),
        }
    }
}

/// Total steal time of all CPUs [ms] from `/proc/stat` (USER_HZ ticks).
fn steal_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let cpu = stat.lines().find(|l| l.starts_with("cpu "))?;
    let steal: f64 = cpu.split_whitespace().nth(8)?.parse().ok()?;
    // SAFETY: plain query.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| steal * 1000.0 / hz as f64)
}

/// Runs the measurement on the calling thread.
pub fn run_timer(a: &TimerArgs) -> anyhow::Result<TimerReport> {
    a.validate()?;
    let granted = a.realtime().apply();
    xcav_runtime::remove_timer_slack();
    let granted_text = format!(
        "{} {}, CPUs {:#x}{}",
        granted.policy.name(),
        granted.priority,
        granted.cpu_mask,
        if granted.notes.is_empty() {
            String::new()
        } else {
            format!("; refused: {}", granted.notes.join("; "))
        }
    );
    let period = a.period_us * 1000;
    let n = (Duration::from_secs_f64(a.duration).as_nanos() as u64 / period).max(1);
    let mut hist = LatencyHistogram::new();
    let mut stalls: Vec<Stall> = Vec::with_capacity(LISTED_STALLS + 1);
    let mut stall_count = 0u64;
    let mut stall_events = 0u64;
    let mut previous_late = false;
    let steal_before = steal_ms();
    let t0 = clock::now_ns() + period;
    for k in 0..n {
        let deadline = t0 + k * period;
        clock::sleep_until_ns(deadline);
        let late = clock::now_ns().saturating_sub(deadline);
        hist.record_ns(late);
        let is_late = late > STALL_NS;
        stall_events += u64::from(is_late && !previous_late);
        previous_late = is_late;
        if is_late {
            stall_count += 1;
            stalls.push(Stall {
                at_s: (deadline - t0) as f64 * 1e-9,
                late_ms: late as f64 * 1e-6,
            });
            stalls.sort_by(|x, y| y.late_ms.total_cmp(&x.late_ms));
            stalls.truncate(LISTED_STALLS);
        }
    }
    let steal = steal_before.zip(steal_ms()).map(|(b, e)| e - b);
    let report = TimerReport {
        period_us: a.period_us,
        granted: granted_text,
        lateness: hist.summary(),
        stalls: stall_count,
        stall_events,
        largest_stalls: stalls,
        steal_ms: steal,
    };
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> TimerArgs {
        TimerArgs {
            duration: 0.05,
            period_us: 1000,
            priority: 0,
            cpu: None,
            json: false,
        }
    }

    #[test]
    fn bad_options_are_named() {
        for (a, option) in [
            (
                TimerArgs {
                    duration: 0.0,
                    ..args()
                },
                "--duration",
            ),
            (
                TimerArgs {
                    duration: f64::NAN,
                    ..args()
                },
                "--duration",
            ),
            (
                TimerArgs {
                    period_us: 10,
                    ..args()
                },
                "--period-us",
            ),
            (
                TimerArgs {
                    priority: 120,
                    ..args()
                },
                "--priority",
            ),
            (
                TimerArgs {
                    cpu: Some(64),
                    ..args()
                },
                "--cpu",
            ),
        ] {
            let e = a.validate().expect_err(option).to_string();
            assert!(e.contains(option), "{e}");
        }
        assert!(args().validate().is_ok());
    }

    #[test]
    fn a_short_time_shared_run_counts_every_wake_up() {
        let r = run_timer(&args()).expect("runs");
        assert_eq!(r.lateness.n, 50);
        assert!(r.lateness.p50_ns <= r.lateness.p99_ns && r.lateness.p99_ns <= r.lateness.max_ns);
        assert!(r.largest_stalls.len() as u64 <= r.stalls.min(LISTED_STALLS as u64));
        assert!(r.stall_events <= r.stalls);
    }
}
