//! Model and weights files: round trip, determinism, validation errors, fingerprint checks.
use crate::common::*;
use lomonet::{train, Lmn, LmnError, WeightsFile};

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("lomonet-test-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn round_trip_is_byte_identical_and_predicts_the_same() {
    let mut m = model2(12);
    m.set_metadata("cylinder", "boom");
    let dir = tmpdir("rt");
    let path = dir.join("model.json");
    m.save(&path).unwrap();
    let back = Lmn::load(&path).unwrap();
    assert_eq!(back, m);
    assert_eq!(back.to_json_string().unwrap(), m.to_json_string().unwrap());
    assert_eq!(back.fingerprint(), m.fingerprint());
    assert_eq!(
        back.metadata().get("cylinder").map(String::as_str),
        Some("boom")
    );
    let mut rng = Rng(3);
    for _ in 0..100 {
        let f = [rng.range(-0.2, 1.2), rng.range(-0.2, 1.2)];
        assert_eq!(back.predict(&f).to_bits(), m.predict(&f).to_bits());
    }
    // No temporary file is left behind by the atomic write.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn training_is_deterministic() {
    let d = data2(3000, 21, f2);
    let v = data2(500, 22, f2);
    let a = train(&d, Some(&v), &cfg2(25), &mut |_| {}).unwrap();
    let b = train(&d, Some(&v), &cfg2(25), &mut |_| {}).unwrap();
    assert_eq!(a.to_json_string().unwrap(), b.to_json_string().unwrap());
    let h = hydraulic_data(5000, 1.0, 4);
    let c = lomonet::TrainConfig {
        x_inputs: vec!["speed".into(), "accel".into(), "dp_sys".into()],
        z_inputs: vec!["speed".into(), "accel".into(), "dp_sys".into()],
        max_models: 40,
        smoothness: 1.5,
        ..Default::default()
    };
    let a = train(&h, None, &c, &mut |_| {}).unwrap();
    let b = train(&h, None, &c, &mut |_| {}).unwrap();
    assert_eq!(a.to_json_string().unwrap(), b.to_json_string().unwrap());
}

fn err_of(json: &str) -> String {
    Lmn::from_json_str(json).unwrap_err().to_string()
}

#[test]
fn corrupted_truncated_and_nan_files_are_refused() {
    let m = model2(6);
    let json = m.to_json_string().unwrap();
    // Truncated.
    let e = err_of(&json[..json.len() / 2]);
    assert!(e.contains("EOF") && e.contains("line"), "{e}");
    // NaN is not JSON; null where a number belongs names the type problem.
    let first_sigma = json.find("\"sigma\": [").unwrap() + "\"sigma\": [".len();
    let rest = &json[first_sigma..];
    let end = rest.find([',', ']']).unwrap();
    let num = rest[..end].trim();
    let with = |s: &str| {
        format!(
            "{}{}{}",
            &json[..first_sigma],
            rest[..end].replacen(num, s, 1),
            &rest[end..]
        )
    };
    let e = err_of(&with("NaN"));
    assert!(e.contains("line"), "{e}");
    let e = err_of(&with("null"));
    assert!(e.contains("null") && e.contains("f64"), "{e}");
    // Negative sigma names the leaf and dimension.
    let e = err_of(&with("-0.25"));
    assert!(
        e.contains("partition.leaves[0].sigma[0]") && e.contains("> 0"),
        "{e}"
    );
    // Changed centre: the fingerprint no longer matches.
    let mut j: serde_json::Value = serde_json::from_str(&json).unwrap();
    j["partition"]["leaves"][1]["centre"][0] = serde_json::json!(0.123);
    let e = err_of(&j.to_string());
    assert!(e.contains("fingerprint") && e.contains("corrupted"), "{e}");
    // Wrong weight row length.
    let mut j: serde_json::Value = serde_json::from_str(&json).unwrap();
    j["weights"]["values"][2] = serde_json::json!([1.0, 2.0]);
    let e = err_of(&j.to_string());
    assert!(e.contains("weights.values[2]"), "{e}");
    // Version.
    let mut j: serde_json::Value = serde_json::from_str(&json).unwrap();
    j["format_version"] = serde_json::json!(99);
    let e = err_of(&j.to_string());
    assert!(e.contains("format_version 99"), "{e}");
    // Unknown input name in z_inputs.
    let mut j: serde_json::Value = serde_json::from_str(&json).unwrap();
    j["z_inputs"][0] = serde_json::json!("bogus");
    let e = err_of(&j.to_string());
    assert!(e.contains("z_inputs[0]") && e.contains("bogus"), "{e}");
    // Missing field.
    let mut j: serde_json::Value = serde_json::from_str(&json).unwrap();
    j.as_object_mut().unwrap().remove("partition");
    let e = err_of(&j.to_string());
    assert!(e.contains("partition"), "{e}");
    // A file that is not there names the path.
    let e = Lmn::load(std::path::Path::new("/nonexistent/m.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/m.json"), "{e}");
}

#[test]
fn weights_export_import_and_fingerprint_mismatch() {
    let m = model2(6);
    let mut other = model2(7);
    assert_ne!(m.fingerprint(), other.fingerprint());
    let w = m.export_weights();
    let e = other.import_weights(&w).unwrap_err();
    assert!(matches!(e, LmnError::FingerprintMismatch { .. }), "{e}");
    assert!(e.to_string().contains("fingerprint mismatch"));
    // Same partition, other weights: accepted.
    let mut m2 = m.clone();
    let mut w2 = w.clone();
    // +1 on every local model's offset: the validities sum to 1, so every prediction moves by 1.
    let p = m.n_params();
    w2.weights.chunks_mut(p).for_each(|llm| llm[0] += 1.0);
    m2.import_weights(&w2).unwrap();
    for x in [[0.3, 0.3], [-0.7, 0.1], [0.9, -0.4]] {
        let moved = m2.predict(&x) - m.predict(&x);
        assert!((moved - 1.0).abs() < 1e-9, "at {x:?}: moved by {moved}");
    }
    assert_eq!(
        m2.fingerprint(),
        m.fingerprint(),
        "weights are not part of the fingerprint"
    );
    // Files.
    let dir = tmpdir("w");
    let p = dir.join("w.json");
    w2.save(&p).unwrap();
    assert_eq!(WeightsFile::load(&p).unwrap(), w2);
    let mut bad = w2.clone();
    bad.weights[3] = f64::NAN;
    assert!(m2
        .import_weights(&bad)
        .unwrap_err()
        .to_string()
        .contains("weights[3]"));
    bad.weights.pop();
    assert!(bad.validate().unwrap_err().to_string().contains("length"));
    let e = WeightsFile::from_json_str("{\"format_version\": 1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("EOF"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
    // set_weights validates too.
    let n = m2.weights().len();
    assert!(m2.set_weights(&vec![0.0; n - 1]).is_err());
    let mut ws = m2.weights().to_vec();
    ws[0] = f64::INFINITY;
    assert!(m2
        .set_weights(&ws)
        .unwrap_err()
        .to_string()
        .contains("weights[0][0]"));
}
