//! The examples of `examples/`, end to end. The C one needs a C compiler (`cc`). The Python ones
//! need a `python3` with iceoryx2's Python bindings and the `mcap` reader on `PATH`
//! (`examples/requirements.txt`); CI provides it and runs them with
//! `cargo test --workspace --release --test e2e -- --ignored examples::`.

use crate::common;

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{run_xcav, text, Launcher, TempDir};

fn json_ticks(stdout: &[u8]) -> Vec<u64> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| {
            let v: serde_json::Value =
                serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l}: {e}"));
            v["tick"].as_u64().expect("a tick")
        })
        .collect()
}

/// Runs `cmd` to completion (killed after `timeout`).
fn finish(mut cmd: Command, timeout: Duration) -> std::process::Output {
    let child = cmd
        .current_dir(common::root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the example");
    Launcher { child: Some(child) }.finish(timeout)
}

/// A stack on the realtime clock, time-shared (the example is under test, not scheduling: no
/// realtime turn), running once its plant publishes.
fn running_stack(dir: &TempDir, domain: &str, seconds: f64) -> Launcher {
    let stack = common::time_shared_stack(dir, seconds);
    let launcher = Launcher::start(&[
        "run",
        stack.to_str().unwrap(),
        "--domain",
        domain,
        "--quiet",
    ]);
    let t0 = Instant::now();
    loop {
        let out = run_xcav(
            &["topics", "--domain", domain, "--json"],
            Duration::from_secs(30),
        );
        let up = String::from_utf8_lossy(&out.stdout).lines().any(|l| {
            l.contains("\"topic\":\"xcav/plant/state\"") && l.contains("\"publishers\":1")
        });
        if up {
            return launcher;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the stack never came up"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn rust_subscriber() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_xcav-example-subscriber"))
}

/// The ticks `subscriber` (made for a domain) prints when it joins a running realtime stack.
fn ticks_joining_a_running_stack(tag: &str, subscriber: impl FnOnce(&str) -> Command) -> Vec<u64> {
    let dir = TempDir::new(&format!("ex-{tag}-after"));
    let domain = common::domain(&format!("ex_{tag}_after"));
    let stack = running_stack(&dir, &domain, 6.0);
    let out = finish(subscriber(&domain), Duration::from_secs(30));
    assert!(out.status.success(), "{}", text(&out));
    assert!(stack.finish(Duration::from_secs(60)).status.success());
    common::assert_no_processes_left(&domain);
    json_ticks(&out.stdout)
}

/// The ticks `subscriber` (made for a domain) prints when it starts 2 s before a 3 s stack in
/// `clock` mode: it creates the service with the contract's settings, the stack opens it.
fn ticks_started_before_the_stack(
    tag: &str,
    clock: &str,
    subscriber: impl FnOnce(&str) -> Command,
) -> Vec<u64> {
    let dir = TempDir::new(&format!("ex-{tag}-before"));
    let domain = common::domain(&format!("ex_{tag}_before"));
    // The subscriber outlives the stack's cleanup and leaves the management segment.
    let _gone = common::removed_on_drop(&domain);
    let mut cmd = subscriber(&domain);
    cmd.current_dir(common::root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let subscriber = Launcher {
        child: Some(cmd.spawn().unwrap()),
    };
    std::thread::sleep(Duration::from_secs(2));
    let stack = match clock {
        "realtime" => common::time_shared_stack(&dir, 3.0),
        _ => common::leveling_stack(&dir, clock, 3.0),
    };
    let run = run_xcav(
        &[
            "run",
            stack.to_str().unwrap(),
            "--domain",
            &domain,
            "--quiet",
        ],
        Duration::from_secs(120),
    );
    assert!(run.status.success(), "{}", text(&run));
    let out = subscriber.finish(Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out));
    common::assert_no_processes_left(&domain);
    json_ticks(&out.stdout)
}

#[test]
fn the_rust_subscriber_prints_states_of_a_running_stack() {
    let ticks = ticks_joining_a_running_stack("rust", |domain| {
        let mut cmd = Command::new(rust_subscriber());
        cmd.args([domain, "20"]);
        cmd
    });
    assert_eq!(ticks.len(), 20);
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1), "{ticks:?}");
}

