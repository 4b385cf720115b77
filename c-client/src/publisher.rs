//! Publishing a topic's messages from the caller's bytes.

use std::ffi::{c_char, c_int, c_void};

use shm_types::qos::ServiceSpec;
use shm_types::{for_message, ForMessage, Message};
use xcav_runtime::{Publisher, Runtime, RuntimeError};

use crate::error::{status, Failure, XCAV_OK};
use crate::handle::{check_payload, create, drop_handle, handle, opened};
use crate::node::XcavNode;

/// A publisher on one topic; each send also wakes the topic's sleeping subscribers.
pub struct XcavPublisher {
    spec: ServiceSpec,
    port: Box<dyn SendBytes>,
}

/// A publisher of any message type, reading what it sends from bytes.
trait SendBytes {
    /// Publishes the message in `msg` (exactly the payload size).
    fn send(&mut self, msg: &[u8]) -> Result<(), RuntimeError>;
}

impl<T: Message> SendBytes for Publisher<T> {
    fn send(&mut self, msg: &[u8]) -> Result<(), RuntimeError> {
        assert_eq!(msg.len(), std::mem::size_of::<T>(), "checked by the caller");
        // SAFETY: `msg` holds exactly one `T`, and any bytes are a valid message (integers,
        // floats and arrays of them only: `topic::tests::every_field_accepts_any_bytes`).
        let msg = unsafe { msg.as_ptr().cast::<T>().read_unaligned() };
        self.publish(msg)
    }
}

/// Opens `topic` with the contract's settings (creating it with them when the stack has not
/// started yet) and writes a publisher to `*out`. A topic with one publisher (a cylinder's
/// commands) refuses a second one: `XCAV_ERR_IPC`, naming the service.
///
/// # Safety
/// `node` came from `xcav_node_create`; `topic` is a NUL-terminated string; `out` points to
/// writable storage.
#[no_mangle]
pub unsafe extern "C" fn xcav_publisher_create(
    node: *const XcavNode,
    topic: *const c_char,
    out: *mut *mut XcavPublisher,
) -> c_int {
    struct Open<'a>(&'a Runtime, &'a ServiceSpec);
    impl ForMessage for Open<'_> {
        type Output = Result<Box<dyn SendBytes>, RuntimeError>;
        fn run<T: Message>(self) -> Self::Output {
            Ok(Box::new(self.0.publisher::<T>(&self.1.name, self.1.qos)?))
        }
    }
    create(node, topic, out, |rt, spec| {
        let port = opened(&spec, for_message(spec.payload, Open(rt, &spec)))?;
        Ok(XcavPublisher { spec, port })
    })
}

/// Publishes the message in `msg` (`size` bytes: the topic's struct of `xcav.h`). The library
/// stamps the header's `seq` (per publisher, from 0) and `t_pub_ns`; `tick`, `t_origin_ns`
/// and `t_recv_ns` are the caller's, as the contract says.
///
/// # Safety
/// `publisher` came from [`xcav_publisher_create`]; `msg` points to `size` readable bytes.
#[no_mangle]
pub unsafe extern "C" fn xcav_publisher_publish(
    publisher: *mut XcavPublisher,
    msg: *const c_void,
    size: usize,
) -> c_int {
    status((|| {
        let publisher = handle(publisher, "publisher")?;
        check_payload(&publisher.spec, msg, size, "message")?;
        let bytes = std::slice::from_raw_parts(msg.cast::<u8>(), size);
        publisher.port.send(bytes).map_err(Failure::ipc)?;
        Ok(XCAV_OK)
    })())
}

/// Closes the publisher. Null is ignored.
///
/// # Safety
/// `publisher` is null or came from [`xcav_publisher_create`] and is not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn xcav_publisher_drop(publisher: *mut XcavPublisher) {
    drop_handle(publisher)
}
