//! Bounded fuzzing of lomonet's file parsers (see docs/fuzzing.md): model files
//! ([`Lmn::load`]), weights files and learner checkpoints ([`WeightsFile::load`], then
//! [`LocalRls::restore`] as the learner resumes) and CSV data ([`Dataset::from_csv_path`]).
//!
//! Every property writes a file, calls the real `load(path)` and asserts: no panic; an error
//! names the file; a file that loads gives a value that is consistent (finite, right shape,
//! round trips). Cases per property: `XCAV_FUZZ_CASES` (default 256).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use lomonet::{Dataset, Lmn, LocalRls, RlsConfig, WeightsFile};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use testkit::fuzz::{self, fail, TempFile};

fn golden_paths() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/golden");
    ["boom", "arm", "bucket"]
        .iter()
        .map(|c| dir.join(format!("{c}.json")))
        .collect()
}

/// The shipped models, as files (the seeds of the model mutations).
fn golden_texts() -> Vec<Vec<u8>> {
    golden_paths()
        .iter()
        .map(|p| std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .collect()
}

/// The shipped models, loaded once per test binary (every weights case checks against them).
fn golden_models() -> &'static [Lmn] {
    static MODELS: OnceLock<Vec<Lmn>> = OnceLock::new();
    MODELS.get_or_init(|| {
        golden_paths()
            .iter()
            .map(|p| Lmn::load(p).unwrap_or_else(|e| panic!("{e}")))
            .collect()
    })
}

/// The shipped models' weights as the learner checkpoints them (the weights seeds).
fn golden_weights() -> Vec<Vec<u8>> {
    golden_models()
        .iter()
        .map(|m| {
            m.export_weights()
                .to_json_string()
                .unwrap_or_else(|e| panic!("{e}"))
                .into_bytes()
        })
        .collect()
}

/// A golden-data CSV as `lmn fit` reads it: header (one name quoted), CRLF and a blank line.
fn csv_seed() -> Vec<u8> {
    let mut s = String::from("speed,\"acceleration\",dp_sys,u\n");
    for k in 0..24 {
        let t = k as f64 * 0.01;
        let v = 0.2 * (3.0 * t).sin();
        let a = 0.6 * (3.0 * t).cos();
        s.push_str(&format!(
            "{v},{a},{},{}{}",
            120.0 + 40.0 * t,
            30.0 + 250.0 * v,
            if k == 5 { "\r\n\n" } else { "\n" }
        ));
    }
    s.into_bytes()
}

/// A model that loaded: it writes and reads back as the same model, and evaluates without
/// NaN at the corners and the centre of its training box.
fn check_model(m: &Lmn) -> Result<(), TestCaseError> {
    let text = m.to_json_string().map_err(|e| fail("writing", e))?;
    let back = Lmn::from_json_str(&text).map_err(|e| fail("reading back", e))?;
    prop_assert!(back == *m, "the model does not round trip");
    let (lo, up) = m.training_box();
    let centre: Vec<f64> = lo.iter().zip(up).map(|(l, u)| 0.5 * l + 0.5 * u).collect();
    for x in [lo, up, &centre[..]] {
        let y = m.predict(x);
        prop_assert!(!y.is_nan(), "prediction at {x:?} is NaN");
    }
    Ok(())
}

/// Loads `path` as a model; a mutation that only broke the fingerprint is retried with the
/// fingerprint the error reports, so that mutated partitions reach the deeper validation.
fn load_model(file: &TempFile, text: &[u8]) -> Result<(), TestCaseError> {
    let path = file.write(text);
    match Lmn::load(path) {
        Ok(m) => check_model(&m),
        Err(e) => {
            fuzz::check_names_file(&e, path)?;
            match refingerprinted(text, &e.to_string()) {
                Some(fixed) => {
                    let path = file.write(&fixed);
                    match Lmn::load(path) {
                        Ok(m) => check_model(&m),
                        Err(e) => fuzz::check_names_file(&e, path),
                    }
                }
                None => Ok(()),
            }
        }
    }
}

/// `text` with its stored fingerprint replaced by the one `error` says the content hashes to.
fn refingerprinted(text: &[u8], error: &str) -> Option<Vec<u8>> {
    let at = error.find("hash to 0x")? + "hash to ".len();
    let computed = error.get(at..at + 18)?;
    let key = b"\"fingerprint\": \"";
    let start = text.windows(key.len()).position(|w| w == key)? + key.len();
    let end = start + text[start..].iter().position(|&c| c == b'"')?;
    let mut out = text[..start].to_vec();
    out.extend_from_slice(computed.as_bytes());
    out.extend_from_slice(&text[end..]);
    Some(out)
}

