//! A synthetic recording with known stamps, and the exact rows it must give.

use super::*;
use shm_types::{Header, Name32};

const N: u64 = 100;
const P: u64 = 10_000_000;
const T0: u64 = 1_000_000_000;
const NONE: u64 = u64::MAX;

// The stamps of the synthetic run, as offsets per tick k and cylinder c [ns].
fn deadline(k: u64) -> u64 {
    T0 + k * P
}
/// Period error; tick 60 starts 6 ms late (more than half the 10 ms period).
fn pe(k: u64) -> u64 {
    if k == 60 {
        6_000_000
    } else {
        20_000 + 100 * k
    }
}
fn origin(k: u64) -> u64 {
    deadline(k) + pe(k)
}
fn d1(k: u64) -> u64 {
    3_000 + 10 * k
}
fn state_pub(k: u64) -> u64 {
    origin(k) + d1(k)
}
/// The arm controller never answered tick 40; the recording ends before the bucket command of
/// the last tick (not a miss).
fn has_cmd(c: u64, k: u64) -> bool {
    !((c == 1 && k == 40) || (c == 2 && k == N - 1))
}
fn d2(c: u64, k: u64) -> u64 {
    50_000 + 1_000 * c + 100 * k
}
fn recv(c: u64, k: u64) -> u64 {
    state_pub(k) + d2(c, k)
}
fn d3(c: u64, k: u64) -> u64 {
    20_000 + 500 * c + 50 * k
}
fn cmd_pub(c: u64, k: u64) -> u64 {
    recv(c, k) + d3(c, k)
}
fn d5(c: u64, k: u64) -> u64 {
    10_000 + 200 * c + 20 * k
}
/// The boom commands of ticks 30 and 31 reached the plant too late: it applied the previous one.
fn late(c: u64, k: u64) -> bool {
    c == 0 && (k == 30 || k == 31)
}
fn applied(c: u64, k: u64) -> u64 {
    if !has_cmd(c, k) {
        NONE
    } else if late(c, k) {
        k - 1
    } else {
        k
    }
}
/// Tick 0 has no setpoint; boom 10 and 11 used the previous one; bucket 20 none.
fn setpoint_tick(c: u64, k: u64) -> u64 {
    match (c, k) {
        (_, 0) => NONE,
        (0, 10 | 11) => k - 1,
        (2, 20) => NONE,
        _ => k,
    }
}
fn d7(k: u64) -> u64 {
    30_000 + 40 * k
}
/// Setpoint for tick k + 1, published on state k.
fn sp_pub(k: u64) -> u64 {
    origin(k) + d7(k)
}
/// Weights (version, tick): version 3 is superseded by 4 in the same tick and never used.
const VERSIONS: [(u64, u64); 4] = [(1, 25), (2, 50), (3, 70), (4, 70)];
fn w_pub(c: u64, v: u64, tick: u64) -> u64 {
    state_pub(tick) + 300_000 + 1_000 * v + 100 * c
}
fn weights_version(k: u64) -> u64 {
    match k {
        0..=26 => 0,
        27..=50 => 1,
        51..=71 => 2,
        _ => 4,
    }
}

fn header(tick: u64, t_origin_ns: u64, t_recv_ns: u64, t_pub_ns: u64) -> Header {
    Header {
        seq: tick,
        tick,
        t_origin_ns,
        t_recv_ns,
        t_pub_ns,
    }
}

/// A done report whose work ended at `t_done_ns`, published 50 µs later (as realtime
/// participants publish it at their next wake-up).
fn ack(p: &str, tick: u64, t_recv_ns: u64, t_done_ns: u64) -> TickDone {
    TickDone {
        header: header(tick, 0, t_recv_ns, t_done_ns + 50_000),
        participant: Name32::new(p),
        t_done_ns,
    }
}

