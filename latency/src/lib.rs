//! Per-hop latency analysis of an xcav recording.
//!
//! [`LatencyReport::of`] joins the recorded messages by `header.tick` (`state[k]` is the
//! [`PlantState`] of tick k, first message per tick wins) and measures every hop of the tick path
//! with the project's one quantile definition, [`xcav_runtime::LatencyHistogram`] (3 significant
//! digits: quantiles exact to 0.1 %). All times are the contract's CLOCK_MONOTONIC header stamps.
//!
//! A sample whose stamps are missing (0) or whose difference would be negative is skipped; it is
//! counted as a *miss* only where the hop says so. Misses are reported beside the quantiles, not
//! folded into them (except for the plant period error, see hop 11).
//!
//! # Hops
//!
//! Rows appear in this order; `<c>` is `boom`, `arm`, `bucket`, `<p>` each participant of
//! `xcav/sys/done` (alphabetical).
//!
//! 1. **`plant: sampled → published`** = `state.t_pub − state.t_origin`, every state.
//!    Misses: none.
//! 2. **`state → ctrl-<c> received`** = `cmd.t_recv − state[cmd.tick].t_pub`, every command.
//!    Misses: none.
//! 3. **`ctrl-<c>: received → command published`** = `cmd.t_pub − cmd.t_recv`, every command.
//!    Misses: none.
//! 4. **`sensor → command <c>`** = `cmd.t_pub − state[cmd.tick].t_origin`, every command.
//!    Misses: recorded states (except the one with the highest tick, whose command the recording
//!    may have cut off) without a command of that cylinder for their tick.
//! 5. **`command <c> → plant received`** = `state[k+1].cmd_recv_ns[c] − cmd(k).t_pub`, for the
//!    states k+1 whose `cmd_tick_applied[c] == k`. Misses: the states k+1 (with state k
//!    recorded) whose `cmd_tick_applied[c] != k`: the plant did not have tick k's command in time
//!    (late, stale or none).
//! 6. **`sensor → actuator`** = `state[k+1].t_actuated_ns − state[k].t_origin`, for the states
//!    k+1 whose three `cmd_tick_applied` all equal k. Misses: the other states k+1 (with state k
//!    recorded): the plant actuated at the fallback deadline.
//! 7. **`planner: sensor → setpoint`** = `sp.t_pub − state[sp.tick − 1].t_origin` (the planner
//!    publishes the setpoint for k+1 on state k). Misses: none.
//! 8. **`setpoint age at use <c>`** = `cmd.t_recv − setpoint[cmd.setpoint_tick].t_pub`: how long
//!    the setpoint was ready before the controller used it, for commands with
//!    `setpoint_tick == tick` (a setpoint published after the state arrived gives a negative age
//!    and is skipped). Misses: commands computed from another tick's setpoint or none
//!    (`setpoint_tick != tick`, including `u64::MAX`).
//! 9. **`weights <c>: published → applied`** = `cmd.t_recv − w.t_pub` in µs and, as the row
//!    **`weights <c>: published → applied [ticks]`**, `cmd.tick − w.tick` in ticks, where `cmd`
//!    is the first command (lowest tick) with `weights_version == w.version`, once per published
//!    version. Misses: published versions no command ever used (superseded before use, or
//!    published after the last command).
//! 10. **`state → <p> received`** = `ack.t_recv − state[ack.tick].t_pub` (not for `ctrl-*`,
//!     whose receive is hop 2) and **`<p>: tick work`**
//!     = `ack.t_done − ack.t_recv` (for `learner` this is the learner step time), every
//!     `TickDone` of that participant. Misses: none.
//! 11. **`plant period error`** = `state.t_origin − state.t_deadline` for states with
//!     `t_deadline_ns > 0` (realtime). Misses: states that started more than half a period late;
//!     they are part of the quantiles too. The period is the median of the deadline steps
//!     (per tick), or of the `time_s` steps when there are no deadlines; without either no miss
//!     is counted.
#![warn(missing_docs)]

mod comparison;
mod markdown;

pub use comparison::{Column, Comparison, ComparisonError, Run, Stat};
pub use markdown::{markdown_table, ReportError};

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde_json::{json, Map, Value};
use shm_types::{cylinder_name, Command, PlantState, Setpoint, TickDone, Weights, N_CYLINDERS};
use xcav_recorder::Recording;
use xcav_runtime::{LatencyHistogram, LatencySummary};

