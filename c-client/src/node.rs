//! Joining a domain: one node per client.

use std::ffi::{c_char, c_int};

use xcav_runtime::{clock, Domain, Runtime, Shutdown};

use crate::error::{status, text, Failure, XCAV_OK};

/// A node in a stack's domain; subscribers and publishers are made from it.
pub struct XcavNode {
    pub(crate) runtime: Runtime,
}

/// Joins the domain `domain` (the stack's `--domain`, or `$XCAV_DOMAIN`) as the node `name`
/// and writes the node to `*out`. The library installs no signal handlers: Ctrl-C is the
/// program's own.
///
/// # Safety
/// `domain` and `name` are NUL-terminated strings; `out` points to writable storage.
#[no_mangle]
pub unsafe extern "C" fn xcav_node_create(
    domain: *const c_char,
    name: *const c_char,
    out: *mut *mut XcavNode,
) -> c_int {
    status((|| {
        if out.is_null() {
            return Err(Failure::argument("out is a null pointer"));
        }
        let domain = Domain::new(text(domain, "domain")?).map_err(Failure::ipc)?;
        let runtime = Runtime::with_shutdown(&domain, text(name, "name")?, Shutdown::manual())
            .map_err(Failure::ipc)?;
        *out = Box::into_raw(Box::new(XcavNode { runtime }));
        Ok(XCAV_OK)
    })())
}

/// Leaves the domain. Its subscribers and publishers own what they use, so they may be dropped
/// before or after it. Null is ignored.
///
/// # Safety
/// `node` is null or came from [`xcav_node_create`] and is not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn xcav_node_drop(node: *mut XcavNode) {
    crate::handle::drop_handle(node)
}

/// Nanoseconds on CLOCK_MONOTONIC: the clock of every header stamp (`t_origin_ns`, …).
#[no_mangle]
pub extern "C" fn xcav_now_ns() -> u64 {
    clock::now_ns()
}