/// The system libraries a Rust static library needs on Linux, as
/// `cargo rustc -p xcav-c --crate-type staticlib -- --print native-static-libs` lists them;
/// `examples/c-subscriber/README.md` gives the same command line.
const C_LINK_LIBS: &str = "-lgcc_s -lutil -lrt -lpthread -lm -ldl -lc";

/// Finds `libxcav_c.a` and compiles the C example against it, as its README does; returns the
/// program. Cargo is asked for the library with the feature set of `cargo test --workspace`
/// (the library is built for `c-client/tests/api.rs`): `cargo build -p xcav-c` resolves other
/// features and rebuilt iceoryx2 and half the dependency tree inside this test (minutes on a
/// clean CI clone), where this is a no-op.
fn c_subscriber(dir: &TempDir) -> PathBuf {
    let mut cargo = Command::new(env!("CARGO"));
    cargo.args([
        "test",
        "--workspace",
        "--no-run",
        "--test",
        "api",
        "--message-format=json",
    ]);
    if !cfg!(debug_assertions) {
        cargo.arg("--release");
    }
    let out = cargo
        .current_dir(common::root())
        .stderr(Stdio::inherit())
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "cargo test --no-run --test api failed"
    );
    let lib = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|m| m["reason"] == "compiler-artifact" && m["target"]["name"] == "xcav_c")
        .flat_map(|m| m["filenames"].as_array().cloned().unwrap_or_default())
        .filter_map(|f| f.as_str().map(PathBuf::from))
        .find(|f| f.extension().is_some_and(|e| e == "a"))
        .expect("cargo reports libxcav_c.a");
    let exe = dir.path("c-subscriber");
    let out = Command::new("cc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-O2"])
        .args(["-I", "shm-types/include", "-I", "c-client/include"])
        .arg("examples/c-subscriber/subscriber.c")
        .arg(&lib)
        .args(C_LINK_LIBS.split(' '))
        .arg("-o")
        .arg(&exe)
        .current_dir(common::root())
        .output()
        .expect("a C compiler (cc)");
    assert!(out.status.success(), "{}", text(&out));
    exe
}

#[test]
fn the_c_subscriber_works_started_before_or_after_the_stack() {
    let dir = TempDir::new("ex-c");
    let exe = c_subscriber(&dir);
    let readme = std::fs::read_to_string(common::root().join("examples/c-subscriber/README.md"))
        .expect("the example's README");
    assert!(
        readme.contains(C_LINK_LIBS),
        "the README's link line differs from the test's"
    );

    let subscriber = |args: [&str; 3]| {
        let mut cmd = Command::new(&exe);
        cmd.args(args);
        cmd
    };
    // After: it joins a running realtime stack.
    let ticks = ticks_joining_a_running_stack("c", |domain| subscriber([domain, "20", "10"]));
    assert_eq!(ticks.len(), 20);
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1), "{ticks:?}");
    // Before (3 s at 100 Hz: 300 states).
    let ticks =
        ticks_started_before_the_stack("c", "realtime", |domain| subscriber([domain, "250", "30"]));
    assert_eq!(ticks, (0..250).collect::<Vec<u64>>());
}

