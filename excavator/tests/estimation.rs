//! Estimator accuracy on a simulated APRBS run (numbers printed with --nocapture).
#![allow(clippy::needless_range_loop)]
use excavator::metrics::rmse;
use excavator::*;

struct Run {
    s_meas: Vec<[f64; 3]>,
    v_true: Vec<[f64; 3]>,
    a_true: Vec<[f64; 3]>,
}

fn aprbs_run(seconds: f64) -> Run {
    let cfg = SimulatedMachine::default_machine();
    let mut p = Plant::new(&cfg, Mode::Normal, 11).unwrap();
    let mut e = Excitation::new(
        &ExcitationConfig::Aprbs {
            hold_min: 0.2,
            hold_max: 1.5,
            amplitude: 100.0,
            cylinders: vec![0, 1, 2],
            zero_probability: 0.1,
        },
        11,
        0.01,
    )
    .unwrap();
    let mut g = WorkspaceGuard::new(p.kinematics(), 0.1);
    let n = (seconds / 0.01) as usize;
    let mut r = Run {
        s_meas: Vec::with_capacity(n),
        v_true: Vec::with_capacity(n),
        a_true: Vec::with_capacity(n),
    };
    for k in 0..n {
        let m = p.measure();
        let t = p.truth();
        r.s_meas.push(m.s);
        r.v_true.push(t.v);
        r.a_true.push(t.a);
        p.apply(g.filter(m.s, e.sample(k as f64 * 0.01)));
        p.advance(0.01);
    }
    r
}

fn col(x: &[[f64; 3]], i: usize) -> Vec<f64> {
    x.iter().map(|v| v[i]).collect()
}

/// RMS error in % of max |v_true|, comparing estimate k with truth k − shift.
fn err_pct(est: &[f64], truth: &[f64], shift: usize) -> f64 {
    let n = est.len();
    let peak = truth.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    rmse(&est[100 + shift..n], &truth[100..n - shift]) / peak * 100.0
}

#[test]
fn causal_estimator_on_aprbs() {
    let run = aprbs_run(120.0);
    let dt = 0.01;
    for bw in [3.0, 5.0, 8.0] {
        let mut line = format!("SVF {bw} Hz:");
        for i in 0..3 {
            let s = col(&run.s_meas, i);
            let vt = col(&run.v_true, i);
            let at = col(&run.a_true, i);
            let mut est = CausalEstimator::new(dt, bw);
            let (mut ve, mut ae) = (Vec::new(), Vec::new());
            for &x in &s {
                let (v, a) = est.update(x);
                ve.push(v);
                ae.push(a);
            }
            let nominal = (est.lag() / dt).round() as usize;
            let (best, best_err) = (0..30)
                .map(|k| (k, err_pct(&ve, &vt, k)))
                .fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
            let raw = err_pct(&ve, &vt, 0);
            let comp = err_pct(&ve, &vt, nominal);
            let acc = err_pct(&ae, &at, nominal);
            line += &format!(
                " | {} v err {raw:.2}% raw, {comp:.2}% lag-aligned (lag {:.1} ms, best shift {} ms → {best_err:.2}%), a err {acc:.1}%",
                CYLINDERS[i],
                est.lag() * 1e3,
                best * 10,
            );
            if bw == 5.0 {
                // Measured: about 1–2 % aligned; the documented lag is the best alignment ±10 ms.
                assert!(comp < 4.0, "{} {comp}", CYLINDERS[i]);
                assert!(
                    (best as f64 * dt - est.lag()).abs() <= 0.015,
                    "best shift {best}"
                );
                assert!(raw > comp);
            }
        }
        println!("{line}");
    }
}

#[test]
fn zero_phase_estimator_on_aprbs() {
    let run = aprbs_run(60.0);
    let mut line = String::from("zero-phase 5 Hz:");
    for i in 0..3 {
        let s = col(&run.s_meas, i);
        let vt = col(&run.v_true, i);
        let (v, _a) = zero_phase_derivatives(&s, 0.01, 5.0);
        let e = err_pct(&v, &vt, 0);
        line += &format!(" {} {e:.2}%", CYLINDERS[i]);
        // Measured 1.45 / 0.93 / 0.97 %.
        assert!(e < 3.0, "{e}");
    }
    println!("{line}");
}
