//! Bounded fuzzing of the machine files' parsers ([`SimulatedMachine::load`] of a description
//! and the simulator's parameters, and the validation it runs) and of the feature pipeline a model file carries in its metadata
//! ([`FeaturePipeline::from_metadata`] on a model read by [`Lmn::load`]); see docs/fuzzing.md.
//!
//! Every property writes a file, calls the real `load(path)` and asserts: no panic; an error
//! names the file; a file that loads gives a value that is finite, round trips, and builds a
//! plant that steps to a finite state. Cases per property: `XCAV_FUZZ_CASES` (default 256).

use std::path::{Path, PathBuf};

use excavator::{FeaturePipeline, Kinematics, Mode, Plant, SimulatedMachine};
use lomonet::Lmn;
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use testkit::fuzz::{self, fail, TempFile};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// The shipped machines (description, simulator parameters): each file is a seed of the
/// mutations, loaded with its unmutated partner.
const MACHINES: [(&str, &str); 3] = [
    (
        "configs/machines/xcav11.toml",
        "configs/machines/xcav11.sim.toml",
    ),
    (
        "configs/machines/xcav12.toml",
        "configs/machines/xcav12.sim.toml",
    ),
    (
        "configs/machines/xcav14.toml",
        "configs/machines/xcav14.sim.toml",
    ),
];

