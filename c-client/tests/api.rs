//! The C functions called as a C program calls them: publish and receive through shared
//! memory, and every misuse answered with a status and a message naming what was wrong.

use std::ffi::{c_void, CStr, CString};
use std::ptr::{null, null_mut};

use shm_types::{Command, Message, PlantState, PLANT_STATE};
use xcav_c::*;
use xcav_runtime::Domain;

fn last_error() -> String {
    unsafe { CStr::from_ptr(xcav_last_error()) }
        .to_string_lossy()
        .into_owned()
}

fn c(s: &str) -> CString {
    CString::new(s).unwrap()
}

/// A node in a domain of its own, whose management segment is removed afterwards.
struct TestNode {
    node: *mut XcavNode,
    domain: String,
}

impl TestNode {
    fn new(tag: &str) -> Self {
        let domain = format!("capi{}_{tag}", std::process::id());
        let mut node = null_mut();
        let rc = unsafe { xcav_node_create(c(&domain).as_ptr(), c("c-test").as_ptr(), &mut node) };
        assert_eq!(rc, XCAV_OK, "{}", last_error());
        Self { node, domain }
    }
}

impl Drop for TestNode {
    fn drop(&mut self) {
        unsafe { xcav_node_drop(self.node) };
        if let Ok(d) = Domain::new(&self.domain) {
            d.remove_management_segment();
        }
    }
}

fn size_of_val<T>(_: &T) -> usize {
    std::mem::size_of::<T>()
}

#[test]
fn a_state_published_from_bytes_is_received_into_bytes() {
    let n = TestNode::new("pubsub");
    let topic = c(PLANT_STATE);
    let (mut publisher, mut sub) = (null_mut(), null_mut());
    unsafe {
        assert_eq!(
            xcav_subscriber_create(n.node, topic.as_ptr(), &mut sub),
            XCAV_OK
        );
        assert_eq!(
            xcav_publisher_create(n.node, topic.as_ptr(), &mut publisher),
            XCAV_OK
        );
        assert_eq!(xcav_subscriber_payload_size(sub), 232);

        let mut none = PlantState::default();
        let rc = xcav_subscriber_receive(sub, (&raw mut none).cast(), size_of_val(&none));
        assert_eq!(rc, XCAV_NO_MESSAGE);

        let before = xcav_now_ns();
        for tick in [7u64, 8] {
            let mut s = PlantState::default();
            s.header.tick = tick;
            s.s = [2.0, 2.5, f64::NAN];
            s.faults = 4;
            let rc = xcav_publisher_publish(publisher, (&raw const s).cast(), size_of_val(&s));
            assert_eq!(rc, XCAV_OK, "{}", last_error());
        }
        let mut got = PlantState::default();
        let rc = xcav_subscriber_wait(sub, (&raw mut got).cast(), size_of_val(&got), 1_000_000_000);
        assert_eq!(rc, XCAV_OK, "{}", last_error());
        assert_eq!((got.header.tick, got.header.seq, got.faults), (7, 0, 4));
        assert_eq!(&got.s[..2], &[2.0, 2.5]);
        assert!(got.s[2].is_nan());
        assert!(got.header.t_pub_ns >= before, "the library stamps t_pub_ns");
        let rc = xcav_subscriber_receive(sub, (&raw mut got).cast(), size_of_val(&got));
        assert_eq!((rc, got.header.tick, got.header.seq), (XCAV_OK, 8, 1));
        // A wait that times out says so.
        let rc = xcav_subscriber_wait(sub, (&raw mut got).cast(), size_of_val(&got), 20_000_000);
        assert_eq!(rc, XCAV_NO_MESSAGE);
        assert_eq!(xcav_subscriber_lost(sub), 0);
        xcav_publisher_drop(publisher);
        xcav_subscriber_drop(sub);
    }
}

