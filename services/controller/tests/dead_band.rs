//! The inverse through the dead band: sign-correct and monotone as v crosses 0, on a
//! known-answer plant and on every shipped model.
//!
//! Training leaves out |v| < `min_speed`, so a network's edge leaves extrapolate into that gap
//! (the adapted boom once commanded −5 % at +1.5 mm/s); `DeadBandGap` bridges it from the
//! dead-band edge it estimates to the network at the gap's edge.

use lomonet::{train, Dataset, Lmn, TrainConfig};
use xcav_controller::inverse::{
    violations, DeadBandGap, BRIDGE_WIDTH, MONOTONE_SLACK, ZERO_BAND_FRACTION,
};

/// The gap's half-width, as the shipped pipelines have it [m/s].
const GAP: f64 = 0.004;

/// One network per direction on |v| ≥ `GAP`, joined at v = 0, as `xcav train` builds them.
fn fit(inverse: impl Fn(f64) -> f64) -> Lmn {
    let cfg = TrainConfig {
        x_inputs: vec!["speed".into()],
        z_inputs: vec!["speed".into()],
        max_models: 6,
        smoothness: 1.2,
        ..Default::default()
    };
    let side = |sign: f64| {
        let mut d = Dataset::new(vec!["speed".into()], "u".into());
        for k in 0..=400 {
            let v = sign * (GAP + k as f64 * (0.06 - GAP) / 400.0);
            d.push(&[v], inverse(v)).unwrap();
        }
        train(&d, None, &cfg, &mut |_| {}).unwrap()
    };
    Lmn::join_at(&side(-1.0), &side(1.0), "speed", 0.0).unwrap()
}

/// The controller's sweep, speed first and the other features as in `rest`.
fn sweep(gap: &DeadBandGap, model: &Lmn, rest: &[f64]) -> Vec<(f64, f64)> {
    let mut x = vec![0.0];
    x.extend_from_slice(rest);
    gap.sweep(model, &x)
}

/// Every command has the sign of v (0 at v = 0) and the sweep never decreases by more than
/// `MONOTONE_SLACK`; the message names the first offending point, and the count is the one
/// `xcav evaluate` reports.
fn assert_sign_and_monotone(what: &str, pts: &[(f64, f64)]) {
    for &(v, u) in pts {
        assert!(u.is_finite(), "{what}: u({v}) = {u}");
        assert!(
            u * v >= 0.0 && (v != 0.0 || u == 0.0),
            "{what}: u({:.2} mm/s) = {u:.2} %",
            v * 1e3
        );
    }
    for w in pts.windows(2) {
        assert!(
            w[1].1 >= w[0].1 - MONOTONE_SLACK,
            "{what}: u falls from {:.3} % at {:.2} mm/s to {:.3} % at {:.2} mm/s",
            w[0].1,
            w[0].0 * 1e3,
            w[1].1,
            w[1].0 * 1e3
        );
    }
    assert_eq!(violations(pts), 0, "{what}");
}

#[test]
fn a_linear_valve_gives_back_its_dead_band_edge() {
    // u = ±(17 % + 1500 %·s/m · |v|): the dead band ends at 17 %.
    let m = fit(|v: f64| v.signum() * (17.0 + 1500.0 * v.abs()));
    let gap = DeadBandGap {
        speed_index: 0,
        half_width: GAP,
    };
    let pts = sweep(&gap, &m, &[]);
    assert_sign_and_monotone("linear valve", &pts);
    // Just inside the gap (at the zero band's edge) the bridge is on the true line.
    let z = ZERO_BAND_FRACTION * GAP;
    for side in [1.0, -1.0] {
        let u = gap.command(&m, &[side * z]);
        let truth = side * (17.0 + 1500.0 * z);
        assert!(
            (u - truth).abs() < 0.5,
            "u({side}·{z}) = {u}, plant needs {truth}"
        );
    }
    // Without the bridge the network itself, extrapolated to 1 mm/s, is close too here: the
    // point of the bridge is a valve that is not linear.
    assert!((m.predict(&[0.001]) - 18.5).abs() < 1.0);
}

#[test]
fn a_progressive_valve_never_gets_a_wrong_sign_command() {
    // The simulator's shape: v ∝ ((|u| − 17)/83)^1.7 above the dead band, so the inverse is
    // steep near the edge and the networks' edge leaves bend toward 0 inside the gap.
    let inverse = |v: f64| v.signum() * (17.0 + 83.0 * (v.abs() / 0.2).powf(1.0 / 1.7));
    let m = fit(inverse);
    let gap = DeadBandGap {
        speed_index: 0,
        half_width: GAP,
    };
    assert_sign_and_monotone("progressive valve", &sweep(&gap, &m, &[]));
    // The estimated edge errs toward moving: at the zero band's edge the bridge asks at least
    // the plant's dead-band edge minus a little, and no more than the network where the
    // bridge ends.
    let z = ZERO_BAND_FRACTION * GAP;
    let u = gap.command(&m, &[z]);
    assert!(
        u > 17.0 - 1.0 && u <= m.predict(&[BRIDGE_WIDTH * GAP]) + 1e-9,
        "u({z}) = {u}"
    );
}

#[test]
fn every_shipped_model_is_sign_correct_and_monotone_through_the_bridge() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/golden");
    for name in ["boom", "arm", "bucket"] {
        let m = Lmn::load(&dir.join(format!("{name}.json"))).unwrap();
        let pipeline = excavator::FeaturePipeline::from_metadata(m.metadata()).unwrap();
        let names = m.feature_names().to_vec();
        assert_eq!(names[0], "speed", "{name}: speed first");
        let gap = DeadBandGap {
            speed_index: 0,
            half_width: pipeline.min_speed,
        };
        // The other features at standstill (no acceleration) and at free flow or sharing.
        // Monotone by construction over the bridged stretch; beyond it, up to 4g, the network
        // itself: the golden boom falls by 0.01 % at −10.9 mm/s and 5 bar (docs/decisions.md).
        let bridged = BRIDGE_WIDTH * pipeline.min_speed;
        for dp in [25.0, 5.0] {
            let rest: Vec<f64> = names[1..]
                .iter()
                .map(|f| if f == "dp_sys" { dp } else { 0.0 })
                .collect();
            let all = sweep(&gap, &m, &rest);
            assert!(
                all.iter().all(|&(v, u)| u * v >= 0.0),
                "{name} at Δp_sys {dp} bar: a wrong sign up to 4g"
            );
            let pts: Vec<(f64, f64)> = all
                .into_iter()
                .filter(|(v, _)| v.abs() <= bridged)
                .collect();
            assert_sign_and_monotone(&format!("{name} at Δp_sys {dp} bar"), &pts);
        }
    }
}