const MISS_NONE: &str = "never counted";
const MISS_NO_COMMAND: &str =
    "a recorded state (except the last) without a command of this cylinder for its tick";
const MISS_NOT_APPLIED: &str =
    "the plant's next state did not apply this tick's command (late, stale or none)";
const MISS_FALLBACK: &str =
    "the plant's next state did not apply all three commands of the tick (fallback at the deadline)";
const MISS_SETPOINT: &str =
    "the command used another tick's setpoint or none (setpoint_tick != tick)";
const MISS_WEIGHTS: &str = "a published weights version that no command ever used";
const MISS_PERIOD: &str =
    "the plant period started more than half a period late (also part of the quantiles)";

/// The unit of a row's quantiles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Time; the summary's `*_ns` fields are nanoseconds, shown in µs.
    Micros,
    /// Plant ticks; the summary's `*_ns` fields hold ticks (the histogram's floor makes a delay
    /// of 0 ticks count as 1).
    Ticks,
}

/// One hop of the tick path: its quantiles and misses.
#[derive(Debug, Clone, PartialEq)]
pub struct HopRow {
    /// The hop's name, e.g. `sensor → command boom` (see the crate docs for every definition).
    pub hop: String,
    /// The unit of `summary`.
    pub unit: Unit,
    /// Samples, misses and quantiles.
    pub summary: LatencySummary,
    /// What one miss of this hop is.
    pub miss_meaning: &'static str,
}

/// The latency of every hop of a recording.
#[derive(Debug, Clone, Default)]
pub struct LatencyReport {
    /// One row per hop, in the order of the crate docs.
    pub rows: Vec<HopRow>,
    /// The histogram behind each row: `histograms[i]` belongs to `rows[i]` (for plotting).
    pub histograms: Vec<LatencyHistogram>,
}

/// `later − earlier` in ns; `None` when a stamp is missing (0) or the difference is negative.
fn span(later: u64, earlier: u64) -> Option<u64> {
    if later == 0 || earlier == 0 {
        None
    } else {
        later.checked_sub(earlier)
    }
}

/// Records `v` when there is one.
fn record(h: &mut LatencyHistogram, v: Option<u64>) {
    if let Some(v) = v {
        h.record_ns(v);
    }
}

/// The recording's messages keyed by tick; the first message of a tick wins.
struct Index<'a> {
    states: BTreeMap<u64, &'a PlantState>,
    setpoints: BTreeMap<u64, &'a Setpoint>,
    commands: [BTreeMap<u64, &'a Command>; N_CYLINDERS],
}

impl<'a> Index<'a> {
    fn new(rec: &'a Recording) -> Self {
        fn by_tick<T>(msgs: &[T], tick: impl Fn(&T) -> u64) -> BTreeMap<u64, &T> {
            let mut m = BTreeMap::new();
            for msg in msgs {
                m.entry(tick(msg)).or_insert(msg);
            }
            m
        }
        Self {
            states: by_tick(&rec.states, |s| s.header.tick),
            setpoints: by_tick(&rec.setpoints, |s| s.header.tick),
            commands: std::array::from_fn(|c| by_tick(&rec.commands[c], |m| m.header.tick)),
        }
    }

    /// The pairs (state k, state k+1) with both recorded.
    fn consecutive(&self) -> impl Iterator<Item = (u64, &'a PlantState, &'a PlantState)> + '_ {
        self.states.iter().filter_map(|(&k1, &next)| {
            let k = k1.checked_sub(1)?;
            self.states.get(&k).map(|&prev| (k, prev, next))
        })
    }
}

/// Collects rows and their histograms.
#[derive(Default)]
struct Builder(LatencyReport);

impl Builder {
    fn push(&mut self, hop: String, unit: Unit, miss_meaning: &'static str, h: LatencyHistogram) {
        self.0.rows.push(HopRow {
            hop,
            unit,
            summary: h.summary(),
            miss_meaning,
        });
        self.0.histograms.push(h);
    }
}

/// The median of `v` (upper median for even lengths).
fn median(mut v: Vec<u64>) -> Option<u64> {
    v.sort_unstable();
    v.get(v.len() / 2).copied()
}

