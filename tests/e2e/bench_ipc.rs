//! `xcav bench ipc` end to end: every transport × payload cell is measured with the requested
//! number of samples, the JSON and the PNG are written, and nothing is left behind. Timing
//! values are never asserted (they depend on the machine and its load).

use crate::common;

use std::time::Duration;

use crate::common::{text, Launcher, TempDir};

const SAMPLES: u64 = 200;

/// The matrix: the stack's ports carry only stack messages.
fn expected_cells() -> Vec<(&'static str, &'static str)> {
    let all = ["plant-state", "weights", "64k", "1m"];
    let mut cells = Vec::new();
    for t in ["iox-poll", "iox-event", "iox-deadline"] {
        cells.extend(all.iter().map(|p| (t, *p)));
    }
    for t in ["stack-poll", "stack-deadline"] {
        cells.extend(all[..2].iter().map(|p| (t, *p)));
    }
    for t in ["uds", "tcp", "pipe"] {
        cells.extend(all.iter().map(|p| (t, *p)));
    }
    // Bridged: `cargo test --workspace` builds xcav-bridge beside xcav.
    cells.extend(all[..2].iter().map(|p| ("zenoh", *p)));
    cells
}

fn quantile(summary: &serde_json::Value, key: &str, cell: &str) -> f64 {
    let v = summary[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{cell}: {key} missing in {summary}"));
    assert!(v.is_finite() && v > 0.0, "{cell}: {key} = {v}");
    v
}

/// Entries in /dev/shm and /tmp/iceoryx2 carrying `prefix`.
fn files_with_prefix(prefix: &str) -> Vec<String> {
    let mut found = Vec::new();
    let mut dirs = vec![std::path::PathBuf::from("/dev/shm"), "/tmp/iceoryx2".into()];
    while let Some(d) = dirs.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(prefix) {
                found.push(e.path().display().to_string());
            } else if e.file_type().is_ok_and(|t| t.is_dir()) {
                dirs.push(e.path());
            }
        }
    }
    found
}

/// Live processes whose command line names `needle`.
fn processes_naming(needle: &str) -> Vec<u32> {
    common::live_processes(|dir| {
        let cmdline = std::fs::read(dir.join("cmdline")).unwrap_or_default();
        String::from_utf8_lossy(&cmdline).contains(needle)
    })
}

#[test]
fn bench_ipc_measures_every_cell_and_cleans_up() {
    let dir = TempDir::new("bench-ipc");
    let png = dir.path("bench.png");
    let samples = SAMPLES.to_string();
    // The bridged cells run their bridges at SCHED_FIFO 95, as the shipped plant bridges do:
    // not beside another test's realtime stack.
    let _turn = common::realtime_turn();
    let launcher = Launcher::start(&[
        "bench",
        "ipc",
        "--samples",
        &samples,
        "--json",
        "--png",
        &png.display().to_string(),
    ]);
    let pid = launcher.pid();
    let out = launcher.finish(Duration::from_secs(120));
    let all = text(&out);
    assert!(out.status.success(), "xcav bench ipc failed:\n{all}");

    let report: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("JSON on stdout (`--json`)");
    let rows = report["rows"].as_array().expect("rows");
    let cells = expected_cells();
    assert_eq!(rows.len(), cells.len(), "one row per cell:\n{all}");
    for (t, p) in cells {
        let cell = format!("{t} × {p}");
        let row = rows
            .iter()
            .find(|r| r["transport"] == t && r["payload"] == p)
            .unwrap_or_else(|| panic!("{cell}: no row in {report}"));
        assert_eq!(row["samples"].as_u64(), Some(SAMPLES), "{cell}");
        assert!(row["bytes"].as_u64().is_some_and(|b| b > 0), "{cell}");
        for side in ["one_way", "round_trip"] {
            let s = &row[side];
            assert_eq!(s["n"].as_u64(), Some(SAMPLES), "{cell} {side}: n");
            let p50 = quantile(s, "p50_ns", &cell);
            let p99 = quantile(s, "p99_ns", &cell);
            let p999 = quantile(s, "p999_ns", &cell);
            let max = quantile(s, "max_ns", &cell);
            assert!(
                p50 <= p99 && p99 <= p999 && p999 <= max,
                "{cell} {side}: quantiles out of order: {s}"
            );
        }
    }
    assert!(report["machine"]["cpus"].as_u64().is_some_and(|c| c >= 1));
    assert!(report["machine"]["kernel"]["release"]
        .as_str()
        .is_some_and(|r| !r.is_empty()));
    for ratio in ["stack_over_raw_plant_state", "iox_1mib_over_plant_state"] {
        assert!(
            report["ratios"][ratio].as_f64().is_some_and(|r| r > 0.0),
            "ratio {ratio}: {report}"
        );
    }

    let png_bytes = std::fs::read(&png).expect("PNG written");
    assert!(png_bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");

    // Nothing of the run's own domain survives it: no peer, no shared-memory file.
    let domain = format!("bench{pid}");
    assert!(
        processes_naming(&format!("--domain={domain}")).is_empty(),
        "a peer of {domain} outlived the benchmark"
    );
    // The bridged cells' other three domains too.
    for d in ["", "y", "z", "w"] {
        let left = files_with_prefix(&format!("xcav_{domain}{d}_"));
        assert!(left.is_empty(), "left behind: {left:?}");
    }
    assert!(
        processes_naming(&format!("bench-{}", pid)).is_empty(),
        "a bridge of the benchmark outlived it"
    );
}
