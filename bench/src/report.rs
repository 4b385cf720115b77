//! The results: the table on stdout, the JSON file and the log-log plot.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use serde::Serialize;
use xcav_plot::Style;
use xcav_runtime::LatencySummary;

use crate::frame::Payload;
use crate::machine::{self, Machine};
use crate::measure::{CellSummary, Recorded};
use crate::{IpcArgs, Transport};

/// One transport × payload cell.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Transport.
    #[serde(serialize_with = "transport_name")]
    pub transport: Transport,
    /// How it was measured.
    pub method: &'static str,
    /// Payload.
    #[serde(serialize_with = "payload_name")]
    pub payload: Payload,
    /// Message size in bytes.
    pub bytes: usize,
    /// Samples asked for (each recorded sample is one ping and its echo).
    pub samples: usize,
    /// Quantiles (ns).
    #[serde(flatten)]
    pub summary: CellSummary,
}

fn transport_name<S: serde::Serializer>(t: &Transport, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(t.name())
}

fn payload_name<S: serde::Serializer>(p: &Payload, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(p.name())
}

impl Row {
    /// The row of a measured cell.
    pub fn new(transport: Transport, payload: Payload, samples: usize, rec: &Recorded) -> Self {
        Self {
            transport,
            method: transport.description(),
            payload,
            bytes: payload.bytes(),
            samples,
            summary: rec.summary(),
        }
    }
}

/// The two ratios the project has targets for (one-way p50, as measured).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Ratios {
    /// `stack-poll` / `iox-poll`, PlantState size (target ≤ 1.5).
    pub stack_over_raw_plant_state: Option<f64>,
    /// `iox-poll` 1 MiB / `iox-poll` PlantState size (target ≤ 2).
    pub iox_1mib_over_plant_state: Option<f64>,
}

/// Settings the numbers depend on.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    /// Samples per cell.
    pub samples: usize,
    /// Cap of the periodic cells.
    pub periodic_samples: usize,
    /// Discarded pings per cell.
    pub warmup: usize,
    /// Ping period of the periodic cells (µs).
    pub period_us: u64,
    /// Deadline strategy: wake early (µs).
    pub wake_early_us: u64,
    /// Deadline strategy: longest poll (µs).
    pub max_spin_us: u64,
    /// Longest wait for one message (ms).
    pub timeout_ms: u64,
    /// iceoryx2 crate version.
    pub iceoryx2: &'static str,
}

/// Everything one run measured.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Where.
    pub machine: Machine,
    /// With what.
    pub settings: Settings,
    /// The matrix.
    pub rows: Vec<Row>,
    /// The target ratios.
    pub ratios: Ratios,
    /// Wall time of the whole run (s).
    pub elapsed_s: f64,
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

