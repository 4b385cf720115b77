//! Property tests: partition of unity, consistency of predict/validities/gradient, clamping.
use crate::common::*;
use proptest::prelude::*;
use std::sync::OnceLock;

fn model() -> &'static lomonet::Lmn {
    static M: OnceLock<lomonet::Lmn> = OnceLock::new();
    M.get_or_init(|| model2(20))
}

proptest! {
    #[test]
    fn validities_form_a_partition_of_unity(a in -2.0f64..3.0, b in -2.0f64..3.0) {
        let m = model();
        let mut phi = vec![0.0; m.n_models()];
        prop_assert_eq!(m.validities(&[a, b], &mut phi), m.n_models());
        let s: f64 = phi.iter().sum();
        prop_assert!((s - 1.0).abs() < 1e-12);
        prop_assert!(phi.iter().all(|p| *p >= 0.0 && p.is_finite()));
    }

    #[test]
    fn predict_is_validity_weighted_local_models(a in 0.0f64..1.0, b in 0.0f64..1.0) {
        let m = model();
        let mut phi = vec![0.0; m.n_models()];
        m.validities(&[a, b], &mut phi);
        let (lo, up) = m.training_box();
        let x = [(a - lo[0]) / (up[0] - lo[0]), (b - lo[1]) / (up[1] - lo[1])];
        let p = m.n_params();
        let y: f64 = (0..m.n_models()).map(|i| {
            let w = &m.weights()[i * p..(i + 1) * p];
            phi[i] * (w[0] + w[1] * x[0] + w[2] * x[1])
        }).sum();
        prop_assert!((y - m.predict(&[a, b])).abs() < 1e-10);
    }

    #[test]
    fn gradient_matches_finite_differences(a in 0.02f64..0.98, b in 0.02f64..0.98) {
        let m = model();
        let mut g = [0.0; 2];
        m.gradient_x(&[a, b], &mut g);
        let h = 1e-6;
        let da = (m.predict(&[a + h, b]) - m.predict(&[a - h, b])) / (2.0 * h);
        let db = (m.predict(&[a, b + h]) - m.predict(&[a, b - h])) / (2.0 * h);
        prop_assert!((g[0] - da).abs() < 1e-4 * (1.0 + da.abs()), "{} vs {}", g[0], da);
        prop_assert!((g[1] - db).abs() < 1e-4 * (1.0 + db.abs()), "{} vs {}", g[1], db);
    }

    #[test]
    fn validities_are_clamped_outside_the_training_box(a in 1.0f64..50.0, b in 0.0f64..1.0) {
        // Far outside, the validities equal those on the box boundary: no reactivation.
        let m = model();
        let (lo, up) = m.training_box();
        let mut p_out = vec![0.0; m.n_models()];
        let mut p_edge = vec![0.0; m.n_models()];
        m.validities(&[up[0] + a, b], &mut p_out);
        m.validities(&[up[0], b], &mut p_edge);
        prop_assert_eq!(&p_out, &p_edge);
        m.validities(&[lo[0] - a, b], &mut p_out);
        m.validities(&[lo[0], b], &mut p_edge);
        prop_assert_eq!(&p_out, &p_edge);
    }

    #[test]
    fn json_round_trip_preserves_predictions(a in -1.0f64..2.0, b in -1.0f64..2.0) {
        let m = model();
        let back = lomonet::Lmn::from_json_str(&m.to_json_string().unwrap()).unwrap();
        prop_assert_eq!(back.predict(&[a, b]).to_bits(), m.predict(&[a, b]).to_bits());
    }
}

#[test]
fn short_or_nan_input_is_reported() {
    let m = model();
    assert!(m.predict(&[0.5]).is_nan());
    assert!(m
        .try_predict(&[0.5])
        .unwrap_err()
        .to_string()
        .contains("expected 2 features"));
    let e = m.try_predict(&[0.5, f64::NAN]).unwrap_err().to_string();
    assert!(e.contains("column `u2`"), "{e}");
    let mut out = [0.0; 1];
    assert_eq!(m.validities(&[0.5, 0.5], &mut out), 0);
}
