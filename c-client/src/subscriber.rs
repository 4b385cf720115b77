//! Receiving a topic's messages into the caller's buffer.

use std::ffi::{c_char, c_int, c_void};
use std::time::Duration;

use shm_types::qos::ServiceSpec;
use shm_types::{for_message, ForMessage, Message};
use xcav_runtime::{Runtime, RuntimeError, Subscriber};

use crate::error::{status, Failure, XCAV_NO_MESSAGE, XCAV_OK};
use crate::handle::{check_payload, create, drop_handle, handle, opened};
use crate::node::XcavNode;

/// Samples a subscriber buffers before the oldest is overwritten (header `seq` gaps and
/// [`xcav_subscriber_lost`] show it), as the stack's own subscribers do.
const BUFFER: usize = 256;

/// A subscriber on one topic, with the event listener it sleeps on.
pub struct XcavSubscriber {
    spec: ServiceSpec,
    port: Box<dyn ReceiveBytes>,
}

/// A subscriber of any message type, writing what it receives as bytes.
trait ReceiveBytes {
    /// The next message into `out` (exactly the payload size); `false` when `wait` passed
    /// without one (`None`: do not wait).
    fn receive(&mut self, out: &mut [u8], wait: Option<Duration>) -> Result<bool, RuntimeError>;
    fn lost(&self) -> u64;
}

impl<T: Message> ReceiveBytes for Subscriber<T> {
    fn receive(&mut self, out: &mut [u8], wait: Option<Duration>) -> Result<bool, RuntimeError> {
        let msg = match wait {
            None => self.try_recv()?,
            Some(timeout) => self.recv_timeout(timeout)?,
        };
        let Some(msg) = msg else {
            return Ok(false);
        };
        assert_eq!(out.len(), std::mem::size_of::<T>(), "checked by the caller");
        // SAFETY: `out` holds exactly one `T`; the write needs no alignment.
        unsafe { out.as_mut_ptr().cast::<T>().write_unaligned(msg) };
        Ok(true)
    }

    fn lost(&self) -> u64 {
        Subscriber::lost(self)
    }
}

/// Opens `topic` (for example `xcav/plant/state`) with the contract's settings — creating it
/// with them when the stack has not started yet — and writes a subscriber to `*out`. A late
/// subscriber first receives the newest message (history 1).
///
/// # Safety
/// `node` came from `xcav_node_create`; `topic` is a NUL-terminated string; `out` points to
/// writable storage.
#[no_mangle]
pub unsafe extern "C" fn xcav_subscriber_create(
    node: *const XcavNode,
    topic: *const c_char,
    out: *mut *mut XcavSubscriber,
) -> c_int {
    struct Open<'a>(&'a Runtime, &'a ServiceSpec);
    impl ForMessage for Open<'_> {
        type Output = Result<Box<dyn ReceiveBytes>, RuntimeError>;
        fn run<T: Message>(self) -> Self::Output {
            let sub = self.0.subscriber::<T>(&self.1.name, self.1.qos, BUFFER)?;
            Ok(Box::new(sub))
        }
    }
    create(node, topic, out, |rt, spec| {
        let port = opened(&spec, for_message(spec.payload, Open(rt, &spec)))?;
        Ok(XcavSubscriber { spec, port })
    })
}

/// # Safety
/// As for [`xcav_subscriber_receive`].
unsafe fn receive(
    sub: *mut XcavSubscriber,
    msg: *mut c_void,
    size: usize,
    wait: Option<Duration>,
) -> c_int {
    status((|| {
        let sub = handle(sub, "subscriber")?;
        check_payload(&sub.spec, msg, size, "buffer")?;
        let out = std::slice::from_raw_parts_mut(msg.cast::<u8>(), size);
        match sub.port.receive(out, wait).map_err(Failure::ipc)? {
            true => Ok(XCAV_OK),
            false => Ok(XCAV_NO_MESSAGE),
        }
    })())
}

/// The oldest buffered message into `msg` (`size` bytes: the topic's struct of `xcav.h`, for
/// example `sizeof(xcav_PlantState)`): [`XCAV_OK`] when one was written, [`XCAV_NO_MESSAGE`]
/// when none is buffered. Never blocks.
///
/// # Safety
/// `sub` came from [`xcav_subscriber_create`]; `msg` points to `size` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn xcav_subscriber_receive(
    sub: *mut XcavSubscriber,
    msg: *mut c_void,
    size: usize,
) -> c_int {
    receive(sub, msg, size, None)
}

/// Like [`xcav_subscriber_receive`], but sleeps on the topic's event service until a message
/// arrives or `timeout_ns` nanoseconds pass ([`XCAV_NO_MESSAGE`]). It wakes at least every
/// 50 ms inside, so a long timeout costs nothing while waiting.
///
/// # Safety
/// As for [`xcav_subscriber_receive`].
#[no_mangle]
pub unsafe extern "C" fn xcav_subscriber_wait(
    sub: *mut XcavSubscriber,
    msg: *mut c_void,
    size: usize,
    timeout_ns: u64,
) -> c_int {
    receive(sub, msg, size, Some(Duration::from_nanos(timeout_ns)))
}

/// The payload size of the subscriber's topic in bytes (0 for a null subscriber).
///
/// # Safety
/// `sub` is null or came from [`xcav_subscriber_create`].
#[no_mangle]
pub unsafe extern "C" fn xcav_subscriber_payload_size(sub: *const XcavSubscriber) -> usize {
    sub.as_ref().map_or(0, |s| s.spec.payload_size)
}

/// Messages lost so far: gaps in the publishers' sequence numbers, because this subscriber
/// fell more than 256 messages behind (0 for a null subscriber).
///
/// # Safety
/// `sub` is null or came from [`xcav_subscriber_create`].
#[no_mangle]
pub unsafe extern "C" fn xcav_subscriber_lost(sub: *const XcavSubscriber) -> u64 {
    sub.as_ref().map_or(0, |s| s.port.lost())
}

/// Closes the subscriber. Null is ignored.
///
/// # Safety
/// `sub` is null or came from [`xcav_subscriber_create`] and is not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn xcav_subscriber_drop(sub: *mut XcavSubscriber) {
    drop_handle(sub)
}
