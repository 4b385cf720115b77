//! Bounded fuzzing of the recording reader that `xcav train` (and the evaluation) reads its
//! golden-sample data with, [`Recording::open`] on MCAP files, and of the learner's resume
//! from a checkpoint (`WeightsFile::load`, then `CylinderLearner::restore`); see
//! docs/fuzzing.md.
//!
//! No recording is shipped (`runs/` is not in the repository), so the seeds are written here
//! the way the recorder writes them: one channel per contract topic with its JSON schema, JSON
//! messages, the `xcav.drops` metadata; once uncompressed (the mutations' seed: they reach the
//! messages) and once zstd-compressed as the recorder does (mutations reach its chunks: see
//! `corrupt_compressed_chunk_is_an_error`). Every property writes a file, calls the
//! real `Recording::open(path)` and asserts: no panic; an error names the file; a recording
//! that opens has as many decoded messages per topic as it counts. Cases per property:
//! `XCAV_FUZZ_CASES` (default 256). What consumes the decoded messages (report, latency,
//! inverse samples, training data) is fuzzed in `launcher/src/decoded_fuzz.rs`.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;

use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use shm_types::*;
use testkit::fuzz::{self, TempFile};
use xcav_recorder::Recording;

/// A short recording of every contract topic, as the recorder writes one.
fn recording(compression: Option<mcap::Compression>) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    let opts = mcap::WriteOptions::new()
        .compression(compression)
        .profile("xcav");
    let mut w = mcap::Writer::with_options(&mut out, opts).expect("writer");
    let channel = |w: &mut mcap::Writer<_>, topic: &str, name: &str| {
        let sid = w
            .add_schema(name, "jsonschema", b"{\"type\":\"object\"}")
            .expect("schema");
        w.add_channel(sid, topic, "json", &BTreeMap::new())
            .expect("channel")
    };
    let mut topics: Vec<(u16, Vec<u8>)> = vec![
        (
            channel(&mut w, PLANT_STATE, "PlantState"),
            json(&PlantState::default()),
        ),
        (
            channel(&mut w, PLANT_TRUTH, "PlantTruth"),
            json(&PlantTruth::default()),
        ),
        (
            channel(&mut w, SETPOINT, "Setpoint"),
            json(&Setpoint::default()),
        ),
        (
            channel(&mut w, TICK_DONE, "TickDone"),
            json(&TickDone::default()),
        ),
        (channel(&mut w, STATUS, "Status"), json(&Status::default())),
    ];
    for c in 0..N_CYLINDERS {
        topics.push((
            channel(&mut w, &command_service(c), "Command"),
            json(&Command::default()),
        ));
        topics.push((
            channel(&mut w, &weights_service(c), "Weights"),
            json(&Weights::default()),
        ));
    }
    for tick in 0..3u64 {
        for (id, data) in &topics {
            let header = mcap::records::MessageHeader {
                channel_id: *id,
                sequence: tick as u32,
                log_time: tick * 10_000_000,
                publish_time: tick * 10_000_000,
            };
            w.write_to_known_channel(&header, data).expect("message");
        }
    }
    let drops = [(PLANT_STATE.to_string(), "0".to_string())].into();
    w.write_metadata(&mcap::records::Metadata {
        name: "xcav.drops".into(),
        metadata: drops,
    })
    .expect("metadata");
    w.finish().expect("finish");
    drop(w);
    out.into_inner()
}

fn json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).expect("message JSON")
}

fn seeds() -> &'static [Vec<u8>] {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    SEEDS.get_or_init(|| vec![recording(None), recording(Some(mcap::Compression::Zstd))])
}

/// A recording that opened: every message it counts on a contract topic was decoded.
fn check_recording(r: &Recording) -> Result<(), TestCaseError> {
    let count = |topic: &str| r.counts.get(topic).copied().unwrap_or(0);
    prop_assert_eq!(r.states.len(), count(PLANT_STATE));
    prop_assert_eq!(r.truths.len(), count(PLANT_TRUTH));
    prop_assert_eq!(r.setpoints.len(), count(SETPOINT));
    prop_assert_eq!(r.acks.len(), count(TICK_DONE));
    prop_assert_eq!(r.statuses.len(), count(STATUS));
    for c in 0..N_CYLINDERS {
        prop_assert_eq!(r.commands[c].len(), count(&command_service(c)));
        prop_assert_eq!(r.weights[c].len(), count(&weights_service(c)));
    }
    Ok(())
}

fn open(path: &Path) -> Result<(), TestCaseError> {
    match Recording::open(path) {
        Ok(r) => check_recording(&r),
        Err(e) => fuzz::check_names_file(&e, path),
    }
}

/// The shipped models, loaded once.
fn models() -> &'static [lomonet::Lmn] {
    static MODELS: OnceLock<Vec<lomonet::Lmn>> = OnceLock::new();
    MODELS.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/golden");
        (0..N_CYLINDERS)
            .map(|c| {
                let path = dir.join(format!("{}.json", cylinder_name(c)));
                lomonet::Lmn::load(&path).unwrap_or_else(|e| panic!("{e}"))
            })
            .collect()
    })
}