impl Report {
    /// Collects the rows with the machine facts and settings.
    pub fn new(args: &IpcArgs, rows: Vec<Row>, elapsed: Duration) -> Self {
        let p50 = |t: Transport, p: Payload| {
            rows.iter()
                .find(|r| r.transport == t && r.payload == p)
                .map(|r| r.summary.one_way.p50_ns as f64)
        };
        let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) if b > 0.0 => Some(a / b),
            _ => None,
        };
        let raw_plant = p50(Transport::IoxPoll, Payload::PlantState);
        let ratios = Ratios {
            stack_over_raw_plant_state: ratio(
                p50(Transport::StackPoll, Payload::PlantState),
                raw_plant,
            ),
            iox_1mib_over_plant_state: ratio(p50(Transport::IoxPoll, Payload::Mib1), raw_plant),
        };
        Self {
            machine: machine::facts(),
            settings: Settings {
                samples: args.samples,
                periodic_samples: args.samples.min(args.periodic_samples),
                warmup: args.warmup,
                period_us: args.period_us,
                wake_early_us: args.wake_early_us,
                max_spin_us: args.max_spin_us,
                timeout_ms: args.timeout_ms,
                iceoryx2: "0.10.0",
            },
            rows,
            ratios,
            elapsed_s: elapsed.as_secs_f64(),
        }
    }

    /// The aligned table with the two ratio lines.
    pub fn table(&self) -> String {
        let s = &self.settings;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "IPC latency between two processes: {} CPUs, {} {} ({} samples per cell, periodic cells {} at {} µs, {} warm-up pings discarded)",
            self.machine.cpus,
            self.machine.kernel.sysname,
            self.machine.kernel.release,
            s.samples,
            s.periodic_samples,
            s.period_us,
            s.warmup
        );
        let (tw, pw) = (15, 19);
        let quad = |a: &str, b: &str, c: &str, d: &str| format!("{a:>9} {b:>9} {c:>9} {d:>9}");
        let _ = writeln!(
            out,
            "{:tw$} {:pw$} {:>6}  {:^39}  {:^39}",
            "", "", "", "one way [µs]", "round trip [µs]"
        );
        let _ = writeln!(
            out,
            "{:tw$} {:pw$} {:>6}  {}  {}",
            "transport",
            "payload",
            "n",
            quad("p50", "p99", "p99.9", "max"),
            quad("p50", "p99", "p99.9", "max")
        );
        let cells = |l: &LatencySummary| {
            format!(
                "{:>9.2} {:>9.2} {:>9.2} {:>9.2}",
                us(l.p50_ns),
                us(l.p99_ns),
                us(l.p999_ns),
                us(l.max_ns)
            )
        };
        for r in &self.rows {
            let _ = writeln!(
                out,
                "{:tw$} {:pw$} {:>6}  {}  {}",
                r.transport.name(),
                r.payload.label(),
                r.summary.one_way.n,
                cells(&r.summary.one_way),
                cells(&r.summary.round_trip)
            );
        }
        let show = |v: Option<f64>| {
            v.map_or_else(|| "n/a (not measured)".to_string(), |x| format!("{x:.2}×"))
        };
        let _ = writeln!(
            out,
            "stack path / raw iceoryx2, PlantState, one-way p50, polling: {} (target ≤ 1.5×)",
            show(self.ratios.stack_over_raw_plant_state)
        );
        let _ = writeln!(
            out,
            "iceoryx2 1 MiB / PlantState size, one-way p50, polling:      {} (target ≤ 2×)",
            show(self.ratios.iox_1mib_over_plant_state)
        );
        let _ = writeln!(out, "run time {:.1} s", self.elapsed_s);
        out
    }

    /// The report as pretty JSON.
    pub fn to_json(&self) -> anyhow::Result<String> {
        to_json(self)
    }

    /// The chart: one-way latency against payload size, log-log, per transport p50 (solid)
    /// and p99 (dashed).
    pub fn chart(&self) -> xcav_plot::Chart {
        let mut series = Vec::new();
        let mut transports: Vec<Transport> = self.rows.iter().map(|r| r.transport).collect();
        transports.dedup();
        for t in transports {
            let rows: Vec<&Row> = self.rows.iter().filter(|r| r.transport == t).collect();
            for (label, style, q) in [
                (
                    "p50",
                    Style::Line,
                    (|l: &LatencySummary| l.p50_ns) as fn(&LatencySummary) -> u64,
                ),
                ("p99", Style::Dashed, |l: &LatencySummary| l.p99_ns),
            ] {
                series.push(xcav_plot::Series {
                    name: format!("{} {label}", t.name()),
                    points: rows
                        .iter()
                        .map(|r| (r.bytes as f64, us(q(&r.summary.one_way))))
                        .collect(),
                    style,
                });
            }
        }
        xcav_plot::Chart {
            title: format!(
                "one-way IPC latency, two processes, {} CPUs (p50 solid, p99 dashed)",
                self.machine.cpus
            ),
            x_label: "payload [bytes]".into(),
            y_label: "one-way latency [µs]".into(),
            x_log: true,
            y_log: true,
            series,
        }
    }

    /// Renders [`Report::chart`] as a PNG.
    pub fn write_png(&self, path: &Path) -> anyhow::Result<()> {
        xcav_plot::render_png(&self.chart(), path, 1400, 900)
            .with_context(|| format!("plotting to {}", path.display()))
    }
}