#[test]
#[ignore = "needs python3 with iceoryx2 0.10 (examples/requirements.txt); CI runs it"]
fn the_python_subscriber_works_started_before_or_after_the_stack() {
    let subscriber = |domain: &str, args: [&str; 2]| {
        let mut cmd = Command::new("python3");
        cmd.args([
            "examples/python-subscriber/subscriber.py",
            "--domain",
            domain,
        ])
        .args(args);
        cmd
    };
    // After: it joins a running realtime stack.
    let ticks = ticks_joining_a_running_stack("py", |d| subscriber(d, ["--count", "10"]));
    assert_eq!(ticks.len(), 10);
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1), "{ticks:?}");
    // Before: it creates the service, then a lockstep stack runs.
    let ticks =
        ticks_started_before_the_stack("py", "lockstep", |d| subscriber(d, ["--timeout", "30"]));
    assert!(
        ticks.len() >= 100 && ticks[0] == 0,
        "{} states from {:?}",
        ticks.len(),
        ticks.first()
    );
    assert!(ticks.windows(2).all(|w| w[1] > w[0]));
}

#[test]
#[ignore = "needs python3 with iceoryx2 0.10 (examples/requirements.txt); CI runs it"]
fn the_python_plant_passes_the_conformance_kit_and_runs_its_stack() {
    let out = run_xcav(
        &[
            "conformance",
            "--ticks",
            "300",
            "--",
            "python3",
            "examples/python-plant/plant.py",
        ],
        Duration::from_secs(600),
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("all 26 checks passed"), "{log}");
    // The example's own stack, as its README runs it.
    let (_, _, domain) = run_example_stack("examples/python-plant/stack.toml", "ex_py_plant");
    common::assert_no_processes_left(&domain);
}

