//! Bounded fuzzing of the stack file parser ([`Stack::load`] and its validation); see
//! docs/fuzzing.md.
//!
//! Every property writes a file, calls the real `Stack::load(path)` and asserts: no panic; an
//! error names the file; a stack that loads has no NaN or infinite number (but for the RLS
//! trace cap, where +inf means "no cap", and the value an injected sensor fault publishes),
//! reads back from the TOML it writes for the launcher's
//! children, and the exciter's signals and the learner's RLS build from it. Cases per
//! property: `XCAV_FUZZ_CASES` (default 256).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use testkit::fuzz::{self, fail, TempFile};
use xcav_stack::Stack;

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(repo(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

const STACK_FILES: [&str; 3] = [
    "configs/leveling.toml",
    "configs/collect.toml",
    "examples/python-plant/stack.toml",
];

/// The leveling stack with every optional section and key set: initial lengths, a load
/// segment, a sensor fault, the operator's enable and the collection stack's exciter.
fn full_stack_text() -> String {
    let leveling = read("configs/leveling.toml");
    let collect = read("configs/collect.toml");
    let exciter = &collect[collect.find("[exciter]").unwrap()..collect.find("[record]").unwrap()];
    let text = leveling
        .replacen("[plant]\n", "[plant]\ninitial = [2.05, 2.37, 1.73]\n", 1)
        .replacen(
            "[planner]\n",
            &format!(
                "[[plant.load]]\nstart_s = 30.0\nduration_s = 3.0\nresist_kn = [600.0, 0.0, 0.0]\n\
                 payload_kg = 400.0\n\n[[plant.sensor_fault]]\nfield = \"s[1]\"\nfrom_tick = 100\n\
                 ticks = 5\nvalue = nan\n\n[operator]\ntimeout_ms = 300.0\nheartbeat_ms = 40.0\n\n\
                 {exciter}[planner]\n"
            ),
            1,
        );
    assert!(text.contains("initial =") && text.contains("[[plant.sensor_fault]]"));
    text
}

/// The seeds: the shipped stack files, the same written back by [`Stack::to_toml`] (every
/// default spelled out, so that mutations reach every field) and the full stack.
fn seeds() -> &'static [Vec<u8>] {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let mut texts: Vec<(String, String)> = STACK_FILES
            .iter()
            .map(|f| (f.to_string(), read(f)))
            .collect();
        texts.push(("full".into(), full_stack_text()));
        let mut out: Vec<Vec<u8>> = texts.iter().map(|(_, t)| t.clone().into_bytes()).collect();
        for (name, text) in &texts {
            let base = repo(name).parent().unwrap().to_path_buf();
            let s = Stack::from_toml(text, name, &base).unwrap_or_else(|e| panic!("{e}"));
            out.push(s.to_toml().unwrap_or_else(|e| panic!("{e}")).into_bytes());
        }
        out
    })
}

/// A stack that loaded: finite numbers, and the TOML it writes for the launcher's children
/// loads again as the same stack.
fn check_stack(s: &Stack) -> Result<(), TestCaseError> {
    let text = s.to_toml().map_err(|e| fail("writing", e))?;
    let value: toml::Value = toml::from_str(&text).map_err(|e| fail("re-reading", e))?;
    let mut all = Vec::new();
    fuzz::toml_floats(&value, "", &mut all);
    for (key, f) in &all {
        let no_cap = key == ".learner.rls.trace_cap" && *f == f64::INFINITY;
        // An injected sensor fault publishes whatever it says, NaN and infinity on purpose.
        let fault = key.starts_with(".plant.sensor_fault[") && key.ends_with("].value");
        prop_assert!(
            f.is_finite() || no_cap || fault,
            "`{}` = {} was accepted",
            key,
            f
        );
    }
    let back =
        Stack::from_toml(&text, "round trip", Path::new(".")).map_err(|e| fail("reading", e))?;
    let again = back.to_toml().map_err(|e| fail("writing again", e))?;
    prop_assert_eq!(again, text);
    // The launcher's arithmetic on the run section.
    let _ = (s.ticks(), s.period_ns(), s.lockstep_participants());
    // What the processes build from their sections at start must not fail any more.
    if let Some(x) = &s.exciter {
        for (i, seg) in x.segments.iter().enumerate() {
            let e = excavator::Excitation::new(&seg.signal, s.run.seed, s.period_s());
            prop_assert!(e.is_ok(), "exciter.segments[{}]: {:?}", i, e.err());
        }
    }
    let rls = lomonet::LocalRls::new(golden_boom(), s.learner.rls);
    prop_assert!(rls.is_ok(), "learner.rls: {:?}", rls.err());
    Ok(())
}

/// The shipped boom model (the learner's RLS is built on it).
fn golden_boom() -> &'static lomonet::Lmn {
    static MODEL: OnceLock<lomonet::Lmn> = OnceLock::new();
    MODEL.get_or_init(|| {
        lomonet::Lmn::load(&repo("models/golden/boom.json")).unwrap_or_else(|e| panic!("{e}"))
    })
}

fn load_stack(path: &Path) -> Result<(), TestCaseError> {
    match Stack::load(path) {
        Ok(s) => check_stack(&s),
        Err(e) => fuzz::check_names_file(&e, path),
    }
}

proptest! {
    #![proptest_config(fuzz::config())]

    #[test]
    fn stack_arbitrary_bytes(bytes in fuzz::arbitrary_bytes()) {
        let file = TempFile::new("fuzz-stack.toml");
        load_stack(file.write(&bytes))?;
    }

    #[test]
    fn stack_mutations(case in fuzz::mutated(seeds().len())) {
        let seed = &seeds()[case.seed];
        let file = TempFile::new("fuzz-stack.toml");
        let r = load_stack(file.write(&case.apply(seed)));
        fuzz::explained(r, || case.describe(seed))?;
    }
}

/// The seeds themselves pass every check (so the mutations start from valid files).
#[test]
fn seeds_are_valid() {
    let file = TempFile::new("fuzz-stack.toml");
    for s in seeds() {
        load_stack(file.write(s)).unwrap();
        assert!(Stack::load(file.path()).is_ok());
    }
}
