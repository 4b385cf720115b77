//! Plant properties with numbers (run with --nocapture to see them).
#![allow(clippy::needless_range_loop)]
use excavator::*;

fn nominal(mode: Mode) -> Plant {
    Plant::with_seeds(&SimulatedMachine::default_machine(), mode, 0, 0, false).unwrap()
}

/// Steady speed of cylinder `i` at command `u`, starting 2 cm from the stroke end it moves away
/// from (others at rest at mid-stroke).
fn steady(mode: Mode, i: usize, u: f64) -> f64 {
    let mut p = nominal(mode);
    let mut s = p.truth().s;
    let (lo, hi) = p.kinematics().stroke(i);
    s[i] = if u > 0.0 { lo + 0.02 } else { hi - 0.02 };
    p.set_initial_lengths(s);
    let mut c = [0.0; 3];
    c[i] = u;
    p.apply(c);
    p.advance(1.2);
    p.truth().v[i]
}

#[test]
fn dead_band_holds_still() {
    for mode in [Mode::Normal, Mode::Power] {
        let d = SimulatedMachine::default_machine().mode(mode).deadband * 100.0;
        for u in [d, -d, 0.5 * d] {
            let mut p = nominal(mode);
            let s0 = p.truth().s;
            p.apply([u, u, u]);
            p.advance(3.0);
            assert_eq!(p.truth().s, s0, "{mode} u = {u}");
            assert_eq!(p.truth().v, [0.0; 3]);
        }
    }
}

#[test]
fn steady_speed_is_monotone_beyond_dead_band() {
    for mode in [Mode::Normal, Mode::Power] {
        for i in 0..3 {
            for sign in [1.0, -1.0] {
                let mut prev: f64 = 0.0;
                let mut first_motion = None;
                let mut line = String::new();
                for k in 0..=16 {
                    let u = sign * (20.0 + 5.0 * k as f64);
                    let v = steady(mode, i, u) * sign;
                    line += &format!(" {:.0}:{:.3}", u, v);
                    assert!(
                        v >= prev - 1e-12,
                        "{mode} {} u={u}: {v} < {prev}",
                        CYLINDERS[i]
                    );
                    if v > 1e-4 && first_motion.is_none() {
                        first_motion = Some(u);
                    }
                    if first_motion.is_some() && k > 0 {
                        assert!(
                            v > prev,
                            "{mode} {} u={u}: not strictly rising",
                            CYLINDERS[i]
                        );
                    }
                    prev = v;
                }
                println!("{mode} {:6}{line}", CYLINDERS[i]);
                assert!(prev > 0.08, "full-deflection speed {prev}");
            }
        }
    }
}

/// Steady speed from mid-stroke, where no extension is gravity-driven (all meter-in limited).
fn steady_mid(i: usize, u: f64) -> f64 {
    let mut p = nominal(Mode::Normal);
    let mut c = [0.0; 3];
    c[i] = u;
    p.apply(c);
    p.advance(1.2);
    p.truth().v[i]
}

#[test]
fn flow_sharing_slows_all_at_a_fixed_ratio() {
    let alone: Vec<f64> = (0..3).map(|i| steady_mid(i, 100.0)).collect();
    let mut p = nominal(Mode::Normal);
    p.apply([100.0, 100.0, 100.0]);
    p.advance(1.2);
    let t = p.truth();
    let ratios: Vec<f64> = (0..3).map(|i| t.v[i] / alone[i]).collect();
    println!(
        "alone {alone:.4?} m/s, together {:.4?} m/s, ratios {ratios:.4?}, share {:.4}, dp_sys {:.2} bar, pump {:.1} l/min",
        t.v,
        t.share,
        t.dp_sys,
        t.pump_flow * 60000.0
    );
    assert!(t.saturated);
    assert!(t.dp_sys < 20.0, "{}", t.dp_sys);
    assert!((t.dp_sys - 25.0 * t.share * t.share).abs() < 1e-9);
    for r in &ratios {
        assert!((r - t.share).abs() < 0.02, "ratio {r} vs share {}", t.share);
    }
    // The pump delivers its displacement limit (154 l/min in normal mode).
    assert!((t.pump_flow * 60000.0 - 153.9).abs() < 2.0);
}

#[test]
fn power_mode_is_faster() {
    for i in 0..3 {
        for u in [40.0, 60.0, 80.0, 100.0, -60.0, -100.0] {
            let (n, p) = (steady(Mode::Normal, i, u), steady(Mode::Power, i, u));
            println!(
                "{} u={u}: normal {n:.4} power {p:.4} ratio {:.2}",
                CYLINDERS[i],
                p / n
            );
            assert!(
                p.abs() > 1.1 * n.abs(),
                "{} u={u}: {p} vs {n}",
                CYLINDERS[i]
            );
        }
    }
}