/// The plant period in ns from the deadline steps, or the `time_s` steps without deadlines.
fn period_ns(states: &BTreeMap<u64, &PlantState>) -> Option<u64> {
    let mut by_deadline = Vec::new();
    let mut by_time = Vec::new();
    for ((&ka, a), (&kb, b)) in states.iter().zip(states.iter().skip(1)) {
        // Keys are sorted and distinct, so dk ≥ 1.
        let dk = kb.saturating_sub(ka).max(1);
        if a.t_deadline_ns > 0 && b.t_deadline_ns > a.t_deadline_ns {
            by_deadline.push((b.t_deadline_ns - a.t_deadline_ns) / dk);
        }
        let dt_ns = (b.time_s - a.time_s) / dk as f64 * 1e9;
        if (1.0..1e18).contains(&dt_ns) {
            by_time.push(dt_ns.round() as u64);
        }
    }
    median(by_deadline)
        .or_else(|| median(by_time))
        .filter(|&p| p > 0)
}

impl LatencyReport {
    /// Measures every hop of `rec` (definitions in the crate docs). Odd values never panic: they
    /// only leave rows with fewer samples.
    pub fn of(rec: &Recording) -> LatencyReport {
        let ix = Index::new(rec);
        let mut b = Builder::default();
        let cyl = cylinder_name;

        // 1. plant: sampled → published
        let mut h = LatencyHistogram::new();
        for s in &rec.states {
            record(&mut h, span(s.header.t_pub_ns, s.header.t_origin_ns));
        }
        b.push(
            "plant: sampled → published".into(),
            Unit::Micros,
            MISS_NONE,
            h,
        );

        // 2. state → ctrl-<c> received
        for c in 0..N_CYLINDERS {
            let mut h = LatencyHistogram::new();
            for cmd in &rec.commands[c] {
                if let Some(st) = ix.states.get(&cmd.header.tick) {
                    record(&mut h, span(cmd.header.t_recv_ns, st.header.t_pub_ns));
                }
            }
            let hop = format!("state → ctrl-{} received", cyl(c));
            b.push(hop, Unit::Micros, MISS_NONE, h);
        }

        // 3. ctrl-<c>: received → command published
        for c in 0..N_CYLINDERS {
            let mut h = LatencyHistogram::new();
            for cmd in &rec.commands[c] {
                record(&mut h, span(cmd.header.t_pub_ns, cmd.header.t_recv_ns));
            }
            let hop = format!("ctrl-{}: received → command published", cyl(c));
            b.push(hop, Unit::Micros, MISS_NONE, h);
        }

        // 4. sensor → command <c>
        let last_tick = ix.states.keys().next_back().copied();
        for c in 0..N_CYLINDERS {
            let mut h = LatencyHistogram::new();
            for cmd in &rec.commands[c] {
                if let Some(st) = ix.states.get(&cmd.header.tick) {
                    record(&mut h, span(cmd.header.t_pub_ns, st.header.t_origin_ns));
                }
            }
            for &k in ix.states.keys() {
                if Some(k) != last_tick && !ix.commands[c].contains_key(&k) {
                    h.miss();
                }
            }
            b.push(
                format!("sensor → command {}", cyl(c)),
                Unit::Micros,
                MISS_NO_COMMAND,
                h,
            );
        }

        // 5. command <c> → plant received
        for c in 0..N_CYLINDERS {
            let mut h = LatencyHistogram::new();
            for (k, _, next) in ix.consecutive() {
                if next.cmd_tick_applied[c] != k {
                    h.miss();
                } else if let Some(cmd) = ix.commands[c].get(&k) {
                    record(&mut h, span(next.cmd_recv_ns[c], cmd.header.t_pub_ns));
                }
            }
            let hop = format!("command {} → plant received", cyl(c));
            b.push(hop, Unit::Micros, MISS_NOT_APPLIED, h);
        }

        // 6. sensor → actuator
        let mut h = LatencyHistogram::new();
        for (k, prev, next) in ix.consecutive() {
            if next.cmd_tick_applied.iter().all(|&t| t == k) {
                record(&mut h, span(next.t_actuated_ns, prev.header.t_origin_ns));
            } else {
                h.miss();
            }
        }
        b.push("sensor → actuator".into(), Unit::Micros, MISS_FALLBACK, h);

        // 7. planner: sensor → setpoint
        let mut h = LatencyHistogram::new();
        for sp in &rec.setpoints {
            let st = sp
                .header
                .tick
                .checked_sub(1)
                .and_then(|k| ix.states.get(&k));
            if let Some(st) = st {
                record(&mut h, span(sp.header.t_pub_ns, st.header.t_origin_ns));
            }
        }
        b.push(
            "planner: sensor → setpoint".into(),
            Unit::Micros,
            MISS_NONE,
            h,
        );

        // 8. setpoint age at use <c>
        for c in 0..N_CYLINDERS {
            let mut h = LatencyHistogram::new();
            for cmd in &rec.commands[c] {
                if cmd.setpoint_tick != cmd.header.tick {
                    h.miss();
                } else if let Some(sp) = ix.setpoints.get(&cmd.setpoint_tick) {
                    record(&mut h, span(cmd.header.t_recv_ns, sp.header.t_pub_ns));
                }
            }
            let hop = format!("setpoint age at use {}", cyl(c));
            b.push(hop, Unit::Micros, MISS_SETPOINT, h);
        }

        // 9. weights <c>: published → applied, in µs and in ticks
        for c in 0..N_CYLINDERS {
            let (us, ticks) = weights_hop(&rec.commands[c], &rec.weights[c]);
            let hop = format!("weights {}: published → applied", cyl(c));
            b.push(hop.clone(), Unit::Micros, MISS_WEIGHTS, us);
            b.push(format!("{hop} [ticks]"), Unit::Ticks, MISS_WEIGHTS, ticks);
        }

        // 10. state → <p> received, <p>: tick work
        let mut by_participant: BTreeMap<&str, Vec<&TickDone>> = BTreeMap::new();
        for ack in &rec.acks {
            let p = match ack.participant.as_str() {
                "" => "?",
                p => p,
            };
            by_participant.entry(p).or_default().push(ack);
        }
        for (p, acks) in &by_participant {
            let mut recv = LatencyHistogram::new();
            let mut work = LatencyHistogram::new();
            for ack in acks {
                if let Some(st) = ix.states.get(&ack.header.tick) {
                    record(&mut recv, span(ack.header.t_recv_ns, st.header.t_pub_ns));
                }
                record(&mut work, span(ack.t_done_ns, ack.header.t_recv_ns));
            }
            // A controller's receive is hop 2 already (from its commands); no duplicate row.
            if !p.starts_with("ctrl-") {
                b.push(
                    format!("state → {p} received"),
                    Unit::Micros,
                    MISS_NONE,
                    recv,
                );
            }
            b.push(format!("{p}: tick work"), Unit::Micros, MISS_NONE, work);
        }

        // 11. plant period error
        let half_period = period_ns(&ix.states).map(|p| p / 2);
        let mut h = LatencyHistogram::new();
        for s in rec.states.iter().filter(|s| s.t_deadline_ns > 0) {
            if let Some(e) = span(s.header.t_origin_ns, s.t_deadline_ns) {
                h.record_ns(e);
                if half_period.is_some_and(|hp| e > hp) {
                    h.miss();
                }
            }
        }
        b.push("plant period error".into(), Unit::Micros, MISS_PERIOD, h);

        b.0
    }

