//! `xcav-bridge`: a stack's topics on another host, over Zenoh on loopback TCP; two iceoryx2
//! domains stand in for the two hosts, each with its bridge.

use std::path::PathBuf;
use std::time::Duration;

use crate::common::{self, run_xcav, text, Launcher, Spawned, TempDir};
use xcav_recorder::Recording;

/// The bridge binary, built beside `xcav` by `cargo test --workspace` / `cargo build --release`.
fn bridge_exe() -> PathBuf {
    let p = std::path::Path::new(common::xcav()).with_file_name("xcav-bridge");
    assert!(
        p.is_file(),
        "{} is missing: build it with `cargo build --release -p xcav-bridge` (the workspace's \
         `cargo test --workspace --release` does)",
        p.display()
    );
    p
}

/// A loopback port nothing listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// A bridge file of `configs/bridge/`, with this test's namespace and port.
fn shipped_bridge_file(dir: &TempDir, name: &str, port: u16) -> PathBuf {
    let text = std::fs::read_to_string(common::root().join("configs/bridge").join(name))
        .expect("shipped bridge file");
    let text = text
        .replace(
            "\"excavator-1\"",
            &format!("\"e2e-{}\"", std::process::id()),
        )
        .replace("127.0.0.1:7447", &format!("127.0.0.1:{port}"));
    let path = dir.path(name);
    std::fs::write(&path, text).expect("bridge file");
    path
}

/// Adds a `[[process]]` running the bridge with `config` to a stack file.
fn with_bridge(stack: &std::path::Path, config: &std::path::Path) {
    let mut text = std::fs::read_to_string(stack).expect("stack");
    text.push_str(&format!(
        "\n[[process]]\nname = \"bridge\"\ncommand = [\"{{bin}}/xcav-bridge\", {:?}]\nlockstep = false\n",
        config.display().to_string()
    ));
    std::fs::write(stack, text).expect("stack");
}

#[test]
fn a_monitor_on_another_host_sees_every_state() {
    let _turn = crate::common::realtime_turn();
    let bridge = bridge_exe();
    let dir = TempDir::new("bridge-monitor");
    let (machine, office) = (common::domain("brm_a"), common::domain("brm_b"));
    let _office_gone = common::removed_on_drop(&office);
    let port = free_port();
    // The office listens; the machine's bridge connects to it (and retries until it can).
    let office_cfg = shipped_bridge_file(&dir, "monitor-office.toml", port);
    let machine_cfg = shipped_bridge_file(&dir, "monitor-machine.toml", port);
    let stack = common::leveling_stack(&dir, "realtime", 10.0);
    with_bridge(&stack, &machine_cfg);
    let stack_s = stack.to_str().unwrap();

    let office_mcap = dir.path("office.mcap");
    let office_recorder = Spawned::start(
        std::path::Path::new(common::xcav()),
        &["recorder", "--out", office_mcap.to_str().unwrap()],
        &[("XCAV_DOMAIN", &office), ("XCAV_STACK", stack_s)],
    );
    let launcher = Launcher::start(&["run", stack_s, "--domain", &machine, "--quiet"]);

    // The office comes up only once the machine's stack runs (a monitor that is down does not
    // hold the machine up): every process's READY was sent while nobody on the network
    // listened, and must still reach it.
    common::wait_until_running(&machine);
    // Well after each process handed its history to the machine's bridge (at its first tick).
    std::thread::sleep(Duration::from_secs(1));
    let quick = Duration::from_secs(30);
    let office_bridge = Spawned::start(
        &bridge,
        &[office_cfg.to_str().unwrap()],
        &[("XCAV_DOMAIN", &office)],
    );

    // The tools see the bridged state in the office's domain while the stack runs.
    common::wait_for("the bridged state in the office", quick, || {
        let out = run_xcav(&["topics", "--domain", &office, "--json"], quick);
        String::from_utf8_lossy(&out.stdout).contains("\"xcav/plant/state\"")
    });
    let out = run_xcav(
        &[
            "echo",
            "xcav/plant/state",
            "--domain",
            &office,
            "--count",
            "3",
        ],
        quick,
    );
    assert!(out.status.success(), "{}", text(&out));
    let rate = common::hz_rate("xcav/plant/state", &office);
    assert!((90.0..=110.0).contains(&rate), "bridged state at {rate} Hz");

    let out = launcher.finish(Duration::from_secs(90));
    assert!(out.status.success(), "{}", text(&out));
    let rec = office_recorder.stop(Duration::from_secs(10));
    assert!(rec.status.success(), "{}", text(&rec));
    let out = office_bridge.stop(Duration::from_secs(10));
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("route summary"), "{}", text(&out));

    let here = Recording::open(&dir.path("run.mcap")).expect("the machine's recording");
    let there = Recording::open(&office_mcap).expect("the office's recording");
    assert!(here.states.len() >= 950, "{} states", here.states.len());
    // Every state from the office's first on, unchanged: sequence, stamps and values the
    // plant's (a state is per tick: what was published before anyone listened is gone).
    let first = there.states.first().expect("bridged states").header.seq;
    let sent: Vec<_> = here
        .states
        .iter()
        .filter(|s| s.header.seq >= first)
        .collect();
    let got: Vec<_> = there.states.iter().collect();
    let missing: Vec<u64> = sent
        .iter()
        .filter(|s| !got.contains(s))
        .map(|s| s.header.tick)
        .collect();
    assert!(
        missing.is_empty(),
        "states the office missed: ticks {missing:?} of {} from seq {first}",
        sent.len()
    );
    assert_eq!(got, sent);
    assert!(
        sent.len() >= 300,
        "the office joined late: {} states",
        sent.len()
    );
    // The life cycle is held until someone listens: every STARTING and READY of the machine's
    // processes (but its bridge's own) reaches the office, in order, though the office came
    // up after the run began (a resend repeats only each role's last report).
    let start_of = |r: &Recording| -> Vec<shm_types::Status> {
        r.statuses
            .iter()
            .filter(|s| s.state != shm_types::STATE_DONE && s.role.as_str() != "bridge")
            .copied()
            .collect()
    };
    let (sent, got) = (start_of(&here), start_of(&there));
    assert_eq!(sent.len(), 2 * common::DEFAULT_PROCESSES.len(), "{sent:?}");
    for s in &sent {
        assert!(
            got.contains(s),
            "{} {} did not reach the office: {got:?}",
            s.role.as_str(),
            s.state
        );
    }
}

