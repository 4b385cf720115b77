//! The introspection tools against a running realtime stack: `xcav domains`, `topics`, `echo`
//! and `hz` see what the stack publishes, from outside it; and the command line's grammar
//! (`--foxglove`, `xcav check`), which starts no stack.

use crate::common;

use std::time::Duration;

use crate::common::{run_xcav, text, Launcher, TempDir};
use shm_types::{Message, PlantState, PLANT_STATE};

fn json_lines(out: &std::process::Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l}: {e}")))
        .collect()
}

#[test]
fn domains_topics_echo_and_hz_see_a_running_stack() {
    let dir = TempDir::new("tools");
    let domain = common::domain("tools");
    // The tools join after the launcher's cleanup has run and leave the management segment.
    let _gone = common::removed_on_drop(&domain);
    // On the realtime clock, time-shared: the tools are under test, not scheduling.
    let stack = common::time_shared_stack(&dir, 8.0);
    let stack = stack.to_str().unwrap().to_string();
    let launcher = Launcher::start(&["run", &stack, "--domain", &domain, "--quiet"]);
    let quick = Duration::from_secs(30);

    // Wait until the stack runs: the plant publishes and its readers subscribe (the launcher
    // created the services before that; under load the readers join seconds after the plant
    // publishes).
    let topics = common::wait_until_running(&domain);
    // Every service of the contract, with its event service.
    for s in shm_types::qos::services() {
        for name in [s.name.clone(), s.event_service()] {
            assert!(
                topics.iter().any(|t| t["topic"] == name.as_str()),
                "{name} listed"
            );
        }
    }
    let state = topics.iter().find(|t| t["topic"] == PLANT_STATE).unwrap();
    assert_eq!(state["type"], PlantState::TYPE_NAME);
    assert_eq!(state["payload_size"], std::mem::size_of::<PlantState>());
    // Planner, three controllers, learner and recorder subscribe to the state
    // (`wait_until_running` fails after 30 s without them).

    let out = run_xcav(&["domains", "--json"], quick);
    assert!(out.status.success(), "{}", text(&out));
    let ours = json_lines(&out)
        .into_iter()
        .find(|d| d["domain"] == domain.as_str())
        .expect("our domain is listed");
    assert!(ours["live_nodes"].as_u64().unwrap() >= 7, "{ours}");

    let out = run_xcav(
        &["echo", PLANT_STATE, "--domain", &domain, "--count", "5"],
        quick,
    );
    assert!(out.status.success(), "{}", text(&out));
    let states: Vec<PlantState> = json_lines(&out)
        .into_iter()
        .map(|v| serde_json::from_value(v).expect("a PlantState"))
        .collect();
    assert_eq!(states.len(), 5);
    // The first is the history sample, the rest follow it without gaps.
    assert!(
        states
            .windows(2)
            .all(|w| w[1].header.tick == w[0].header.tick + 1),
        "{states:?}"
    );

    // Joining mid-run, a tool still sees every process's READY: each running process hands
    // its life cycle's history to new subscribers once a second (iceoryx2 delivers history
    // only when the publisher sends, and a running process reports nothing until it ends):
    // STARTING and READY of each.
    let count = (2 * common::DEFAULT_PROCESSES.len()).to_string();
    let out = run_xcav(
        &[
            "echo",
            shm_types::STATUS,
            "--domain",
            &domain,
            "--count",
            &count,
        ],
        quick,
    );
    assert!(out.status.success(), "{}", text(&out));
    let statuses: Vec<shm_types::Status> = json_lines(&out)
        .into_iter()
        .map(|v| serde_json::from_value(v).expect("a Status"))
        .collect();
    for role in common::DEFAULT_PROCESSES {
        assert!(
            statuses
                .iter()
                .any(|s| s.role.as_str() == role && s.state == shm_types::STATE_READY),
            "no READY of {role} mid-run: {statuses:?}"
        );
    }

    let rate = common::hz_rate(PLANT_STATE, &domain);
    // The plant ticks on absolute 10 ms deadlines; the average over a second stays near 100 Hz
    // even when a period runs late.
    assert!((80.0..120.0).contains(&rate), "{rate} Hz");

    let out = launcher.finish(Duration::from_secs(60));
    assert!(out.status.success(), "the stack failed:\n{}", text(&out));
    common::assert_no_processes_left(&domain);

    // Afterwards the domain has no live node, and the tools say so instead of creating services.
    let out = run_xcav(
        &["echo", PLANT_STATE, "--domain", &domain, "--timeout", "0.2"],
        quick,
    );
    assert!(!out.status.success());
}