/// The shipped machine (the learner's sensor ranges come from it).
fn machine() -> &'static excavator::MachineDescription {
    static MACHINE: OnceLock<excavator::MachineDescription> = OnceLock::new();
    MACHINE.get_or_init(excavator::MachineDescription::default_machine)
}

/// A fresh learner on each shipped model, as `xcav learner` builds them before resuming.
fn learners() -> Vec<(&'static lomonet::Lmn, xcav_learner::CylinderLearner)> {
    models()
        .iter()
        .enumerate()
        .map(|(c, model)| {
            let rls = lomonet::RlsConfig::default();
            let ranges = excavator::plausibility::SensorRanges::of(machine());
            let l =
                xcav_learner::CylinderLearner::new(c, model.clone(), rls, 0.01, ranges, true, true)
                    .unwrap_or_else(|e| panic!("{e}"));
            (model, l)
        })
        .collect()
}

/// The checkpoints `xcav learner` writes for the shipped models (the checkpoint seeds).
fn checkpoints() -> &'static [Vec<u8>] {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        learners()
            .iter()
            .map(|(_, l)| {
                let w = l.rls().export_weights();
                w.to_json_string()
                    .unwrap_or_else(|e| panic!("{e}"))
                    .into_bytes()
            })
            .collect()
    })
}

/// Resumes every cylinder's learner from `path` as `xcav learner` does; a checkpoint that is
/// taken becomes the published weights unchanged, one of another partition is refused.
fn resume(path: &Path) -> Result<(), TestCaseError> {
    for (model, mut l) in learners() {
        match lomonet::WeightsFile::load(path) {
            Err(e) => fuzz::check_names_file(&e, path)?,
            Ok(w) => {
                let fits = w.fingerprint == model.fingerprint()
                    && w.n_models == model.n_models()
                    && w.n_params == model.n_params();
                match l.restore(&w) {
                    Ok(()) => {
                        prop_assert!(fits, "weights of another partition were taken");
                        prop_assert_eq!(l.published_weights(), &w.weights[..]);
                    }
                    Err(e) => prop_assert!(!fits, "a fitting checkpoint was refused: {}", e),
                }
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(fuzz::config())]

    /// Learner checkpoints (`<cylinder>.weights.json`), read back on resume.
    #[test]
    fn checkpoint_mutations(case in fuzz::mutated(checkpoints().len())) {
        let seed = &checkpoints()[case.seed];
        let file = TempFile::new("boom.weights.json");
        let r = resume(file.write(&case.apply(seed)));
        fuzz::explained(r, || case.describe(seed))?;
    }

    #[test]
    fn recording_arbitrary_bytes(bytes in fuzz::arbitrary_bytes()) {
        let file = TempFile::new("fuzz-recording.mcap");
        open(file.write(&bytes))?;
    }

    /// Both seeds: the uncompressed one (mutations reach the messages) and the zstd one
    /// (they reach the chunk structure: `corrupt_compressed_chunk_is_an_error`).
    #[test]
    fn recording_mutations(case in fuzz::mutated(2)) {
        let seed = &seeds()[case.seed];
        let file = TempFile::new("fuzz-recording.mcap");
        let r = open(file.write(&case.apply(seed)));
        fuzz::explained(r, || case.describe(seed))?;
    }
}

/// The seeds open with every message decoded and the drop count read.
#[test]
fn seeds_are_valid() {
    let file = TempFile::new("fuzz-recording.mcap");
    for s in seeds() {
        let r = Recording::open(file.write(s)).unwrap();
        check_recording(&r).unwrap();
        assert_eq!(r.states.len(), 3);
        assert_eq!(r.commands[2].len(), 3);
        assert_eq!(r.total_drops(), Some(0));
    }
    let file = TempFile::new("boom.weights.json");
    for (c, seed) in checkpoints().iter().enumerate() {
        resume(file.write(seed)).unwrap();
        let taken = learners()
            .into_iter()
            .filter_map(|(_, mut l)| {
                let w = lomonet::WeightsFile::load(file.path()).unwrap();
                l.restore(&w).is_ok().then_some(l.cylinder())
            })
            .collect::<Vec<_>>();
        assert_eq!(taken, [c], "only its own learner takes a checkpoint");
    }
}

/// Fuzz finding: one changed byte in a zstd chunk of a recording made the MCAP reader under
/// [`Recording::open`] allocate the garbage length it decoded, and the process aborted
/// ("memory allocation of … bytes failed"); the reader now checks every chunk first.
#[test]
fn corrupt_compressed_chunk_is_an_error() {
    let case = fuzz::Mutated {
        seed: 1,
        mutations: vec![fuzz::Mutation::ReplaceNumber(
            16062986571685099128,
            6378718845397367561,
        )],
    };
    let file = TempFile::new("fuzz-recording.mcap");
    let path = file.write(&case.apply(&seeds()[case.seed]));
    let e = Recording::open(path).expect_err("a corrupt chunk is refused");
    fuzz::check_names_file(&e, path).unwrap();
}