fn synthetic() -> Recording {
    let mut rec = Recording::default();
    for k in 0..N {
        let mut s = PlantState {
            header: header(k, origin(k), 0, state_pub(k)),
            time_s: k as f64 * 0.01,
            t_deadline_ns: deadline(k),
            cmd_tick_applied: [NONE; N_CYLINDERS],
            ..PlantState::default()
        };
        if let Some(prev) = k.checked_sub(1) {
            for c in 0..3u64 {
                let a = applied(c, prev);
                s.cmd_tick_applied[c as usize] = a;
                if a != NONE {
                    s.cmd_recv_ns[c as usize] = cmd_pub(c, a) + d5(c, a);
                }
            }
            s.t_actuated_ns = if (0..3).all(|c| applied(c, prev) == prev) {
                (0..3)
                    .map(|c| cmd_pub(c, prev) + d5(c, prev))
                    .max()
                    .unwrap()
                    + 5_000
            } else {
                deadline(k) - 100_000
            };
        }
        rec.states.push(s);
        rec.setpoints.push(Setpoint {
            header: header(k + 1, origin(k), state_pub(k), sp_pub(k)),
            ..Setpoint::default()
        });
        for c in 0..3u64 {
            if has_cmd(c, k) {
                rec.commands[c as usize].push(Command {
                    header: header(k, origin(k), recv(c, k), cmd_pub(c, k)),
                    cylinder: c as u32,
                    weights_version: weights_version(k),
                    setpoint_tick: setpoint_tick(c, k),
                    ..Command::default()
                });
            }
        }
        let pr = state_pub(k) + 15_000 + 10 * k;
        rec.acks.push(ack("planner", k, pr, pr + 25_000 + 20 * k));
        // The learner's ack of tick 5 lacks its receive stamp: skipped in both learner rows.
        let lr = if k == 5 {
            0
        } else {
            state_pub(k) + 40_000 + 30 * k
        };
        rec.acks
            .push(ack("learner", k, lr, state_pub(k) + 1_540_000 + 1_000 * k));
    }
    // An ack for a tick that was never recorded: only its tick work counts.
    rec.acks.push(ack("planner", 1000, 5 * T0, 5 * T0 + 77_000));
    for c in 0..3u64 {
        for (v, tick) in VERSIONS {
            rec.weights[c as usize].push(Weights {
                header: header(tick, origin(tick), state_pub(tick), w_pub(c, v, tick)),
                version: v,
                cylinder: c as u32,
                ..Weights::default()
            });
        }
    }
    rec
}

