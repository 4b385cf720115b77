//! The optional plant dynamics of `[capacitance]` / `[friction]` machine files (xcav14): known
//! answers for the pressure build-up, the oil-spring mode and the friction break-away, the
//! static map against the simulation, the per-direction dead band (run with --nocapture to see
//! the numbers).
#![allow(clippy::needless_range_loop)]
use excavator::hydraulics::BAR;
use excavator::*;
use std::f64::consts::PI;

fn xcav14() -> SimulatedMachine {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/machines");
    SimulatedMachine::load(&dir.join("xcav14.toml"), &dir.join("xcav14.sim.toml")).unwrap()
}

fn nominal(cfg: &SimulatedMachine, mode: Mode) -> Plant {
    Plant::with_seeds(cfg, mode, 0, 0, false).unwrap()
}

fn dynamics(p: &Plant) -> [excavator::dynamics::CylinderDynamics; 3] {
    match &p.params().cylinder {
        CylinderModel::Compressible(c) => *c,
        CylinderModel::Lag { .. } => panic!("xcav14 must have compressible cylinders"),
    }
}

/// Net hydraulic force beyond the load the cylinder holds [N].
fn net_force(p: &Plant, i: usize) -> f64 {
    let t = p.truth();
    let c = dynamics(p)[i];
    (t.p_a[i] * c.area_a - t.p_b[i] * c.area_b) * BAR - t.gravity_force[i]
}