    /// The row named `hop` and its histogram.
    pub fn get(&self, hop: &str) -> Option<(&HopRow, &LatencyHistogram)> {
        let i = self.rows.iter().position(|r| r.hop == hop)?;
        Some((&self.rows[i], self.histograms.get(i)?))
    }

    /// `{"rows": [...]}`: per row `hop`, `unit` (`us` or `ticks`), `n`, `misses`,
    /// `miss_meaning` and `p50_us`, `p90_us`, `p99_us`, `p999_us`, `max_us` (floats, µs) or
    /// `p50_ticks` .. `max_ticks` (integers); the quantiles are `null` when `n` is 0.
    pub fn to_json(&self) -> Value {
        let rows: Vec<Value> = self
            .rows
            .iter()
            .map(|r| {
                let s = &r.summary;
                let mut m = Map::new();
                m.insert("hop".into(), json!(r.hop));
                let suffix = match r.unit {
                    Unit::Micros => "us",
                    Unit::Ticks => "ticks",
                };
                m.insert("unit".into(), json!(suffix));
                m.insert("n".into(), json!(s.n));
                m.insert("misses".into(), json!(s.misses));
                for (key, v) in quantiles(s) {
                    let value = match (s.n, r.unit) {
                        (0, _) => Value::Null,
                        (_, Unit::Micros) => json!(v as f64 / 1000.0),
                        (_, Unit::Ticks) => json!(v),
                    };
                    m.insert(format!("{key}_{suffix}"), value);
                }
                m.insert("miss_meaning".into(), json!(r.miss_meaning));
                Value::Object(m)
            })
            .collect();
        json!({ "rows": rows })
    }