/// The seed files: the descriptions, then the simulator parameters.
fn machine_texts() -> Vec<Vec<u8>> {
    let read = |p: &str| std::fs::read(repo(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
    let descriptions = MACHINES.iter().map(|(d, _)| read(d));
    descriptions
        .chain(MACHINES.iter().map(|(_, p)| read(p)))
        .collect()
}

/// A machine that loaded: every number finite, the file it writes reads back as the same
/// machine, and both modes build a plant that steps to a finite state at full commands.
fn check_machine(m: &SimulatedMachine) -> Result<(), TestCaseError> {
    let mut all = Vec::new();
    let d = toml::Value::try_from(&m.description).map_err(|e| fail("serialising", e))?;
    fuzz::toml_floats(&d, "", &mut all);
    let p = toml::Value::try_from(&m.params).map_err(|e| fail("serialising", e))?;
    fuzz::toml_floats(&p, "", &mut all);
    for (key, f) in &all {
        prop_assert!(f.is_finite(), "`{}` = {} was accepted", key, f);
    }
    let d = toml::to_string(&m.description).map_err(|e| fail("writing", e))?;
    let p = toml::to_string(&m.params).map_err(|e| fail("writing", e))?;
    let back = SimulatedMachine::from_toml_strs(&d, "round trip", &p, "round trip sim")
        .map_err(|e| fail("reading", e))?;
    prop_assert!(back == *m, "the machine does not round trip");
    let kin = Kinematics::new(&m.description);
    for i in 0..3 {
        let (lo, hi) = kin.stroke(i);
        prop_assert!(lo.is_finite() && hi.is_finite() && lo < hi);
    }
    for mode in [Mode::Normal, Mode::Power] {
        let mut plant = Plant::with_seeds(m, mode, 1, 1, true).map_err(|e| fail("plant", e))?;
        plant.apply([100.0, -100.0, 50.0]);
        plant.advance(0.05);
        let t = plant.truth();
        let state = t.s.iter().chain(&t.v).chain(&t.a).chain([&t.dp_sys]);
        prop_assert!(
            state.clone().all(|x| x.is_finite()),
            "{:?} state {:?}",
            mode,
            t
        );
        let y = plant.measure();
        prop_assert!(
            y.s.iter()
                .chain(&y.p_a)
                .chain(&y.p_b)
                .all(|x| x.is_finite()),
            "{:?} measurement {:?}",
            mode,
            y
        );
    }
    Ok(())
}

/// Loads seed `seed`'s machine with that seed's file replaced by `bytes` (written to `file`).
fn load_machine(seed: usize, bytes: &[u8], file: &TempFile) -> Result<(), TestCaseError> {
    let (d, p) = MACHINES[seed % MACHINES.len()];
    let path = file.write(bytes);
    let (d, p) = if seed < MACHINES.len() {
        (path.to_path_buf(), repo(p))
    } else {
        (repo(d), path.to_path_buf())
    };
    match SimulatedMachine::load(&d, &p) {
        Ok(m) => check_machine(&m),
        Err(e) => fuzz::check_names_file(&e, path),
    }
}

/// The metadata keys of the feature pipeline.
const PIPELINE_KEYS: [&str; 5] = [
    "delay_ticks",
    "min_speed",
    "train_smoother_half_window",
    "smoother_half_window",
    "dp_sys_lowpass_hz",
];

/// A pipeline that was accepted: in range, round trips, builds its smoothers, and the
/// learner's alignment (dead time + smoother lag) does not overflow.
fn check_pipeline(p: &FeaturePipeline) -> Result<(), TestCaseError> {
    prop_assert!(p.min_speed.is_finite() && p.min_speed >= 0.0);
    prop_assert!(p.dp_sys_lowpass_hz.is_finite() && p.dp_sys_lowpass_hz > 0.0);
    prop_assert!(p.smoother(0.01).is_ok() && p.train_smoother(0.01).is_ok());
    prop_assert!(p.delay_ticks.checked_add(p.half_window).is_some());
    let mut m = std::collections::BTreeMap::new();
    p.to_metadata(&mut m);
    prop_assert_eq!(FeaturePipeline::from_metadata(&m), Ok(*p));
    Ok(())
}

/// An edit of the pipeline's metadata: a key set to a value, or removed.
fn metadata_edit() -> impl Strategy<Value = (usize, Option<String>)> {
    let tokens = fuzz::interesting_tokens();
    let value = prop_oneof![
        (0..tokens.len()).prop_map(move |i| tokens[i].trim_matches('"').to_string()),
        "[0-9.eE+-]{0,24}",
        any::<String>(),
    ];
    (
        0..PIPELINE_KEYS.len(),
        proptest::option::weighted(0.9, value),
    )
}

proptest! {
    #![proptest_config(fuzz::config())]

    #[test]
    fn machine_arbitrary_bytes(bytes in fuzz::arbitrary_bytes(), which in 0..2 * MACHINES.len()) {
        let file = TempFile::new("fuzz-machine.toml");
        load_machine(which, &bytes, &file)?;
    }

    /// Mutations of xcav11's and xcav12's files (xcav14's substepped plant is slow to check).
    #[test]
    fn machine_mutations(case in fuzz::mutated(4)) {
        let seeds = machine_texts();
        let file = TempFile::new("fuzz-machine.toml");
        let which = [0, 1, MACHINES.len(), MACHINES.len() + 1][case.seed];
        let seed = &seeds[which];
        let r = load_machine(which, &case.apply(seed), &file);
        fuzz::explained(r, || case.describe(seed))?;
    }

    /// The shipped models with edited pipeline metadata, written and read as model files.
    #[test]
    fn model_pipeline_metadata(
        cylinder in 0..3usize,
        edits in proptest::collection::vec(metadata_edit(), 1..=3),
    ) {
        let name = ["boom", "arm", "bucket"][cylinder];
        let mut model = Lmn::load(&repo(&format!("models/golden/{name}.json")))
            .map_err(|e| fail("golden model", e))?;
        for (k, v) in &edits {
            match v {
                Some(v) => model.set_metadata(PIPELINE_KEYS[*k], v.clone()),
                None => {
                    model.remove_metadata(PIPELINE_KEYS[*k]);
                }
            }
        }
        let file = TempFile::new("fuzz-model.json");
        model.save(file.path()).map_err(|e| fail("saving", e))?;
        let loaded = Lmn::load(file.path()).map_err(|e| fail("loading", e))?;
        match FeaturePipeline::from_metadata(loaded.metadata()) {
            Ok(p) => check_pipeline(&p)?,
            // The callers add the file; the error names the key.
            Err(e) => prop_assert!(e.to_string().contains("`metadata."), "{}", e),
        }
    }
}

/// The seeds themselves pass every check (so the mutations start from valid files).
#[test]
fn seeds_are_valid() {
    let file = TempFile::new("fuzz-machine.toml");
    for (i, t) in machine_texts().iter().enumerate() {
        load_machine(i, t, &file).unwrap();
    }
    for name in ["boom", "arm", "bucket"] {
        let m = Lmn::load(&repo(&format!("models/golden/{name}.json"))).unwrap();
        check_pipeline(&FeaturePipeline::from_metadata(m.metadata()).unwrap()).unwrap();
    }
}