#[test]
fn boom_down_under_gravity_is_faster_than_up() {
    for u in [60.0, 80.0, 100.0] {
        let up = steady(Mode::Normal, 0, u);
        let down = -steady(Mode::Normal, 0, -u);
        println!("boom u=±{u}: up {up:.4} down {down:.4} m/s");
        assert!(down > 1.2 * up);
    }
    // Down speed grows with load: a payload makes it faster (meter-out ∝ √load).
    let cfg = SimulatedMachine::default_machine();
    let mut heavy = cfg.clone();
    heavy.params.randomisation.payload_kg = [800.0, 800.0];
    let mut a = Plant::with_seeds(&cfg, Mode::Normal, 0, 0, false).unwrap();
    let mut b = Plant::with_seeds(&heavy, Mode::Normal, 0, 0, false).unwrap();
    for p in [&mut a, &mut b] {
        p.apply([-100.0, 0.0, 0.0]);
        p.advance(1.2);
    }
    println!(
        "boom down: empty {:.4}, 800 kg payload {:.4} m/s",
        a.truth().v[0],
        b.truth().v[0]
    );
    assert!(b.truth().v[0] < a.truth().v[0] - 0.005);
}

#[test]
fn end_stops_hold() {
    let mut p = nominal(Mode::Normal);
    let k = p.kinematics().clone();
    p.apply([100.0, -100.0, 100.0]);
    p.advance(20.0);
    let t = p.truth();
    assert_eq!(t.s[0], k.stroke(0).1);
    assert_eq!(t.s[1], k.stroke(1).0);
    assert_eq!(t.s[2], k.stroke(2).1);
    assert_eq!(t.v, [0.0; 3]);
    // Dead-headed: the LS line sits at relief minus margin, the inlet chambers see it.
    println!(
        "at stops: p_ls {:.1} bar, p_pump {:.1} bar, p_a boom {:.1} bar",
        t.p_ls, t.p_pump, t.p_a[0]
    );
    assert!(t.p_ls > 250.0);
    p.advance(5.0);
    assert_eq!(p.truth().s, t.s);
}

#[test]
fn same_seed_same_run_other_seed_other_noise() {
    let cfg = SimulatedMachine::default_machine();
    let run = |seed: u64| {
        let mut p = Plant::new(&cfg, Mode::Normal, seed).unwrap();
        let mut e = Excitation::new(
            &ExcitationConfig::Aprbs {
                hold_min: 0.2,
                hold_max: 1.0,
                amplitude: 80.0,
                cylinders: vec![0, 1, 2],
                zero_probability: 0.0,
            },
            seed,
            0.01,
        )
        .unwrap();
        let mut g = WorkspaceGuard::new(p.kinematics(), 0.1);
        let mut out = Vec::new();
        for k in 0..1000 {
            let m = p.measure();
            p.apply(g.filter(m.s, e.sample(k as f64 * 0.01)));
            p.advance(0.01);
            out.push((m, p.truth()));
        }
        (out, p.params().clone())
    };
    let (a, pa) = run(5);
    let (b, pb) = run(5);
    let (c, pc) = run(6);
    assert_eq!(a, b);
    assert_eq!(pa, pb);
    assert_ne!(pa, pc);
    assert_ne!(a[10].0.s, c[10].0.s);
    // Same machine, other noise: only the sensor stream differs.
    let mut x = Plant::with_seeds(&cfg, Mode::Normal, 1, 10, true).unwrap();
    let mut y = Plant::with_seeds(&cfg, Mode::Normal, 1, 11, true).unwrap();
    assert_eq!(x.params(), y.params());
    assert_ne!(x.measure().s, y.measure().s);
}

#[test]
fn measurement_noise_matches_config() {
    let mut p = nominal(Mode::Normal);
    let s = p.truth().s;
    let n = 20_000;
    let mut ss = 0.0;
    let mut dp = 0.0;
    for _ in 0..n {
        let m = p.measure();
        ss += (m.s[0] - s[0]).powi(2);
        dp += m.dp_sys;
    }
    let rms = (ss / n as f64).sqrt();
    println!(
        "position noise rms {:.3} mm, mean dp_sys {:.2} bar",
        rms * 1e3,
        dp / n as f64
    );
    assert!((rms - 5e-4).abs() < 5e-5);
    assert!((dp / n as f64 - 25.0).abs() < 0.1);
}

#[test]
fn bad_config_is_refused_by_plant() {
    let mut cfg = SimulatedMachine::default_machine();
    cfg.params.cylinders.boom.area_a = -1.0;
    let e = Plant::new(&cfg, Mode::Normal, 0).unwrap_err();
    assert!(e.to_string().contains("cylinders.boom.area_a"), "{e}");
}
