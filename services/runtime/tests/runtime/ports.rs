//! Ports inside one process, in a domain of their own.

use std::time::Duration;

use shm_types::{Command, Header, PlantState};
use xcav_runtime::{Domain, RemovedOnDrop, Runtime, ServiceQos, Shutdown};

/// The test's domain, its files removed when the test ends (declared before its ports).
fn domain(tag: &str) -> RemovedOnDrop {
    RemovedOnDrop(Domain::new(&format!("t{}_{tag}", std::process::id())).expect("valid domain"))
}

#[test]
fn messages_arrive_in_order_with_stamped_headers_and_losses_are_counted() {
    let d = domain("order");
    let rt = Runtime::with_shutdown(&d, "test", Shutdown::manual()).expect("node");
    let mut publ = rt
        .publisher::<PlantState>("xcav/plant/state", ServiceQos::SINGLE)
        .expect("pub");
    let mut sub = rt
        .subscriber::<PlantState>("xcav/plant/state", ServiceQos::SINGLE, 2)
        .expect("sub");
    for tick in 0..2 {
        publ.publish(PlantState {
            header: Header {
                tick,
                ..Header::default()
            },
            ..PlantState::default()
        })
        .expect("send");
    }
    let a = sub
        .recv_timeout(Duration::from_millis(100))
        .expect("recv")
        .expect("first");
    let b = sub.try_recv().expect("recv").expect("second");
    assert_eq!((a.header.tick, a.header.seq), (0, 0));
    assert_eq!((b.header.tick, b.header.seq), (1, 1));
    assert!(b.header.t_pub_ns >= a.header.t_pub_ns && a.header.t_pub_ns > 0);
    // Overflow a buffer of 2: the oldest of four is overwritten and counted as lost.
    for tick in 2..6 {
        publ.publish(PlantState {
            header: Header {
                tick,
                ..Header::default()
            },
            ..PlantState::default()
        })
        .expect("send");
    }
    let newest = sub.latest().expect("recv").expect("newest");
    assert_eq!(newest.header.tick, 5);
    assert_eq!(sub.lost(), 2);
    assert!(sub
        .recv_timeout(Duration::from_millis(20))
        .expect("recv")
        .is_none());
}

#[test]
fn command_services_admit_exactly_one_publisher() {
    let d = domain("single");
    let rt = Runtime::with_shutdown(&d, "test", Shutdown::manual()).expect("node");
    let _first = rt
        .publisher::<Command>("xcav/ctrl/boom/command", ServiceQos::SINGLE)
        .expect("first publisher");
    let second = rt.publisher::<Command>("xcav/ctrl/boom/command", ServiceQos::SINGLE);
    let err = second
        .err()
        .expect("a second publisher is refused")
        .to_string();
    assert!(
        err.contains("xcav/ctrl/boom/command"),
        "error names the service: {err}"
    );
}

#[test]
fn domains_are_isolated() {
    let (da, db) = (domain("iso_a"), domain("iso_b"));
    let a = Runtime::with_shutdown(&da, "a", Shutdown::manual()).expect("node a");
    let b = Runtime::with_shutdown(&db, "b", Shutdown::manual()).expect("node b");
    let mut pa = a
        .publisher::<PlantState>("xcav/plant/state", ServiceQos::SINGLE)
        .expect("pub a");
    let mut sb = b
        .subscriber::<PlantState>("xcav/plant/state", ServiceQos::SINGLE, 4)
        .expect("sub b");
    pa.publish(PlantState::default()).expect("send");
    assert!(sb
        .recv_timeout(Duration::from_millis(20))
        .expect("recv")
        .is_none());
}

#[test]
fn latest_before_keeps_later_ticks_queued() {
    let d = domain("before");
    let rt = Runtime::with_shutdown(&d, "test", Shutdown::manual()).expect("node");
    let mut p = rt
        .publisher::<PlantState>("xcav/plan/setpoint", ServiceQos::SINGLE)
        .expect("pub");
    let mut s = rt
        .subscriber::<PlantState>("xcav/plan/setpoint", ServiceQos::SINGLE, 8)
        .expect("sub");
    for tick in [3, 4, 6] {
        p.publish(PlantState {
            header: Header {
                tick,
                ..Header::default()
            },
            ..PlantState::default()
        })
        .expect("send");
    }
    assert_eq!(
        s.latest_before(5).expect("recv").map(|m| m.header.tick),
        Some(4)
    );
    assert_eq!(
        s.latest_before(6).expect("recv").map(|m| m.header.tick),
        None,
        "tick 6 is not before 6"
    );
    assert_eq!(
        s.latest_before(7).expect("recv").map(|m| m.header.tick),
        Some(6)
    );
}
