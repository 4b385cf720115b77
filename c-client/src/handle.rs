//! The handles a C program holds: made from a node and a topic, checked on every call,
//! dropped once.

use std::ffi::{c_char, c_int, c_void};

use shm_types::qos::ServiceSpec;
use xcav_runtime::{Runtime, RuntimeError};

use crate::error::{status, text, Failure, XCAV_OK};
use crate::node::XcavNode;
use crate::topic::{check_size, lookup};

/// Checks `node`, `out` and `topic`, makes the handle with `open` and writes it to `*out`:
/// what `xcav_subscriber_create` and `xcav_publisher_create` share.
///
/// # Safety
/// `node` is null or came from `xcav_node_create`; `topic` is null or a NUL-terminated
/// string; `out` is null or points to writable storage.
pub(crate) unsafe fn create<H>(
    node: *const XcavNode,
    topic: *const c_char,
    out: *mut *mut H,
    open: impl FnOnce(&Runtime, ServiceSpec) -> Result<H, Failure>,
) -> c_int {
    status((|| {
        let node = node
            .as_ref()
            .ok_or_else(|| Failure::argument("node is a null pointer"))?;
        if out.is_null() {
            return Err(Failure::argument("out is a null pointer"));
        }
        let spec = lookup(text(topic, "topic")?)?;
        *out = Box::into_raw(Box::new(open(&node.runtime, spec)?));
        Ok(XCAV_OK)
    })())
}

/// The port that `shm_types::for_message` opened for `spec`'s payload type.
pub(crate) fn opened<P>(
    spec: &ServiceSpec,
    port: Option<Result<P, RuntimeError>>,
) -> Result<P, Failure> {
    port.ok_or_else(|| Failure::argument(format!("no message type {}", spec.payload)))?
        .map_err(Failure::ipc)
}

/// The handle behind `ptr`, or an argument error naming `what`.
///
/// # Safety
/// `ptr` is null or points to a live handle no one else uses during the call.
pub(crate) unsafe fn handle<'a, H>(ptr: *mut H, what: &str) -> Result<&'a mut H, Failure> {
    ptr.as_mut()
        .ok_or_else(|| Failure::argument(format!("{what} is a null pointer")))
}

/// An argument error unless `msg` is non-null and `size` is `spec`'s payload size (`what`
/// names the bytes in the error: "buffer", "message").
pub(crate) fn check_payload(
    spec: &ServiceSpec,
    msg: *const c_void,
    size: usize,
    what: &str,
) -> Result<(), Failure> {
    if msg.is_null() {
        return Err(Failure::argument("msg is a null pointer"));
    }
    check_size(spec, size, what)
}

/// Drops a handle made by `Box::into_raw`. Null is ignored.
///
/// # Safety
/// `ptr` is null or came from `Box::into_raw` and is not used afterwards.
pub(crate) unsafe fn drop_handle<H>(ptr: *mut H) {
    if !ptr.is_null() {
        drop(Box::from_raw(ptr));
    }
}
