//! The xcav client library for C.
//!
//! iceoryx2's own C bindings are built from its repository; this library is what a C program
//! links instead (`libxcav_c.a`, built by `cargo build --release -p xcav-c`). It joins a stack's
//! domain and subscribes or publishes any topic of the contract, with the contract's service
//! settings, through the same ports the stack's own processes use. The payloads are the structs
//! of the generated `shm-types/include/xcav.h`; the functions are declared in
//! `include/xcav_client.h`, generated from this crate (`tests/header.rs`).
//!
//! Every function returns an [`XCAV_OK`]-style status; on an error,
//! [`xcav_last_error`] says what failed, naming the topic, the setting or the argument.

mod error;
mod handle;
mod node;
mod publisher;
mod subscriber;
mod topic;

pub use error::{xcav_last_error, XCAV_ERR_ARGUMENT, XCAV_ERR_IPC, XCAV_NO_MESSAGE, XCAV_OK};
pub use node::{xcav_node_create, xcav_node_drop, xcav_now_ns, XcavNode};
pub use publisher::{
    xcav_publisher_create, xcav_publisher_drop, xcav_publisher_publish, XcavPublisher,
};
pub use subscriber::{
    xcav_subscriber_create, xcav_subscriber_drop, xcav_subscriber_lost,
    xcav_subscriber_payload_size, xcav_subscriber_receive, xcav_subscriber_wait, XcavSubscriber,
};
