//! Publishing a topic's messages from the caller's bytes.

use std::ffi::{c_char, c_int, c_void};

use shm_types::qos::ServiceSpec;
use shm_types::{for_message, ForMessage, Message};
use xcav_runtime::{Publisher, Runtime, RuntimeError};

use crate::error::{status, text, Failure, XCAV_OK};
use crate::node::XcavNode;
use crate::topic::{check_size, lookup};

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
    status((|| {
        let node = node
            .as_ref()
            .ok_or_else(|| Failure::argument("node is a null pointer"))?;
        if out.is_null() {
            return Err(Failure::argument("out is a null pointer"));
        }
        let spec = lookup(text(topic, "topic")?)?;
        struct Open<'a>(&'a Runtime, &'a ServiceSpec);
        impl ForMessage for Open<'_> {
            type Output = Result<Box<dyn SendBytes>, RuntimeError>;
            fn run<T: Message>(self) -> Self::Output {
                Ok(Box::new(self.0.publisher::<T>(&self.1.name, self.1.qos)?))
            }
        }
        let port = for_message(spec.payload, Open(&node.runtime, &spec))
            .ok_or_else(|| Failure::argument(format!("no message type {}", spec.payload)))?
            .map_err(Failure::ipc)?;
        *out = Box::into_raw(Box::new(XcavPublisher { spec, port }));
        Ok(XCAV_OK)
    })())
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
        let publisher = publisher
            .as_mut()
            .ok_or_else(|| Failure::argument("publisher is a null pointer"))?;
        if msg.is_null() {
            return Err(Failure::argument("msg is a null pointer"));
        }
        check_size(&publisher.spec, size, "message")?;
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
    if !publisher.is_null() {
        drop(Box::from_raw(publisher));
    }
}