/// Weights that loaded: the shape adds up (without overflow), every value is finite, and the
/// learner's resume path takes them into the model they belong to, unchanged.
fn check_weights(w: &WeightsFile, models: &[Lmn]) -> Result<(), TestCaseError> {
    prop_assert_eq!(w.format_version, lomonet::WEIGHTS_FORMAT_VERSION);
    prop_assert_eq!(w.n_models.checked_mul(w.n_params), Some(w.weights.len()));
    prop_assert!(w.weights.iter().all(|v| v.is_finite()));
    for m in models {
        let mut rls = LocalRls::new(m, RlsConfig::default()).map_err(|e| fail("rls", e))?;
        let restored = rls.restore(w);
        if w.fingerprint == m.fingerprint()
            && w.n_models == m.n_models()
            && w.n_params == m.n_params()
        {
            prop_assert!(restored.is_ok(), "refused: {:?}", restored);
            prop_assert_eq!(rls.weights(), &w.weights[..]);
        } else {
            prop_assert!(restored.is_err(), "weights of another model were taken");
        }
    }
    Ok(())
}

fn load_weights(path: &Path, models: &[Lmn]) -> Result<(), TestCaseError> {
    match WeightsFile::load(path) {
        Ok(w) => check_weights(&w, models),
        Err(e) => fuzz::check_names_file(&e, path),
    }
}

/// Data that loaded: the requested columns, rectangular, every value finite.
fn check_dataset(d: &Dataset, cols: &[&str], output: Option<&str>) -> Result<(), TestCaseError> {
    prop_assert_eq!(&d.feature_names, &cols);
    prop_assert_eq!(d.features.len(), d.len() * cols.len());
    prop_assert_eq!(d.y.len(), if output.is_some() { d.len() } else { 0 });
    prop_assert!(!d.is_empty());
    prop_assert!(d.features.iter().chain(&d.y).all(|v| v.is_finite()));
    Ok(())
}

fn load_csv(path: &Path, with_output: bool) -> Result<(), TestCaseError> {
    let cols = ["speed", "acceleration"];
    let output = with_output.then_some("u");
    match Dataset::from_csv_path(path, &cols, output) {
        Ok(d) => check_dataset(&d, &cols, output),
        Err(e) => fuzz::check_names_file(&e, path),
    }
}

proptest! {
    #![proptest_config(fuzz::config())]

    #[test]
    fn model_arbitrary_bytes(bytes in fuzz::arbitrary_bytes()) {
        load_model(&TempFile::new("fuzz-model.json"), &bytes)?;
    }

    #[test]
    fn model_mutations(case in fuzz::mutated(3)) {
        let seeds = golden_texts();
        let seed = &seeds[case.seed];
        let r = load_model(&TempFile::new("fuzz-model.json"), &case.apply(seed));
        fuzz::explained(r, || case.describe(seed))?;
    }

    #[test]
    fn weights_arbitrary_bytes(bytes in fuzz::arbitrary_bytes()) {
        let file = TempFile::new("boom.weights.json");
        load_weights(file.write(&bytes), golden_models())?;
    }

    #[test]
    fn weights_mutations(case in fuzz::mutated(3)) {
        let file = TempFile::new("boom.weights.json");
        let seeds = golden_weights();
        let seed = &seeds[case.seed];
        let r = load_weights(file.write(&case.apply(seed)), golden_models());
        fuzz::explained(r, || case.describe(seed))?;
    }

    #[test]
    fn csv_arbitrary_bytes(bytes in fuzz::arbitrary_bytes(), with_output in any::<bool>()) {
        let file = TempFile::new("fuzz-data.csv");
        load_csv(file.write(&bytes), with_output)?;
    }

    #[test]
    fn csv_mutations(case in fuzz::mutated(1), with_output in any::<bool>()) {
        let file = TempFile::new("fuzz-data.csv");
        let seed = csv_seed();
        let r = load_csv(file.write(&case.apply(&seed)), with_output);
        fuzz::explained(r, || case.describe(&seed))?;
    }
}

/// The seeds themselves pass every check (so the mutations start from valid files).
#[test]
fn seeds_are_valid() {
    let models = golden_models();
    let file = TempFile::new("fuzz-model.json");
    for t in golden_texts() {
        load_model(&file, &t).unwrap();
        let path = file.path();
        assert!(Lmn::load(path).is_ok());
    }
    for t in golden_weights() {
        let w = WeightsFile::from_json_str(std::str::from_utf8(&t).unwrap()).unwrap();
        check_weights(&w, models).unwrap();
    }
    let d =
        Dataset::from_csv_str(std::str::from_utf8(&csv_seed()).unwrap(), &["speed"], None).unwrap();
    assert_eq!(d.len(), 24);
}
