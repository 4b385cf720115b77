//! Any start order: the launcher creates every service with the contract's settings before it
//! spawns anything. A foreign client (raw iceoryx2, as a C or Python client would be) that
//! created a service first with those settings joins the run; one that created it with
//! iceoryx2's defaults makes the launcher fail naming the service and the setting.

use crate::common;

use std::time::Duration;

use crate::common::{run_xcav, text, TempDir};
use iceoryx2::prelude::*;
use shm_types::qos::ServiceQos;
use shm_types::{PlantState, PLANT_STATE};

fn node(domain: &xcav_runtime::Domain) -> Node<ipc::Service> {
    NodeBuilder::new()
        .config(domain.config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("foreign node")
}

fn run_stack(dir: &TempDir, domain: &str) -> std::process::Output {
    let stack = common::leveling_stack(dir, "lockstep", 2.0);
    run_xcav(
        &[
            "run",
            stack.to_str().unwrap(),
            "--domain",
            domain,
            "--quiet",
        ],
        Duration::from_secs(120),
    )
}

#[test]
fn a_client_that_created_a_service_with_the_contract_settings_joins_the_run() {
    let dir = TempDir::new("order-ok");
    let name = common::domain("order_ok");
    let _gone = common::removed_on_drop(&name);
    let domain = xcav_runtime::Domain::new(&name).unwrap();
    let node = node(&domain);
    let q = ServiceQos::SINGLE;
    let service = node
        .service_builder(&PLANT_STATE.try_into().unwrap())
        .publish_subscribe::<PlantState>()
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .history_size(q.history_size)
        .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
        .enable_safe_overflow(q.safe_overflow)
        .create()
        .expect("created before the stack");
    let subscriber = service
        .subscriber_builder()
        .buffer_size(q.subscriber_max_buffer_size)
        .create()
        .unwrap();
    // Poll while the stack runs, as a monitoring client would.
    let stack = common::leveling_stack(&dir, "lockstep", 2.0);
    let mut launcher =
        common::Launcher::start(&["run", stack.to_str().unwrap(), "--domain", &name, "--quiet"]);
    let mut ticks = Vec::new();
    let started = std::time::Instant::now();
    loop {
        while let Ok(Some(s)) = subscriber.receive() {
            ticks.push(s.header.tick);
        }
        let finished = launcher
            .child
            .as_mut()
            .unwrap()
            .try_wait()
            .unwrap()
            .is_some();
        if finished || started.elapsed() > Duration::from_secs(120) {
            break;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    while let Ok(Some(s)) = subscriber.receive() {
        ticks.push(s.header.tick);
    }
    let out = launcher.finish(Duration::from_secs(5));
    assert!(out.status.success(), "the stack failed:\n{}", text(&out));
    // 2 s at 100 Hz; a buffer of 256 may overflow while lockstep races ahead, but the
    // states it kept arrive in order.
    assert!(ticks.len() >= 100, "received {} states", ticks.len());
    assert!(ticks.windows(2).all(|w| w[1] > w[0]), "in order");
    drop(service);
    drop(node);
    domain.remove_management_segment();
}

#[test]
fn a_client_that_created_a_service_with_other_settings_is_named() {
    let dir = TempDir::new("order-bad");
    let name = common::domain("order_bad");
    let domain = xcav_runtime::Domain::new(&name).unwrap();
    let node = node(&domain);
    // iceoryx2's defaults, as a client written without the contract's settings would have.
    let service = node
        .service_builder(&PLANT_STATE.try_into().unwrap())
        .publish_subscribe::<PlantState>()
        .create()
        .expect("created with defaults");
    let out = run_stack(&dir, &name);
    let log = text(&out);
    assert!(!out.status.success(), "the stack must refuse:\n{log}");
    assert!(
        log.contains(PLANT_STATE) && log.contains("another `max_subscribers` than the contract's"),
        "the error names the service and the setting:\n{log}"
    );
    common::assert_no_processes_left(&name);
    drop(service);
    drop(node);
    domain.remove_management_segment();
}