/// Asserts n, misses and every quantile (nearest rank, as the histogram defines it, to its
/// 0.1 % resolution) of the row `hop`.
fn check(rep: &LatencyReport, hop: &str, misses: u64, mut values: Vec<u64>) {
    let (row, h) = rep.get(hop).unwrap_or_else(|| panic!("no row `{hop}`"));
    let s = row.summary;
    assert_eq!(s.n, values.len() as u64, "{hop}: n");
    assert_eq!(s.misses, misses, "{hop}: misses");
    assert_eq!(h.len(), s.n, "{hop}: histogram");
    values.sort_unstable();
    let n = values.len();
    let rank = |q: f64| values[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
    for (name, got, want) in [
        ("p50", s.p50_ns, rank(0.5)),
        ("p90", s.p90_ns, rank(0.9)),
        ("p99", s.p99_ns, rank(0.99)),
        ("p99.9", s.p999_ns, rank(0.999)),
        ("max", s.max_ns, values[n - 1]),
    ] {
        assert!(
            got.abs_diff(want) <= want / 1000 + 1,
            "{hop} {name}: {got} vs exact {want}"
        );
    }
}

fn ticks() -> impl Iterator<Item = u64> {
    0..N
}

#[test]
fn every_hop_of_a_synthetic_recording() {
    let rep = LatencyReport::of(&synthetic());
    let cyl = |c: u64| cylinder_name(c as usize);

    check(
        &rep,
        "plant: sampled → published",
        0,
        ticks().map(d1).collect(),
    );
    for c in 0..3u64 {
        let cmds = || ticks().filter(move |&k| has_cmd(c, k));
        let name = cyl(c);
        check(
            &rep,
            &format!("state → ctrl-{name} received"),
            0,
            cmds().map(|k| d2(c, k)).collect(),
        );
        check(
            &rep,
            &format!("ctrl-{name}: received → command published"),
            0,
            cmds().map(|k| d3(c, k)).collect(),
        );
        check(
            &rep,
            &format!("sensor → command {name}"),
            u64::from(c == 1),
            cmds().map(|k| d1(k) + d2(c, k) + d3(c, k)).collect(),
        );
        let on_time = || (0..N - 1).filter(move |&k| applied(c, k) == k);
        check(
            &rep,
            &format!("command {name} → plant received"),
            [2, 1, 0][c as usize],
            on_time().map(|k| d5(c, k)).collect(),
        );
        let fresh = || cmds().filter(move |&k| setpoint_tick(c, k) == k);
        check(
            &rep,
            &format!("setpoint age at use {name}"),
            [3, 1, 2][c as usize],
            fresh()
                .map(|k| P + pe(k) + d1(k) + d2(c, k) - pe(k - 1) - d7(k - 1))
                .collect(),
        );
        // Versions 1, 2 and 4 are first used at ticks 27, 51 and 72; 3 never.
        let used = [(1, 25, 27), (2, 50, 51), (4, 70, 72)];
        check(
            &rep,
            &format!("weights {name}: published → applied"),
            1,
            used.iter()
                .map(|&(v, t, k)| recv(c, k) - w_pub(c, v, t))
                .collect(),
        );
        check(
            &rep,
            &format!("weights {name}: published → applied [ticks]"),
            1,
            vec![2, 1, 2],
        );
        let (row, _) = rep
            .get(&format!("weights {name}: published → applied [ticks]"))
            .unwrap();
        assert_eq!(row.unit, Unit::Ticks);
    }
    let all_applied = || (0..N - 1).filter(|&k| (0..3).all(|c| applied(c, k) == k));
    check(
        &rep,
        "sensor → actuator",
        3,
        all_applied()
            .map(|k| {
                (0..3)
                    .map(|c| d1(k) + d2(c, k) + d3(c, k) + d5(c, k))
                    .max()
                    .unwrap()
                    + 5_000
            })
            .collect(),
    );
    check(
        &rep,
        "planner: sensor → setpoint",
        0,
        ticks().map(d7).collect(),
    );
    check(
        &rep,
        "state → planner received",
        0,
        ticks().map(|k| 15_000 + 10 * k).collect(),
    );
    let mut work: Vec<u64> = ticks().map(|k| 25_000 + 20 * k).collect();
    work.push(77_000);
    check(&rep, "planner: tick work", 0, work);
    let learner = || ticks().filter(|&k| k != 5);
    check(
        &rep,
        "state → learner received",
        0,
        learner().map(|k| 40_000 + 30 * k).collect(),
    );
    check(
        &rep,
        "learner: tick work",
        0,
        learner().map(|k| 1_500_000 + 970 * k).collect(),
    );
    check(&rep, "plant period error", 1, ticks().map(pe).collect());

    // 1 + 4 × 3 per-cylinder µs hops + actuator + planner + 2 × 3 weights + 2 × 2 participants
    // + period.
    assert_eq!(rep.rows.len(), 1 + 12 + 1 + 1 + 3 + 6 + 4 + 1);
    assert_eq!(rep.histograms.len(), rep.rows.len());
    assert!(rep.rows.iter().all(|r| !r.miss_meaning.is_empty()));
}

#[test]
fn json_and_table_contain_every_row() {
    let rep = LatencyReport::of(&synthetic());
    let j = rep.to_json();
    let rows = j["rows"].as_array().unwrap();
    assert_eq!(rows.len(), rep.rows.len());
    for (r, jr) in rep.rows.iter().zip(rows) {
        assert_eq!(jr["hop"], r.hop.as_str());
        assert_eq!(jr["n"], r.summary.n);
        assert_eq!(jr["misses"], r.summary.misses);
        match r.unit {
            Unit::Micros => {
                assert_eq!(jr["unit"], "us");
                for (key, ns) in [("p50_us", r.summary.p50_ns), ("max_us", r.summary.max_ns)] {
                    let us = jr[key].as_f64().unwrap();
                    assert!((us - ns as f64 / 1000.0).abs() < 1e-9, "{} {key}", r.hop);
                }
                assert!(jr["p999_us"].is_f64());
            }
            Unit::Ticks => {
                assert_eq!(jr["unit"], "ticks");
                assert_eq!(jr["p50_ticks"], r.summary.p50_ns);
                assert_eq!(jr["max_ticks"], r.summary.max_ns);
            }
        }
    }
    let table = rep.to_string();
    let lines: Vec<&str> = table.lines().collect();
    // Header, one line per row, unit note.
    assert_eq!(lines.len(), rep.rows.len() + 2);
    assert!(lines[0].starts_with("hop") && lines[0].ends_with("misses"));
    for (r, line) in rep.rows.iter().zip(&lines[1..]) {
        assert!(line.starts_with(&r.hop), "{line}");
        assert!(line.ends_with(&format!(" {}", r.summary.misses)), "{line}");
    }
    // Aligned: every data line as wide as the header.
    let width = lines[0].chars().count();
    assert!(lines[1..=rep.rows.len()]
        .iter()
        .all(|l| l.chars().count() == width));
    // µs with one decimal: plant p50 is 3.49 µs → "3.5".
    let plant = rep.get("plant: sampled → published").unwrap().0;
    let p50 = format!("{:.1}", plant.summary.p50_ns as f64 / 1000.0);
    assert!(lines[1].contains(&format!(" {p50} ")), "{}", lines[1]);
}

#[test]
fn cdf_png_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latency.png");
    LatencyReport::of(&synthetic())
        .write_cdf_png(&path)
        .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes[..8], [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]);
}