    /// Draws the cumulative distribution of the critical-path hops (plant publish, state →
    /// controller, sensor → command, command → plant, sensor → actuator, period error, learner
    /// step) that have samples, log x axis in µs.
    pub fn write_cdf_png(&self, path: &Path) -> Result<(), xcav_plot::PlotError> {
        // The critical path only: thirty curves in one chart cannot be read.
        let key = |hop: &str| {
            hop.starts_with("sensor → ")
                || hop.starts_with("state → ctrl-")
                || hop.starts_with("command ")
                || hop == "plant: sampled → published"
                || hop == "plant period error"
                || hop == "learner: tick work"
        };
        let series: Vec<xcav_plot::Series> = self
            .rows
            .iter()
            .zip(&self.histograms)
            .filter(|(r, h)| r.unit == Unit::Micros && !h.is_empty() && key(&r.hop))
            .enumerate()
            .map(|(i, (r, h))| xcav_plot::Series {
                name: r.hop.clone(),
                points: h
                    .cdf()
                    .into_iter()
                    .map(|(ns, f)| (ns as f64 / 1000.0, f))
                    .collect(),
                // Past the ten base colours, alternate blocks of ten are dashed to tell them apart.
                style: if (i / 10) % 2 == 1 {
                    xcav_plot::Style::Dashed
                } else {
                    xcav_plot::Style::Line
                },
            })
            .collect();
        // Tall enough for a legend entry per series beside the curves.
        let height = (300 + 18 * series.len() as u32).clamp(900, xcav_plot::MAX_SIDE);
        let chart = xcav_plot::Chart {
            title: "Latency per hop on the critical path (CDF; `xcav latency` lists every hop)"
                .into(),
            x_label: "latency [µs]".into(),
            y_label: "fraction of samples ≤ latency".into(),
            x_log: true,
            y_log: false,
            series,
        };
        xcav_plot::render_png(&chart, path, 1600, height)
    }
}

/// The quantile columns of a summary, in table order.
fn quantiles(s: &LatencySummary) -> [(&'static str, u64); 5] {
    [
        ("p50", s.p50_ns),
        ("p90", s.p90_ns),
        ("p99", s.p99_ns),
        ("p999", s.p999_ns),
        ("max", s.max_ns),
    ]
}

/// Hop 9 for one cylinder: (µs histogram, ticks histogram).
fn weights_hop(commands: &[Command], weights: &[Weights]) -> (LatencyHistogram, LatencyHistogram) {
    let mut first_use: BTreeMap<u64, &Command> = BTreeMap::new();
    for cmd in commands {
        let e = first_use.entry(cmd.weights_version).or_insert(cmd);
        if cmd.header.tick < e.header.tick {
            *e = cmd;
        }
    }
    let mut published: BTreeMap<u64, &Weights> = BTreeMap::new();
    for w in weights {
        published.entry(w.version).or_insert(w);
    }
    let mut us = LatencyHistogram::new();
    let mut ticks = LatencyHistogram::new();
    for (v, w) in &published {
        match first_use.get(v) {
            Some(cmd) => {
                record(&mut us, span(cmd.header.t_recv_ns, w.header.t_pub_ns));
                record(&mut ticks, cmd.header.tick.checked_sub(w.header.tick));
            }
            None => {
                us.miss();
                ticks.miss();
            }
        }
    }
    (us, ticks)
}

impl fmt::Display for LatencyReport {
    /// An aligned table, times in µs with one decimal, `[ticks]` rows in plant ticks.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let w = self
            .rows
            .iter()
            .map(|r| r.hop.chars().count())
            .chain([3])
            .max()
            .unwrap_or(3);
        writeln!(
            f,
            "{:<w$}  {:>7}  {:>9}  {:>9}  {:>9}  {:>9}  {:>9}  {:>7}",
            "hop", "n", "p50", "p90", "p99", "p99.9", "max", "misses"
        )?;
        for r in &self.rows {
            let s = &r.summary;
            write!(f, "{:<w$}  {:>7}", r.hop, s.n)?;
            for (_, v) in quantiles(s) {
                match (s.n, r.unit) {
                    (0, _) => write!(f, "  {:>9}", "-")?,
                    (_, Unit::Micros) => write!(f, "  {:>9.1}", v as f64 / 1000.0)?,
                    (_, Unit::Ticks) => write!(f, "  {v:>9}")?,
                }
            }
            writeln!(f, "  {:>7}", s.misses)?;
        }
        writeln!(f, "times in µs; rows marked [ticks] in plant ticks")
    }
}

#[cfg(test)]
mod tests;
