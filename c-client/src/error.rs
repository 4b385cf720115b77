//! Status codes and the calling thread's last error message.

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr, CString};

/// Success; for a receive, a message was written to the caller's buffer.
pub const XCAV_OK: c_int = 0;
/// A receive found no message (nothing buffered, or the wait timed out).
pub const XCAV_NO_MESSAGE: c_int = 1;
/// An argument was unusable: a null pointer, text that is not UTF-8, a topic the contract does
/// not have, a buffer whose size is not the topic's payload size.
pub const XCAV_ERR_ARGUMENT: c_int = -1;
/// iceoryx2 refused: the domain, the node, a service with other settings, a send or a receive.
pub const XCAV_ERR_IPC: c_int = -2;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// An error of one call: its status code and what to tell the caller.
#[derive(Debug)]
pub(crate) struct Failure {
    pub code: c_int,
    pub message: String,
}

impl Failure {
    pub fn argument(message: impl Into<String>) -> Self {
        Self {
            code: XCAV_ERR_ARGUMENT,
            message: message.into(),
        }
    }

    pub fn ipc(e: impl std::fmt::Display) -> Self {
        Self {
            code: XCAV_ERR_IPC,
            message: e.to_string(),
        }
    }
}

/// Turns a call's result into its status, keeping the message of a failure for
/// [`xcav_last_error`].
pub(crate) fn status(result: Result<c_int, Failure>) -> c_int {
    match result {
        Ok(code) => code,
        Err(f) => {
            // A message with a NUL in it (never produced here) keeps the part before it.
            let text = f.message.split('\0').next().unwrap_or_default().to_string();
            let text = CString::new(text).unwrap_or_default();
            LAST_ERROR.with(|e| *e.borrow_mut() = text);
            f.code
        }
    }
}

/// The text behind `ptr`, or an argument error naming `what`.
///
/// # Safety
/// `ptr` is null or points to a NUL-terminated string.
pub(crate) unsafe fn text<'a>(ptr: *const c_char, what: &str) -> Result<&'a str, Failure> {
    if ptr.is_null() {
        return Err(Failure::argument(format!("{what} is a null pointer")));
    }
    CStr::from_ptr(ptr)
        .to_str()
        .map_err(|e| Failure::argument(format!("{what} is not UTF-8: {e}")))
}

/// What the last failed call of this thread reported: it names the topic, the setting or the
/// argument. Empty before any failure. Valid until this thread's next failing call.
#[no_mangle]
pub extern "C" fn xcav_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}