/// `x` minus its least-squares straight line (a cylinder whose speed drifts with the pose).
fn detrend(x: &[f64]) -> Vec<f64> {
    let n = x.len() as f64;
    let (mt, mx) = ((n - 1.0) / 2.0, x.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (k, v) in x.iter().enumerate() {
        sxy += (k as f64 - mt) * (v - mx);
        sxx += (k as f64 - mt).powi(2);
    }
    let slope = sxy / sxx;
    x.iter()
        .enumerate()
        .map(|(k, v)| v - mx - slope * (k as f64 - mt))
        .collect()
}

/// Frequency [Hz] and damping ratio of a decaying oscillation `x` sampled at `dt`, about `mean`:
/// from the times of its upward zero crossings and the logarithmic decrement of its peaks.
fn ring(x: &[f64], mean: f64, dt: f64) -> (f64, f64) {
    let y: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let mut up = Vec::new();
    for k in 1..y.len() {
        if y[k - 1] < 0.0 && y[k] >= 0.0 {
            up.push((k - 1) as f64 + y[k - 1] / (y[k - 1] - y[k]));
        }
    }
    assert!(up.len() >= 4, "only {} cycles", up.len());
    let periods = (up.len() - 1) as f64;
    let fd = periods / ((up[up.len() - 1] - up[0]) * dt);
    // Largest |y| within each cycle.
    let peaks: Vec<f64> = up
        .windows(2)
        .map(|w| {
            y[w[0] as usize..w[1] as usize]
                .iter()
                .fold(0.0f64, |m, v| m.max(v.abs()))
        })
        .collect();
    let delta = (peaks[0] / peaks[peaks.len() - 1]).ln() / (peaks.len() - 1) as f64;
    let zeta = delta / (4.0 * PI * PI + delta * delta).sqrt();
    // Damped → natural frequency.
    (fd / (1.0 - zeta * zeta).sqrt(), zeta)
}

/// Closed valves, a payload step: each cylinder rings on its two oil springs about the new
/// equilibrium at ω = √(k/m), k = β(A_A²/V_A + A_B²/V_B), ζ = b / (2√(k·m)).
#[test]
fn oil_spring_mode_has_the_analytic_frequency_and_damping() {
    let mut cfg = xcav14();
    // Viscous friction only: dry friction would stop the ringing within a cycle or two.
    if let Some(f) = cfg.params.friction.as_mut() {
        f.coulomb_kn = [0.0; 3];
        f.stiction_kn = [0.0; 3];
    }
    for mode in [Mode::Normal, Mode::Power] {
        let mut p = nominal(&cfg, mode);
        p.set_load(ExternalLoad {
            resist_n: [0.0; 3],
            payload_kg: Some(500.0),
        });
        let n = 3000;
        let mut v = vec![[0.0; 3]; n];
        for k in 0..n {
            p.step();
            v[k] = p.truth().v;
        }
        let c = dynamics(&p);
        let m = p.effective_masses();
        let s = p.truth().s;
        let modes = p.cylinder_modes();
        for i in 0..3 {
            let k = c[i].stiffness(s[i]);
            let wn = (k / m[i]).sqrt();
            let zeta = c[i].friction.viscous / (2.0 * (k * m[i]).sqrt());
            // About 15 cycles: later, the other cylinders' ringing (through the gravity load they
            // share) is no longer small against this one's decayed amplitude.
            let n_i = ((15.0 / (wn / (2.0 * PI)) / 1e-3) as usize).min(n);
            let x: Vec<f64> = v[..n_i].iter().map(|v| v[i]).collect();
            let (f_sim, z_sim) = ring(&x, 0.0, 1e-3);
            let lin = modes[i].unwrap();
            println!(
                "{mode} {:6} closed: m {:.0} kg, k {:.3e} N/m; analytic {:.3} Hz ζ {:.4}; \
                 linearised {:.3} Hz ζ {:.4}; simulated {:.3} Hz ζ {:.4}",
                CYLINDERS[i],
                m[i],
                k,
                wn / (2.0 * PI),
                zeta,
                lin.frequency_hz,
                lin.damping,
                f_sim,
                z_sim
            );
            let f_an = wn / (2.0 * PI);
            assert!((f_sim - f_an).abs() < 0.01 * f_an, "{f_sim} vs {f_an}");
            assert!((z_sim - zeta).abs() < 0.03 * zeta, "{z_sim} vs {zeta}");
            let (ef, ez) = (
                (lin.frequency_hz - f_an).abs() / f_an,
                (lin.damping - zeta).abs() / zeta,
            );
            // The linearisation takes the mass at the start of the last step.
            assert!(ef < 1e-5 && ez < 1e-5, "linearised off by {ef:e} / {ez:e}");
        }
    }
}

/// Moving at a steady speed, a force step rings the cylinder with the outlet orifice in the
/// loop; the linearised mode (`Plant::cylinder_modes`) predicts it.
#[test]
fn moving_mode_matches_its_linearisation() {
    let mut cfg = xcav14();
    if let Some(f) = cfg.params.friction.as_mut() {
        f.coulomb_kn = [0.0; 3];
        f.stiction_kn = [0.0; 3];
    }
    // From mid-stroke, where these motions are meter-in (the inlet chamber carries the load).
    for (i, u) in [(0, 70.0), (1, 60.0), (2, -50.0)] {
        let mut p = nominal(&cfg, Mode::Power);
        let mut cmd = [0.0; 3];
        cmd[i] = u;
        let (lo, hi) = p.kinematics().stroke(i);
        p.apply(cmd);
        p.advance(1.2);
        let v0 = p.truth().v[i];
        // A small force step on this cylinder alone (a payload step would ring the others too,
        // and they load this one through gravity); small keeps the ringing linear.
        let mut resist = [0.0; 3];
        resist[i] = 2e3;
        p.set_load(ExternalLoad {
            resist_n: resist,
            payload_kg: None,
        });
        // The pose, and with it the effective mass, changes as the cylinder moves: the mode is
        // linearised in the middle of the window that measures it.
        let mut lin = None;
        let x: Vec<f64> = (0..1700)
            .map(|k| {
                p.step();
                if k == 950 {
                    lin = p.cylinder_modes()[i];
                }
                p.truth().v[i]
            })
            .collect();
        let lin = lin.unwrap();
        // From 0.2 s on: the outlet chamber's own (real) pole, ~40 /s, has decayed by then.
        // At most 8 cycles: later the decayed ringing is no longer large against the trend's
        // curvature.
        let end = (200 + (8.0 / lin.frequency_hz / 1e-3) as usize).min(1700);
        let (f_sim, z_sim) = ring(&detrend(&x[200..end]), 0.0, 1e-3);
        println!(
            "power {:6} moving at {v0:.4} m/s: linearised {:.3} Hz ζ {:.4}; simulated {:.3} Hz ζ {:.4}",
            CYLINDERS[i], lin.frequency_hz, lin.damping, f_sim, z_sim
        );
        assert!(p.truth().s[i] > lo && p.truth().s[i] < hi);
        // Measured: frequency within 0.4–3.6 %; the damping only within −33 … +86 % (the
        // orifice is nonlinear, the pose drifts over the window, the outlet chamber's real pole
        // is close): the linearised damping is an estimate, the closed-valve one is exact.
        assert!((f_sim - lin.frequency_hz).abs() < 0.08 * lin.frequency_hz);
        assert!(z_sim > 0.5 * lin.damping && z_sim < 2.5 * lin.damping);
    }
}

/// From rest, a small command: while the cylinder sticks, the inlet pressure rises by
/// β·Q·h / V_A per step (the flow into a closed volume); it breaks away once the oil force beyond
/// the load reaches the stated stiction force.
#[test]
fn pressure_builds_up_until_break_away_at_the_stiction_force() {
    let cfg = xcav14();
    let f = cfg.params.friction.clone().unwrap();
    for i in 0..3 {
        let mut p = nominal(&cfg, Mode::Normal);
        let c = dynamics(&p)[i];
        let mut cmd = [0.0; 3];
        cmd[i] = 35.0;
        p.apply(cmd);
        let mut last_stuck = None;
        let mut build_ups = 0;
        for _ in 0..3000 {
            let before = (p.truth().p_a[i], net_force(&p, i));
            p.step();
            let t = p.truth();
            if t.v[i] != 0.0 {
                last_stuck = Some(before.1);
                break;
            }
            if t.meter_in[i] > 0.0 {
                let (va, _) = c.volumes(t.s[i]);
                let expected = c.bulk_modulus * t.meter_in[i] * 1e-3 / va / BAR;
                let rise = t.p_a[i] - before.0;
                assert!(
                    (rise - expected).abs() <= 1e-6 * expected,
                    "{} rise {rise} bar per step, expected {expected}",
                    CYLINDERS[i]
                );
                build_ups += 1;
            }
        }
        let f_last = last_stuck.expect("breaks away");
        let step_force =
            c.bulk_modulus * p.truth().meter_in[i] * 1e-3 / c.volumes(p.truth().s[i]).0 * c.area_a;
        let stiction = f.stiction_kn[i] * 1e3;
        println!(
            "{:6}: {build_ups} steps of pressure build-up, last stuck at {:.0} N, stiction {stiction:.0} N, \
             build-up {step_force:.0} N per step",
            CYLINDERS[i], f_last
        );
        assert!(build_ups > 5);
        assert!(f_last <= stiction && stiction - f_last <= step_force * 1.001);
    }
}

/// Below a critical speed the boom sticks and slips (the Stribeck fall-off from stiction to
/// Coulomb friction against the oil spring); well above it, it slides without sticking.
#[test]
fn slow_boom_sticks_and_slips_fast_boom_slides() {
    let cfg = xcav14();
    let stops = |u: f64| {
        let mut p = nominal(&cfg, Mode::Normal);
        p.apply([u, 0.0, 0.0]);
        p.advance(1.0);
        let (mut stops, mut moving, mut dist) = (0, false, 0.0);
        let s0 = p.truth().s[0];
        for _ in 0..4000 {
            p.step();
            let v = p.truth().v[0];
            if moving && v == 0.0 {
                stops += 1;
            }
            moving = v != 0.0;
        }
        dist += p.truth().s[0] - s0;
        (stops, dist / 4.0)
    };
    let (slow_stops, slow_v) = stops(30.0);
    let (fast_stops, fast_v) = stops(50.0);
    println!(
        "boom at 30 %: {slow_stops} stops in 4 s, mean {:.2} mm/s; at 50 %: {fast_stops} stops, {:.1} mm/s",
        slow_v * 1e3,
        fast_v * 1e3
    );
    assert!(slow_v > 0.0 && slow_stops >= 4);
    assert_eq!(fast_stops, 0);
}

/// Where the simulation settles is the static map `Plant::steady_speed` (meter-in and
/// meter-out, with friction, the outlet back pressure and the hysteresis).
#[test]
fn steady_speed_is_where_the_simulation_settles() {
    let cfg = xcav14();
    for (mode, i, u) in [
        (Mode::Normal, 0, 60.0),
        (Mode::Normal, 0, -45.0),
        (Mode::Power, 0, -80.0),
        (Mode::Normal, 1, 70.0),
        (Mode::Power, 1, -40.0),
        (Mode::Normal, 2, 50.0),
        (Mode::Power, 2, -60.0),
    ] {
        let mut p = Plant::new(&cfg, mode, 3).unwrap();
        let (lo, hi) = p.kinematics().stroke(i);
        let mut s = p.truth().s;
        s[i] = if u > 0.0 { lo + 0.05 } else { hi - 0.05 };
        p.set_initial_lengths(s);
        let mut cmd = [0.0; 3];
        cmd[i] = u;
        p.apply(cmd);
        // The slowest mode (boom down, 2.3 Hz, ζ 0.085) decays to < 0.1 % in 5 s.
        p.advance(5.0);
        let t = p.truth();
        assert!(t.s[i] > lo && t.s[i] < hi, "reached the stroke end");
        let (v, expected) = (t.v[i], p.steady_speed(i, u, t.s));
        println!(
            "{mode} {:6} u = {u}: simulated {v:.5}, static {expected:.5} m/s",
            CYLINDERS[i]
        );
        assert!(
            // Measured 0.09–0.55 %: the oil compressed as the load changes along the motion
            // (V/β·dp/dt) is not in the static map.
            (v - expected).abs() <= 1e-2 * expected.abs(),
            "{mode} cylinder {i}, u = {u}: simulated {v}, static {expected}"
        );
    }
}

/// xcav14's dead band is 14 % extending and 10 % retracting (normal mode); with the spool
/// overlap and half the hysteresis band first motion comes at 18.6 % and 22.2 %: at ±21 % only
/// the retracting direction moves.
#[test]
fn dead_band_differs_per_direction() {
    let cfg = xcav14();
    for i in 0..3 {
        let mut moved = [0.0; 2];
        for (k, u) in [21.0, -21.0].into_iter().enumerate() {
            let mut p = nominal(&cfg, Mode::Normal);
            let s0 = p.truth().s[i];
            let mut cmd = [0.0; 3];
            cmd[i] = u;
            p.apply(cmd);
            p.advance(3.0);
            moved[k] = p.truth().s[i] - s0;
        }
        println!(
            "{:6}: +21 % moves {:.4} m, −21 % moves {:.4} m",
            CYLINDERS[i], moved[0], moved[1]
        );
        assert_eq!(moved[0], 0.0);
        assert!(moved[1] < -5e-4);
    }
}

/// The mode frequencies and damping of xcav14 (for the README), mid-stroke, nominal unit.
#[test]
fn xcav14_modes() {
    let cfg = xcav14();
    for mode in [Mode::Normal, Mode::Power] {
        let mut p = nominal(&cfg, mode);
        p.step();
        let closed = p.cylinder_modes();
        let m = p.effective_masses();
        for (i, u) in [
            (0, 60.0),
            (1, 60.0),
            (2, 60.0),
            (0, -60.0),
            (1, -60.0),
            (2, -60.0),
        ] {
            let mut q = nominal(&cfg, mode);
            let mut cmd = [0.0; 3];
            cmd[i] = u;
            q.apply(cmd);
            q.advance(0.6);
            let moving = q.cylinder_modes()[i].unwrap();
            let c = closed[i].unwrap();
            if i == 0 && u > 0.0 {
                // The boom raising (meter-in) rings lightly, as the paper's power-mode boom.
                assert!(moving.damping < 0.15, "{moving:?}");
            }
            println!(
                "{mode} {:6} m {:.0} kg: valve closed {:.2} Hz ζ {:.3}; at u = {u}% ({:.3} m/s) {:.2} Hz ζ {:.3}",
                CYLINDERS[i], m[i], c.frequency_hz, c.damping, q.truth().v[i], moving.frequency_hz, moving.damping
            );
        }
    }
    println!(
        "substeps per ms: {}",
        nominal(&cfg, Mode::Normal).substeps()
    );
}