/// Removes the `[[process]]` named `name` from a stack file.
fn without_process(stack: &std::path::Path, name: &str) {
    let text = std::fs::read_to_string(stack).expect("stack");
    let mut parts = text.split("\n[[process]]\n");
    let mut out = parts.next().unwrap_or_default().to_string();
    let mut removed = 0;
    for p in parts {
        if p.starts_with(&format!("name = \"{name}\"\n")) {
            removed += 1;
        } else {
            out.push_str("\n[[process]]\n");
            out.push_str(p);
        }
    }
    assert_eq!(removed, 1, "{name} in {}", stack.display());
    std::fs::write(stack, out).expect("stack");
}

/// `xcav report --json` of a recording.
fn report(mcap: &std::path::Path) -> serde_json::Value {
    let out = run_xcav(
        &["report", mcap.to_str().unwrap(), "--json"],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", text(&out));
    serde_json::from_slice(&out.stdout).expect("report JSON")
}

/// The learner on another host: the machine's stack without its learner and with the
/// machine's bridge (not started), and on the learner's host its bridge and `xcav learner`.
struct RemoteLearner {
    /// The learner host's domain, removed once its processes are gone (bind it first).
    host_gone: xcav_runtime::RemovedOnDrop,
    dir: TempDir,
    /// The machine's domain.
    machine: String,
    /// The machine's stack file.
    stack: PathBuf,
    /// The learner host's environment (its domain, the stack file).
    host_env: [(&'static str, String); 2],
    host_bridge: Spawned,
    learner: Spawned,
}

impl RemoteLearner {
    /// Domains `<tag>_m` (machine) and `<tag>_l` (learner host), a `run_s` realtime run.
    fn start(tag: &str, run_s: f64) -> Self {
        let dir = TempDir::new(&format!("bridge-{tag}"));
        let machine = common::domain(&format!("{tag}_m"));
        let host = common::domain(&format!("{tag}_l"));
        let host_gone = common::removed_on_drop(&host);
        let port = free_port();
        let host_cfg = shipped_bridge_file(&dir, "learner-host.toml", port);
        let machine_cfg = shipped_bridge_file(&dir, "learner-machine.toml", port);
        let stack = common::leveling_stack(&dir, "realtime", run_s);
        without_process(&stack, "learner");
        with_bridge(&stack, &machine_cfg);
        let host_env = [
            ("XCAV_DOMAIN", host),
            ("XCAV_STACK", stack.display().to_string()),
        ];
        let env: Vec<(&str, &str)> = host_env.iter().map(|(k, v)| (*k, v.as_str())).collect();
        let host_bridge = Spawned::start(&bridge_exe(), &[host_cfg.to_str().unwrap()], &env);
        let xcav = std::path::Path::new(common::xcav());
        let learner = Spawned::start(xcav, &["learner"], &env);
        Self {
            host_gone,
            dir,
            machine,
            stack,
            host_env,
            host_bridge,
            learner,
        }
    }
}

#[test]
fn the_learner_on_another_host_adapts_the_machines_controllers() {
    const RUN_S: f64 = 15.0;
    let xcav = std::path::Path::new(common::xcav());
    // The same run with the learner in the stack, for the comparison: in lockstep, which
    // needs no turn and no clock (it differs from a realtime run by its timing alone, as the
    // bridged run does). Measured, remote against this reference over two runs: height RMSE
    // 0.03 and 0.13 cm apart, max 0.30 and 0.50 cm.
    let local_dir = TempDir::new("bridge-learner-local");
    let local = common::leveling_stack(&local_dir, "lockstep", RUN_S);
    let out = run_xcav(
        &[
            "run",
            local.to_str().unwrap(),
            "--domain",
            &common::domain("brl_ref"),
            "--quiet",
        ],
        Duration::from_secs(90),
    );
    assert!(out.status.success(), "{}", text(&out));

    let _turn = crate::common::realtime_turn();
    let RemoteLearner {
        host_gone: _host_gone,
        dir,
        machine,
        stack,
        host_env,
        host_bridge,
        learner,
    } = RemoteLearner::start("brl", RUN_S);
    let host_env: Vec<(&str, &str)> = host_env.iter().map(|(k, v)| (*k, v.as_str())).collect();
    let host_mcap = dir.path("host.mcap");
    let host_recorder = Spawned::start(
        xcav,
        &["recorder", "--out", host_mcap.to_str().unwrap()],
        &host_env,
    );
    let out = run_xcav(
        &[
            "run",
            stack.to_str().unwrap(),
            "--domain",
            &machine,
            "--quiet",
        ],
        Duration::from_secs(90),
    );
    assert!(out.status.success(), "{}", text(&out));
    for p in [learner, host_recorder, host_bridge] {
        let what = p.what.clone();
        let out = p.stop(Duration::from_secs(10));
        assert!(out.status.success(), "{what}: {}", text(&out));
    }

    let here = Recording::open(&dir.path("run.mcap")).expect("the machine's recording");
    let there = Recording::open(&host_mcap).expect("the learner host's recording");
    for c in 0..shm_types::N_CYLINDERS {
        let (got, sent) = (&here.weights[c], &there.weights[c]);
        assert!(!got.is_empty(), "cylinder {c}: no weights came back");
        // Every version the learner published while the machine ran, unchanged; at most the
        // last couple, sent after the machine's recorder stopped, are not in its recording.
        assert_eq!(got[..], sent[..got.len()], "cylinder {c}");
        assert!(
            sent.len() - got.len() <= 2,
            "cylinder {c}: {} sent, {} came back",
            sent.len(),
            got.len()
        );
        // And the controller computed its commands with them.
        let applied = here.commands[c].iter().map(|m| m.weights_version).max();
        assert!(
            applied >= got.first().map(|w| w.version),
            "cylinder {c}: applied {applied:?}"
        );
    }
    // The run's results match the run with a local learner.
    let (a, b) = (
        report(&local_dir.path("run.mcap")),
        report(&dir.path("run.mcap")),
    );
    eprintln!(
        "local learner: {}\nremote learner: {}",
        a["height_error"], b["height_error"]
    );
    for c in shm_types::CYLINDER_NAMES {
        eprintln!(
            "{c}: speed tracking local {} remote {}",
            a["cylinders"][c]["speed_tracking_rmse_percent"],
            b["cylinders"][c]["speed_tracking_rmse_percent"]
        );
    }
    let f = |v: &serde_json::Value, k: &str| v["height_error"][k].as_f64().expect(k);
    assert!(
        (f(&a, "rmse_cm") - f(&b, "rmse_cm")).abs() < 0.3,
        "height RMSE"
    );
    assert!(
        (f(&a, "max_abs_cm") - f(&b, "max_abs_cm")).abs() < 1.0,
        "max height error"
    );
}

/// The learner's host going away mid-run (its bridge killed): the machine runs to its end on
/// the weights it last received, never falling back, and its bridge says the other left.
#[test]
fn the_learner_host_dying_leaves_the_controllers_on_their_last_weights() {
    let _turn = crate::common::realtime_turn();
    const RUN_S: f64 = 9.0;
    let RemoteLearner {
        host_gone: _host_gone,
        dir,
        machine,
        stack,
        host_bridge,
        learner,
        ..
    } = RemoteLearner::start("brd", RUN_S);
    let launcher = Launcher::start(&["run", stack.to_str().unwrap(), "--domain", &machine]);
    // Once every cylinder has its first learned weights on the machine, the host dies.
    for c in 0..shm_types::N_CYLINDERS {
        let topic = shm_types::weights_service(c);
        common::wait_for(&topic, Duration::from_secs(40), || {
            let out = run_xcav(
                &[
                    "echo",
                    &topic,
                    "--domain",
                    &machine,
                    "--count",
                    "1",
                    "--timeout",
                    "1",
                ],
                Duration::from_secs(30),
            );
            out.status.success()
        });
    }
    drop(host_bridge); // SIGKILL
    let out = launcher.finish(Duration::from_secs(90));
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("a bridge left"), "{log}");
    let out = learner.stop(Duration::from_secs(10));
    assert!(out.status.success(), "learner: {}", text(&out));

    let rec = Recording::open(&dir.path("run.mcap")).expect("the machine's recording");
    for c in 0..shm_types::N_CYLINDERS {
        let last = rec.weights[c].last().expect("weights came").version;
        let commands = &rec.commands[c];
        let first_on_last = commands
            .iter()
            .position(|m| m.weights_version == last)
            .unwrap_or_else(|| panic!("cylinder {c}: version {last} never applied"));
        // From then on, to the end of the run, the last weights: no fallback to golden.
        assert!(
            commands[first_on_last..]
                .iter()
                .all(|m| m.weights_version == last),
            "cylinder {c}: left version {last}"
        );
        let on_last = commands.len() - first_on_last;
        eprintln!("cylinder {c}: version {last} for the last {on_last} commands");
        assert!(
            on_last >= 200,
            "cylinder {c}: {on_last} commands on version {last}"
        );
    }
    // The local loop ran on: a stale tick is 50 ms without a command (the plant's 5-tick
    // limit), which this VM's timer stalls cause with or without bridges (docs/latency.md);
    // measured here 2 of 1200 ticks beside another stack's test, 0 alone.
    let stale = stale_ticks(&rec);
    assert!(
        stale.len() * 100 <= rec.states.len(),
        "stale commands at ticks {stale:?}"
    );
}

/// The ticks whose state reports stale commands (the plant holding its safe state).
fn stale_ticks(rec: &Recording) -> Vec<u64> {
    rec.states
        .iter()
        .filter(|s| s.faults & shm_types::FAULT_STALE_COMMANDS != 0)
        .map(|s| s.header.tick)
        .collect()
}

/// Makes the stack's plant process the bridge with `config` (standing in for a remote plant),
/// keeping the entry's wait and realtime settings for the remote plant, which reads them.
fn plant_is_bridge(stack: &std::path::Path, config: &std::path::Path) {
    let text = std::fs::read_to_string(stack).expect("stack");
    let old = "command = [\"{xcav}\", \"plant-sim\"]";
    assert!(text.contains(old), "the default plant entry");
    let text = text.replace(
        old,
        &format!(
            "command = [\"{{bin}}/xcav-bridge\", {:?}]",
            config.display().to_string()
        ),
    );
    std::fs::write(stack, text).expect("stack");
}

#[test]
fn the_plant_on_another_host_runs_the_stack_in_realtime_without_stale_commands() {
    let _turn = crate::common::realtime_turn();
    const RUN_S: f64 = 8.0;
    let bridge = bridge_exe();
    let xcav = std::path::Path::new(common::xcav());
    let dir = TempDir::new("bridge-plant");
    let (stack_dom, plant_dom) = (common::domain("brp_s"), common::domain("brp_p"));
    let _host_gone = common::removed_on_drop(&plant_dom);
    let port = free_port();
    let host_cfg = shipped_bridge_file(&dir, "plant-host.toml", port);
    let stack_cfg = shipped_bridge_file(&dir, "plant-stack.toml", port);
    let stack = common::leveling_stack(&dir, "realtime", RUN_S);
    plant_is_bridge(&stack, &stack_cfg);
    let stack_s = stack.to_str().unwrap();
    // The plant's host: its bridge and the simulator as the machine's plant (its realtime
    // settings from the stack's `plant` entry).
    let host_env = [
        ("XCAV_DOMAIN", plant_dom.as_str()),
        ("XCAV_STACK", stack_s),
        ("XCAV_PROCESS", "plant"),
    ];
    let host_bridge = Spawned::start(&bridge, &[host_cfg.to_str().unwrap()], &host_env[..2]);
    let plant = Spawned::start(xcav, &["plant-sim"], &host_env);
    let out = run_xcav(
        &["run", stack_s, "--domain", &stack_dom],
        Duration::from_secs(90),
    );
    assert!(out.status.success(), "{}", text(&out));
    let summary = text(&out);
    eprintln!("{summary}");
    let plant_out = plant.stop(Duration::from_secs(10));
    assert!(plant_out.status.success(), "plant: {}", text(&plant_out));
    let out = host_bridge.stop(Duration::from_secs(10));
    assert!(out.status.success(), "{}", text(&out));

    let rec = Recording::open(&dir.path("run.mcap")).expect("the stack's recording");
    let expected = (RUN_S * 100.0) as usize;
    assert!(
        rec.states.len() + 5 >= expected,
        "{} of {expected} states crossed",
        rec.states.len()
    );
    // The first commands: each controller's first tick used to map and lock the learner's
    // 17 MiB weights segment (18 ms, the three in a row on their shared CPU), so tick 0's
    // commands came 24–67 ms after its state and the plant went stale at tick 6 in 4 of 6
    // runs. With the weights' 1 MiB segment (contract v5): 2.8–6.9 ms, 0 stale in 8 of 8.
    let state0 = rec
        .states
        .iter()
        .find(|s| s.header.tick == 0)
        .expect("tick 0");
    for c in 0..shm_types::N_CYLINDERS {
        let first = rec.commands[c]
            .iter()
            .find(|m| m.header.tick == 0)
            .expect("tick 0's command");
        let after_ms = first.header.t_pub_ns.saturating_sub(state0.header.t_pub_ns) as f64 / 1e6;
        eprintln!("cylinder {c}: tick 0's command {after_ms:.1} ms after its state");
        assert!(after_ms < 20.0, "cylinder {c}: {after_ms:.1} ms");
    }
    let stale = stale_ticks(&rec);
    assert!(
        stale.is_empty(),
        "states with stale commands: ticks {stale:?}"
    );
    for c in 0..shm_types::N_CYLINDERS {
        assert!(rec.commands[c].len() + 5 >= expected, "cylinder {c}");
    }
    let r = report(&dir.path("run.mcap"));
    // Late commands, measured with both bridges at SCHED_FIFO 95 (the shipped plant files):
    // 4, 5 and 4 of 800 alone; at 70, 2 and 7 alone, 0 and 5 beside two lockstep tests.
    // Time-shared bridges had 59 beside one lockstep test, 95 beside another realtime stack.
    let late = r["late_commands"].as_u64().unwrap();
    assert!(
        late as f64 <= 0.03 * rec.states.len() as f64,
        "{late} late commands of {}",
        rec.states.len()
    );
    // `xcav latency` shows the bridged hops: a state crosses to the controllers, a command back
    // to the plant, each over both bridges. The bridges keep the publisher's stamps, so each
    // hop is a Zenoh crossing (~150 µs idle on loopback, `xcav bench ipc`) and not the last
    // local iceoryx2 hop (~10–20 µs), which a restamping bridge would report.
    let out = run_xcav(
        &["latency", dir.path("run.mcap").to_str().unwrap(), "--json"],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", text(&out));
    let hops: serde_json::Value = serde_json::from_slice(&out.stdout).expect("latency JSON");
    for hop in [
        "state → ctrl-boom received",
        "command boom → plant received",
    ] {
        let row = hops["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["hop"] == hop)
            .unwrap_or_else(|| panic!("no `{hop}` row"));
        eprintln!("bridged: {row}");
        let (n, p50) = (row["n"].as_u64().unwrap(), row["p50_us"].as_f64().unwrap());
        assert!(n as f64 >= 0.9 * rec.states.len() as f64, "{hop}: n {n}");
        assert!((50.0..5000.0).contains(&p50), "{hop}: p50 {p50} µs");
    }
}

/// Two network namespaces joined by a veth pair: two hosts on this machine, whose link the
/// test can cut (`ip link set … down`). Removed (with the pair) when dropped.
struct TwoHosts {
    names: [String; 2],
    /// The stack host's end of the link.
    link: String,
}

/// The addresses of the two hosts.
const HOST_A: &str = "10.231.7.1";
const HOST_B: &str = "10.231.7.2";

fn ip(args: &[&str]) {
    let out = std::process::Command::new("ip")
        .args(args)
        .output()
        .expect("run ip (iproute2)");
    assert!(
        out.status.success(),
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

impl TwoHosts {
    fn new() -> Self {
        let pid = std::process::id();
        let names = [format!("xcav{pid}a"), format!("xcav{pid}b")];
        let (va, vb) = (format!("xv{pid}a"), format!("xv{pid}b"));
        let hosts = Self {
            names: names.clone(),
            link: va.clone(),
        };
        for n in &names {
            ip(&["netns", "add", n]);
        }
        ip(&[
            "link", "add", &va, "netns", &names[0], "type", "veth", "peer", "name", &vb, "netns",
            &names[1],
        ]);
        for (n, v, addr) in [(&names[0], &va, HOST_A), (&names[1], &vb, HOST_B)] {
            ip(&["-n", n, "addr", "add", &format!("{addr}/30"), "dev", v]);
            ip(&["-n", n, "link", "set", v, "up"]);
            ip(&["-n", n, "link", "set", "lo", "up"]);
        }
        hosts
    }

    /// Cuts (or restores) the link between the hosts.
    fn link(&self, up: bool) {
        ip(&[
            "-n",
            &self.names[0],
            "link",
            "set",
            &self.link,
            if up { "up" } else { "down" },
        ]);
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = std::process::Command::new("ip")
                .args(["netns", "del", n])
                .output();
        }
    }
}

#[test]
fn a_dropped_link_makes_the_remote_plant_safe_and_the_bridges_reconnect() {
    let _turn = crate::common::realtime_turn();
    const RUN_S: f64 = 14.0;
    let bridge = bridge_exe();
    let xcav = common::xcav();
    let hosts = TwoHosts::new();
    let dir = TempDir::new("bridge-link");
    let (stack_dom, plant_dom) = (common::domain("brk_s"), common::domain("brk_p"));
    let _host_gone = common::removed_on_drop(&plant_dom);
    // A short lease, through Zenoh's own configuration file: a dead link is noticed in a
    // second instead of ten.
    std::fs::write(
        dir.path("lease.json5"),
        "{ transport: { link: { tx: { lease: 1000, keep_alive: 4 } } } }\n",
    )
    .unwrap();
    let host_cfg = shipped_bridge_file(&dir, "plant-host.toml", 7447);
    let stack_cfg = shipped_bridge_file(&dir, "plant-stack.toml", 7447);
    for cfg in [&host_cfg, &stack_cfg] {
        // The plant's host listens on its address, the stack connects to it.
        let text = std::fs::read_to_string(cfg)
            .unwrap()
            .replace("[zenoh]\n", "[zenoh]\nconfig = \"lease.json5\"\n")
            .replace("127.0.0.1:7447", &format!("{HOST_B}:7447"));
        std::fs::write(cfg, text).unwrap();
    }
    let stack = common::leveling_stack(&dir, "realtime", RUN_S);
    plant_is_bridge(&stack, &stack_cfg);
    // The stack waits out the cut instead of calling the silent plant hung.
    let patched = std::fs::read_to_string(&stack)
        .unwrap()
        .replace("[run]\n", "[run]\nhang_timeout_s = 30.0\n");
    std::fs::write(&stack, patched).unwrap();
    let stack_s = stack.to_str().unwrap();

    let in_ns = |ns: &str, program: &str, args: &[&str]| -> Vec<String> {
        ["netns", "exec", ns, program]
            .iter()
            .map(|s| s.to_string())
            .chain(args.iter().map(|s| s.to_string()))
            .collect()
    };
    let ipbin = std::path::Path::new("/usr/sbin/ip");
    let host_env = [
        ("XCAV_DOMAIN", plant_dom.as_str()),
        ("XCAV_STACK", stack_s),
        ("XCAV_PROCESS", "plant"),
    ];
    fn strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    let a = in_ns(
        &hosts.names[1],
        bridge.to_str().unwrap(),
        &[host_cfg.to_str().unwrap()],
    );
    let host_bridge = Spawned::start(ipbin, &strs(&a), &host_env[..2]);
    let a = in_ns(&hosts.names[1], xcav, &["plant-sim"]);
    let plant = Spawned::start(ipbin, &strs(&a), &host_env);
    let host_mcap = dir.path("plant-host.mcap");
    let a = in_ns(
        &hosts.names[1],
        xcav,
        &["recorder", "--out", host_mcap.to_str().unwrap()],
    );
    let host_recorder = Spawned::start(ipbin, &strs(&a), &host_env[..2]);
    let a = in_ns(
        &hosts.names[0],
        xcav,
        &["run", stack_s, "--domain", &stack_dom],
    );
    let launcher = Spawned::start(ipbin, &strs(&a), &[]);

    // Cut the link while the plant runs, for longer than the lease, then restore it.
    common::wait_for("the remote plant to run", Duration::from_secs(30), || {
        let out = run_xcav(
            &[
                "echo",
                "xcav/plant/state",
                "--domain",
                &plant_dom,
                "--count",
                "1",
            ],
            Duration::from_secs(30),
        );
        String::from_utf8_lossy(&out.stdout).contains("\"tick\"")
    });
    std::thread::sleep(Duration::from_secs(3));
    hosts.link(false);
    std::thread::sleep(Duration::from_secs(3));
    hosts.link(true);

    let mut launcher = launcher;
    let child = launcher.child.as_mut().unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().ok().flatten().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the stack did not finish"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = launcher.child.take().unwrap().wait_with_output().unwrap();
    let stack_log = text(&out);
    assert!(out.status.success(), "{stack_log}");
    let plant_out = plant.stop(Duration::from_secs(10));
    assert!(plant_out.status.success(), "plant: {}", text(&plant_out));
    let rec_out = host_recorder.stop(Duration::from_secs(10));
    assert!(rec_out.status.success(), "{}", text(&rec_out));
    let bridge_log = text(&host_bridge.stop(Duration::from_secs(10)));

    // The bridges saw the other leave and come back.
    for (who, log) in [("stack", &stack_log), ("plant host", &bridge_log)] {
        assert!(log.contains("a bridge left"), "{who}: {log}");
        assert!(log.matches("a bridge joined").count() >= 2, "{who}: {log}");
    }
    // The plant never stalled, held its safe state while no commands came, and was commanded
    // again after the link came back.
    let rec = Recording::open(&host_mcap).expect("the plant host's recording");
    let ticks: Vec<u64> = rec.states.iter().map(|s| s.header.tick).collect();
    assert!(
        ticks.windows(2).all(|w| w[1] == w[0] + 1),
        "the plant's ticks have gaps"
    );
    let stale = stale_ticks(&rec);
    eprintln!(
        "stale ticks: {} from {:?} to {:?}",
        stale.len(),
        stale.first(),
        stale.last()
    );
    assert!(
        stale.len() >= 200,
        "{} ticks in the safe state over a 3 s cut",
        stale.len()
    );
    let last_stale = *stale.last().unwrap();
    let last = *ticks.last().unwrap();
    assert!(
        last > last_stale + 100,
        "commanded again after the cut: last stale {last_stale}, last {last}"
    );
}

/// Zenoh's user-password authentication, set in its own file: the office lets in only a bridge
/// that knows a password of its dictionary.
#[test]
fn a_bridge_without_the_password_is_not_let_in() {
    let dir = TempDir::new("bridge-auth");
    std::fs::write(
        dir.path("users.txt"),
        "machine:machine-secret\noffice:office-secret\n",
    )
    .unwrap();
    let auth = |user: &str, password: &str| {
        format!(
            "{{ transport: {{ auth: {{ usrpwd: {{ user: \"{user}\", password: \"{password}\", \
             dictionary_file: \"{}\" }} }} }} }}\n",
            dir.path("users.txt").display()
        )
    };
    std::fs::write(dir.path("office.json5"), auth("office", "office-secret")).unwrap();
    // Run the machine twice: with a wrong password, then with its own.
    for (attempt, password, let_in) in [(0, "guessed", false), (1, "machine-secret", true)] {
        std::fs::write(dir.path("machine.json5"), auth("machine", password)).unwrap();
        let (there, here) = monitor_states(&dir, &format!("bra{attempt}"), |text, _| text);
        if let_in {
            assert_eq!(there, here, "with the password");
        } else {
            assert_eq!(there, 0, "a wrong password let states in");
        }
    }
}

/// One monitor deployment (`monitor-machine.toml` in a time-shared stack on the realtime
/// clock, `monitor-office.toml` with a recorder in another domain) over a fresh port, each bridge with its Zenoh file
/// (`machine.json5`, `office.json5` in `dir`) and its shipped file edited by `edit(text,
/// port)`; domains tagged `tag`. Returns the states the office recorded and those the machine
/// recorded.
fn monitor_states(
    dir: &TempDir,
    tag: &str,
    edit: impl Fn(String, u16) -> String,
) -> (usize, usize) {
    let bridge = bridge_exe();
    let port = free_port();
    let (machine, office) = (
        common::domain(&format!("{tag}m")),
        common::domain(&format!("{tag}o")),
    );
    let _office_gone = common::removed_on_drop(&office);
    let configured = |name: &str, file: &str| {
        let cfg = shipped_bridge_file(dir, name, port);
        let text = std::fs::read_to_string(&cfg)
            .unwrap()
            .replace("[zenoh]\n", &format!("[zenoh]\nconfig = \"{file}\"\n"));
        std::fs::write(&cfg, edit(text, port)).unwrap();
        cfg
    };
    let office_cfg = configured("monitor-office.toml", "office.json5");
    let machine_cfg = configured("monitor-machine.toml", "machine.json5");
    // On the realtime clock, time-shared: who is let in is under test, not scheduling.
    let stack = common::time_shared_stack(dir, 3.0);
    with_bridge(&stack, &machine_cfg);
    let office_bridge = Spawned::start(
        &bridge,
        &[office_cfg.to_str().unwrap()],
        &[("XCAV_DOMAIN", &office)],
    );
    let office_mcap = dir.path(&format!("office-{tag}.mcap"));
    let recorder = Spawned::start(
        std::path::Path::new(common::xcav()),
        &["recorder", "--out", office_mcap.to_str().unwrap()],
        &[
            ("XCAV_DOMAIN", &office),
            ("XCAV_STACK", stack.to_str().unwrap()),
        ],
    );
    let out = run_xcav(
        &[
            "run",
            stack.to_str().unwrap(),
            "--domain",
            &machine,
            "--quiet",
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", text(&out));
    let rec = recorder.stop(Duration::from_secs(10));
    assert!(rec.status.success(), "{}", text(&rec));
    drop(office_bridge);
    let there = Recording::open(&office_mcap).expect("the office's recording");
    let here = Recording::open(&dir.path("run.mcap")).expect("the machine's recording");
    (there.states.len(), here.states.len())
}

/// Creates a CA and, signed by it, a certificate for `localhost` named `name` (`name.pem`,
/// `name.key` in `dir`); `ca` names the CA's files.
fn certificate(dir: &TempDir, ca: &str, name: &str) {
    let openssl = |args: &[&str]| {
        let out = std::process::Command::new("openssl")
            .args(args)
            .current_dir(dir.path("."))
            .output()
            .expect("openssl");
        assert!(out.status.success(), "openssl {args:?}: {}", text(&out));
    };
    if !dir.path(&format!("{ca}.pem")).exists() {
        openssl(&[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "1",
            "-subj",
            &format!("/CN={ca}"),
            "-keyout",
            &format!("{ca}.key"),
            "-out",
            &format!("{ca}.pem"),
        ]);
    }
    let ext = dir.path(&format!("{name}.ext"));
    std::fs::write(&ext, "subjectAltName=DNS:localhost,IP:127.0.0.1\n").unwrap();
    openssl(&[
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-subj",
        &format!("/CN={name}"),
        "-keyout",
        &format!("{name}.key"),
        "-out",
        &format!("{name}.csr"),
    ]);
    openssl(&[
        "x509",
        "-req",
        "-in",
        &format!("{name}.csr"),
        "-CA",
        &format!("{ca}.pem"),
        "-CAkey",
        &format!("{ca}.key"),
        "-CAcreateserial",
        "-days",
        "1",
        "-extfile",
        ext.to_str().unwrap(),
        "-out",
        &format!("{name}.pem"),
    ]);
}

/// Zenoh's mutual TLS, set in its own file: the office lets in only a bridge whose certificate
/// its CA signed. Needs the bridge built with TLS (`cargo build --release -p xcav-bridge
/// --features tls`, about 3.5 min more on 2 cores, so not in CI's build); run with
/// `cargo test --release --test e2e -- --ignored bridge::mutual_tls`.
#[test]
#[ignore = "needs xcav-bridge built with `--features tls` (rustls: a longer build than CI's)"]
fn mutual_tls_lets_in_only_a_bridge_the_ca_signed() {
    let dir = TempDir::new("bridge-tls");
    certificate(&dir, "ca", "office");
    certificate(&dir, "ca", "machine");
    // A certificate of another CA: a bridge that is not the machine's.
    certificate(&dir, "stranger-ca", "stranger");
    let tls = |name: &str, ca: &str| {
        let p = |f: String| dir.path(&f).display().to_string();
        format!(
            "{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {:?}, \
             listen_private_key: {:?}, listen_certificate: {:?}, connect_private_key: {:?}, \
             connect_certificate: {:?}, enable_mtls: true }} }} }} }}\n",
            p(format!("{ca}.pem")),
            p(format!("{name}.key")),
            p(format!("{name}.pem")),
            p(format!("{name}.key")),
            p(format!("{name}.pem")),
        )
    };
    std::fs::write(dir.path("office.json5"), tls("office", "ca")).unwrap();
    for (attempt, who, ca, let_in) in [
        (0, "stranger", "stranger-ca", false),
        (1, "machine", "ca", true),
    ] {
        std::fs::write(dir.path("machine.json5"), tls(who, ca)).unwrap();
        let (there, here) = monitor_states(&dir, &format!("brt{attempt}"), |text, port| {
            let text = text.replace(
                &format!("tcp/127.0.0.1:{port}"),
                &format!("tls/localhost:{port}"),
            );
            assert!(text.contains("tls/localhost"), "{text}");
            text
        });
        if let_in {
            assert_eq!(there, here, "the CA's machine");
        } else {
            assert_eq!(there, 0, "another CA's certificate was let in");
        }
    }
}