#[test]
fn misuse_gets_a_status_and_a_message_naming_it() {
    let n = TestNode::new("misuse");
    let mut sub = null_mut();
    unsafe {
        let rc = xcav_subscriber_create(n.node, c("xcav/plant/stat").as_ptr(), &mut sub);
        assert_eq!(rc, XCAV_ERR_ARGUMENT);
        assert!(
            last_error().starts_with(
                "`xcav/plant/stat` is not a topic of the contract (topics: xcav/plant/state,"
            ),
            "{}",
            last_error()
        );
        assert!(sub.is_null());

        let rc = xcav_subscriber_create(n.node, null(), &mut sub);
        assert_eq!(
            (rc, last_error().as_str()),
            (XCAV_ERR_ARGUMENT, "topic is a null pointer")
        );
        let rc = xcav_subscriber_create(null(), c(PLANT_STATE).as_ptr(), &mut sub);
        assert_eq!(
            (rc, last_error().as_str()),
            (XCAV_ERR_ARGUMENT, "node is a null pointer")
        );
        let not_utf8 = [0xffu8, 0xfe, 0];
        let rc = xcav_subscriber_create(n.node, not_utf8.as_ptr().cast(), &mut sub);
        assert_eq!(rc, XCAV_ERR_ARGUMENT);
        assert!(
            last_error().starts_with("topic is not UTF-8"),
            "{}",
            last_error()
        );

        assert_eq!(
            xcav_subscriber_create(n.node, c(PLANT_STATE).as_ptr(), &mut sub),
            XCAV_OK
        );
        // Success leaves the last message alone.
        assert!(last_error().starts_with("topic is not UTF-8"));
        let mut small = [0u8; 100];
        let rc = xcav_subscriber_receive(sub, small.as_mut_ptr().cast::<c_void>(), small.len());
        assert_eq!(rc, XCAV_ERR_ARGUMENT);
        let expected = format!(
            "`xcav/plant/state` carries {} of 232 bytes; the buffer has 100",
            PlantState::TYPE_NAME
        );
        assert_eq!(last_error(), expected);
        let rc = xcav_subscriber_receive(sub, null_mut(), 232);
        assert_eq!(
            (rc, last_error().as_str()),
            (XCAV_ERR_ARGUMENT, "msg is a null pointer")
        );
        xcav_subscriber_drop(sub);

        // A cylinder's commands have one publisher: the second is refused, naming the service.
        let topic = c("xcav/ctrl/arm/command");
        let (mut first, mut second) = (null_mut(), null_mut());
        assert_eq!(
            xcav_publisher_create(n.node, topic.as_ptr(), &mut first),
            XCAV_OK
        );
        let rc = xcav_publisher_create(n.node, topic.as_ptr(), &mut second);
        assert_eq!(rc, XCAV_ERR_IPC);
        assert!(
            last_error().starts_with("service `xcav/ctrl/arm/command`"),
            "{}",
            last_error()
        );
        let cmd = Command::default();
        let rc = xcav_publisher_publish(first, (&raw const cmd).cast(), 8);
        assert_eq!(rc, XCAV_ERR_ARGUMENT);
        assert!(
            last_error().ends_with("the message has 8"),
            "{}",
            last_error()
        );
        xcav_publisher_drop(first);
        // Dropping null is allowed.
        xcav_publisher_drop(null_mut());
        xcav_subscriber_drop(null_mut());
    }
}

#[test]
fn a_bad_domain_name_is_refused_by_name() {
    let mut node = null_mut();
    let rc = unsafe { xcav_node_create(c("no/slashes").as_ptr(), c("c-test").as_ptr(), &mut node) };
    assert_eq!(rc, XCAV_ERR_IPC);
    assert!(last_error().contains("no/slashes"), "{}", last_error());
    assert!(node.is_null());
}

/// Publishing reads a message from the caller's bytes, which is sound only because every bit
/// pattern is a valid message: all fields are integers, floats or arrays of them. A new kind of
/// field (a `bool`, an enum) fails to compile here.
#[test]
fn every_field_accepts_any_bytes() {
    use shm_types::describe::Scalar;
    for layout in shm_types::generate::layouts() {
        for f in layout.fields {
            match f.ty.scalar {
                Scalar::U8 | Scalar::U32 | Scalar::U64 | Scalar::F64 | Scalar::Header => {}
            }
        }
    }
}