/// `value` as pretty JSON (the benchmarks' reports).
pub(crate) fn to_json<T: Serialize>(value: &T) -> anyhow::Result<String> {
    serde_json::to_string_pretty(value).context("encoding the report as JSON")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::Stamps;
    use crate::measure::Echo;

    fn rec(one_way_ns: u64, n: usize) -> Recorded {
        let mut r = Recorded::default();
        for i in 0..n as u64 {
            let e = Echo {
                stamps: Stamps {
                    seq: i,
                    t_send_ns: 1_000,
                    t_recv_b_ns: 1_000 + one_way_ns + i,
                },
                t_back_ns: 1_000 + 2 * one_way_ns + 2 * i,
            };
            r.record("t", &e).expect("consistent stamps");
        }
        r
    }

    fn report() -> Report {
        let rows = vec![
            Row::new(Transport::IoxPoll, Payload::PlantState, 10, &rec(1_000, 10)),
            Row::new(Transport::IoxPoll, Payload::Mib1, 10, &rec(1_500, 10)),
            Row::new(
                Transport::StackPoll,
                Payload::PlantState,
                10,
                &rec(1_200, 10),
            ),
            Row::new(Transport::Pipe, Payload::Weights, 10, &rec(9_000, 10)),
        ];
        Report::new(&IpcArgs::default(), rows, Duration::from_secs(3))
    }

    #[test]
    fn ratios_come_from_the_one_way_medians() {
        let r = report();
        let s = r.ratios.stack_over_raw_plant_state.expect("both measured");
        let b = r.ratios.iox_1mib_over_plant_state.expect("both measured");
        assert!((s - 1.2).abs() < 0.01, "{s}");
        assert!((b - 1.5).abs() < 0.01, "{b}");
        let none = Report::new(&IpcArgs::default(), Vec::new(), Duration::ZERO);
        assert!(none.ratios.stack_over_raw_plant_state.is_none());
        assert!(none.table().contains("n/a"));
    }

    #[test]
    fn the_table_has_one_aligned_line_per_row() {
        let t = report().table();
        let rows: Vec<&str> = t
            .lines()
            .filter(|l| {
                l.starts_with("iox-poll") || l.starts_with("stack-poll") || l.starts_with("pipe")
            })
            .collect();
        assert_eq!(rows.len(), 4, "{t}");
        let widths: Vec<usize> = rows.iter().map(|l| l.chars().count()).collect();
        assert!(widths.windows(2).all(|w| w[0] == w[1]), "{t}");
        assert!(rows[0].contains("1.00"), "µs with 2 decimals: {t}");
        assert!(t.contains("1.20×") && t.contains("1.50×"), "{t}");
    }

    #[test]
    fn json_carries_every_number_and_the_machine() {
        let v = serde_json::to_value(report()).expect("serialises");
        let rows = v["rows"].as_array().expect("rows");
        assert_eq!(rows.len(), 4);
        assert_eq!(rows[0]["transport"], "iox-poll");
        assert_eq!(rows[0]["payload"], "plant-state");
        assert_eq!(rows[0]["samples"], 10);
        assert_eq!(rows[0]["one_way"]["n"], 10);
        for k in ["p50_ns", "p90_ns", "p99_ns", "p999_ns", "max_ns"] {
            assert!(
                rows[3]["round_trip"][k].as_u64().is_some_and(|x| x > 0),
                "{k}"
            );
        }
        assert!(v["machine"]["cpus"].as_u64().is_some_and(|c| c >= 1));
        assert_eq!(v["machine"]["kernel"]["sysname"], "Linux");
        assert!(v["ratios"]["stack_over_raw_plant_state"].as_f64().is_some());
    }

    #[test]
    fn the_chart_has_a_solid_median_and_a_dashed_p99_per_transport() {
        let c = report().chart();
        assert!(c.x_log && c.y_log);
        let names: Vec<(&str, Style)> = c
            .series
            .iter()
            .map(|s| (s.name.as_str(), s.style))
            .collect();
        assert_eq!(
            names,
            [
                ("iox-poll p50", Style::Line),
                ("iox-poll p99", Style::Dashed),
                ("stack-poll p50", Style::Line),
                ("stack-poll p99", Style::Dashed),
                ("pipe p50", Style::Line),
                ("pipe p99", Style::Dashed)
            ]
        );
        assert_eq!(c.series[0].points.len(), 2);
        assert_eq!(c.series[0].points[0].0, Payload::PlantState.bytes() as f64);
        assert!((c.series[0].points[0].1 - 1.0).abs() < 0.01);
    }
}