#[test]
fn empty_recording_gives_empty_rows() {
    let rep = LatencyReport::of(&Recording::default());
    assert!(rep
        .rows
        .iter()
        .all(|r| r.summary == LatencySummary::default()));
    assert!(rep.to_json()["rows"][0]["p50_us"].is_null());
    assert!(rep.to_string().contains(" - "));
    let dir = tempfile::tempdir().unwrap();
    let e = rep.write_cdf_png(&dir.path().join("none.png")).unwrap_err();
    assert!(e.to_string().contains("none.png"), "{e}");
}

#[test]
fn odd_values_never_panic() {
    let mut rec = synthetic();
    let odd = [0, 1, u64::MAX, u64::MAX - 1, T0];
    for (i, s) in rec.states.iter_mut().enumerate() {
        let v = odd[i % odd.len()];
        s.header = header(v, odd[(i + 1) % 5], v, odd[(i + 2) % 5]);
        s.t_deadline_ns = odd[(i + 3) % 5];
        s.t_actuated_ns = v;
        s.cmd_tick_applied = [v, v.wrapping_sub(1), 0];
        s.cmd_recv_ns = [v; N_CYLINDERS];
        s.time_s = [f64::NAN, f64::INFINITY, -1.0, 1e300, 0.0][i % 5];
    }
    for (i, cmd) in rec.commands.iter_mut().flatten().enumerate() {
        let v = odd[i % odd.len()];
        cmd.header = header(v, v, odd[(i + 1) % 5], odd[(i + 2) % 5]);
        cmd.setpoint_tick = odd[(i + 3) % 5];
        cmd.weights_version = v;
    }
    for (i, w) in rec.weights.iter_mut().flatten().enumerate() {
        w.header = header(odd[i % 5], 0, 0, odd[(i + 1) % 5]);
        w.version = odd[(i + 2) % 5];
    }
    for sp in &mut rec.setpoints {
        sp.header.tick = 0;
    }
    let rep = LatencyReport::of(&rec);
    assert!(!rep.rows.is_empty());
    let _ = (rep.to_json(), rep.to_string());
}