#[test]
fn foxglove_without_an_equals_sign_leaves_the_stack_positional() {
    let dir = TempDir::new("foxglove-positional");
    let missing = dir.path("missing.toml");
    let out = run_xcav(
        &["run", "--foxglove", missing.to_str().unwrap()],
        Duration::from_secs(30),
    );
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    // The stack file is read (and found missing), not taken for an address.
    assert!(log.contains(&missing.display().to_string()), "{log}");
    assert!(!log.contains("--foxglove"), "{log}");
}

#[test]
fn check_prints_the_resolved_stack_or_names_the_file_and_field() {
    let dir = TempDir::new("check");
    let quick = Duration::from_secs(30);

    let out = run_xcav(&["check"], quick);
    assert!(out.status.success(), "{}", text(&out));
    let embedded: toml::Table = String::from_utf8_lossy(&out.stdout)
        .parse()
        .expect("the resolved stack is TOML");
    // Defaults the file leaves out are filled in.
    assert!(
        embedded["run"].get("ready_timeout_s").is_some(),
        "{embedded}"
    );

    let good = common::leveling_stack(&dir, "lockstep", 1.5);
    let out = run_xcav(&["check", good.to_str().unwrap()], quick);
    assert!(out.status.success(), "{}", text(&out));
    let resolved: toml::Table = String::from_utf8_lossy(&out.stdout).parse().unwrap();
    assert_eq!(resolved["run"]["clock"].as_str(), Some("lockstep"));
    assert_eq!(resolved["run"]["duration_s"].as_float(), Some(1.5));

    let original = std::fs::read_to_string(&good).unwrap();
    // A field the stack's own validation refuses, and a machine file only the run's preflight
    // opens: both are refused, naming the file and the field.
    for (from, to, field) in [
        ("period_ms = 10\n", "period_ms = 0.5\n", "run.period_ms"),
        ("xcav11.toml\"", "no-such-machine.toml\"", "plant.machine"),
    ] {
        assert!(original.contains(from), "{from}");
        let bad = dir.path("bad.toml");
        std::fs::write(&bad, original.replace(from, to)).unwrap();
        let out = run_xcav(&["check", bad.to_str().unwrap()], quick);
        let log = text(&out);
        assert!(!out.status.success(), "{log}");
        assert!(out.stdout.is_empty(), "nothing printed on failure: {log}");
        assert!(log.contains(&bad.display().to_string()), "{log}");
        assert!(log.contains(field), "{field}: {log}");
    }
}

#[test]
fn init_writes_defaults_that_check_and_refuses_to_overwrite_them() {
    let dir = TempDir::new("init");
    let target = dir.path("mine");
    let target = target.to_str().expect("utf8");
    let out = run_xcav(&["init", target], Duration::from_secs(30));
    assert!(out.status.success(), "{}", text(&out));
    let stack = format!("{target}/configs/leveling.toml");
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&stack),
        "{}",
        text(&out)
    );
    let out = run_xcav(&["check", &stack], Duration::from_secs(30));
    assert!(out.status.success(), "{}", text(&out));
    // The resolved stack reads its machine from the written folder.
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("{target}/configs/machines/")),
        "{}",
        text(&out)
    );
    let out = run_xcav(&["init", target], Duration::from_secs(30));
    assert!(!out.status.success());
    assert!(text(&out).contains("not overwriting"), "{}", text(&out));
}