/// Runs an example plant's own stack (500 lockstep ticks) as its README does, in a domain of
/// its own; checks it ends well with every state recorded from a plant without a hydraulic
/// mode. Returns the launcher's output, the recording and the domain.
fn run_example_stack(stack: &str, tag: &str) -> (String, xcav_recorder::Recording, String) {
    let domain = common::domain(tag);
    let dir = TempDir::new(tag);
    let record = dir.path("run.mcap");
    let out = run_xcav(
        &[
            "run",
            stack,
            "--domain",
            &domain,
            "--quiet",
            "--record",
            record.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let rec = xcav_recorder::Recording::open(&record).expect("recording");
    assert_eq!(rec.states.len(), 500);
    assert!(rec.states.iter().all(|s| s.mode == shm_types::MODE_UNKNOWN));
    (log, rec, domain)
}

/// Reads a recording with the Python `mcap` reader; prints the plant states' ticks, one per line.
const PYTHON_STATES: &str = r#"
import sys, json
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    for _, channel, message in make_reader(f).iter_messages(topics=["xcav/plant/state"]):
        print(json.loads(message.data)["header"]["tick"])
"#;

#[test]
#[ignore = "needs python3 with mcap (examples/requirements.txt); CI runs it"]
fn the_python_mcap_reader_reads_what_a_killed_recorder_left() {
    let dir = TempDir::new("py-killed-recorder");
    let domain = common::domain("py_killed_rec");
    let stack = common::time_shared_stack(&dir, 30.0);
    let run = Launcher::start(&["run", stack.to_str().unwrap(), "--domain", &domain]);
    let pid = common::wait_for_process(&domain, "recorder");
    // Running, not only started: on a loaded machine the gap is seconds.
    common::wait_until_running(&domain);
    std::thread::sleep(Duration::from_secs(2));
    // SAFETY: signalling a process this test started.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    let out = run.finish(Duration::from_secs(120));
    let log = text(&out);
    assert!(log.contains("the recorder did not finish"), "{log}");
    common::assert_no_processes_left(&domain);
    let record = dir.path("run.mcap");
    let out = Command::new("python3")
        .args(["-c", PYTHON_STATES])
        .arg(&record)
        .output()
        .expect("python3");
    assert!(out.status.success(), "{}", text(&out));
    let ticks: Vec<u64> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| l.parse().expect("a tick"))
        .collect();
    let rec = xcav_recorder::Recording::open(&record).expect("recording");
    assert!(rec.recovered.is_some());
    assert!(ticks.len() > 100, "{} states", ticks.len());
    assert_eq!(
        ticks.len(),
        rec.states.len(),
        "both readers see the same states"
    );
    assert!(ticks.iter().enumerate().all(|(i, t)| *t == i as u64));
}

/// The program `examples/rust-plant/stack.toml` starts, relative to the repository root.
const RUST_PLANT: &str = "target/release/xcav-example-plant";

#[test]
fn the_rust_plant_passes_the_conformance_kit_and_runs_its_stack() {
    let root = common::root();
    let stack = std::fs::read_to_string(root.join("examples/rust-plant/stack.toml")).unwrap();
    assert!(stack.contains(&format!("command = [\"{RUST_PLANT}\"]")));
    // The stack starts the program by that path: it must be the one built for this test.
    let built = PathBuf::from(env!("CARGO_BIN_EXE_xcav-example-plant"));
    assert_eq!(
        root.join(RUST_PLANT).canonicalize().ok(),
        built.canonicalize().ok(),
        "examples/rust-plant/stack.toml starts {RUST_PLANT}, and cargo built {}: run the tests \
         with --release and the default target directory",
        built.display()
    );
    // The README's facts about the machine are the constants of main.rs.
    let main = std::fs::read_to_string(root.join("examples/rust-plant/main.rs")).unwrap();
    let readme = std::fs::read_to_string(root.join("examples/rust-plant/README.md")).unwrap();
    let readme = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    for (code, doc) in [
        ("const DELAY_TICKS: usize = 4;", "a transport delay of 4 ticks"),
        (
            "const DEAD_BAND: [f64; N_CYLINDERS] = [9.0, 7.0, 11.0];",
            "a dead band (9 / 7 / 11 % for boom / arm / bucket)",
        ),
        ("const VALVE_TAU_S: f64 = 0.06;", "a first-order valve opening (60 ms)"),
        (
            "const MAX_SPEED: [[f64; 2]; N_CYLINDERS] = [[0.12, 0.09], [0.16, 0.16], [0.13, 0.13]];",
            "boom 0.12 m/s up, 0.09 m/s down; arm and bucket 0.16 and 0.13 m/s",
        ),
    ] {
        assert!(main.contains(code), "main.rs has no `{code}`");
        assert!(readme.contains(doc), "README.md has no `{doc}`");
    }

    // The kit with the example's stack as its README runs it: its period, its machine file and
    // its plant command, both clock modes.
    let out = run_xcav(
        &[
            "conformance",
            "examples/rust-plant/stack.toml",
            "--ticks",
            "300",
            "--barrier-timeout",
            "2",
        ],
        Duration::from_secs(600),
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains(&format!(
            "xcav conformance: {RUST_PLANT} (profile full, stack examples/rust-plant/stack.toml"
        )),
        "{log}"
    );
    assert!(log.contains("all 26 checks passed\n"), "{log}");

    // A short leveling run on its stack (5 s of lockstep), as its README runs it.
    let (log, rec, domain) = run_example_stack("examples/rust-plant/stack.toml", "ex_rust_plant");
    // The README's last line of the plant.
    assert!(readme.contains("`xcav-example-plant: 500 ticks; valves closed`"));
    assert!(
        log.contains("xcav-example-plant: 500 ticks; valves closed"),
        "{log}"
    );
    assert!(log.contains(" plant=0"), "{log}");
    // A healthy run: every command in time and valid, and the controllers moved the machine.
    let unhealthy = shm_types::FAULT_STALE_COMMANDS | shm_types::FAULT_BAD_COMMAND;
    assert!(rec.states.iter().all(|s| s.faults & unhealthy == 0));
    for c in 0..shm_types::N_CYLINDERS {
        let s: Vec<f64> = rec.states.iter().map(|s| s.s[c]).collect();
        let travel =
            s.iter().cloned().fold(f64::MIN, f64::max) - s.iter().cloned().fold(f64::MAX, f64::min);
        assert!(travel > 0.005, "cylinder {c} moved {travel} m");
    }
    common::assert_no_processes_left(&domain);
}
