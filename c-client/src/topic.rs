//! Topics of the contract: the name a C caller gives, the service settings and payload type
//! behind it.

use shm_types::qos::{services, ServiceSpec};

use crate::error::Failure;

/// The contract's description of `topic`, or an error listing the topics there are.
pub(crate) fn lookup(topic: &str) -> Result<ServiceSpec, Failure> {
    let all = services();
    match all.iter().find(|s| s.name == topic) {
        Some(spec) => Ok(spec.clone()),
        None => {
            let names: Vec<&str> = all.iter().map(|s| s.name.as_str()).collect();
            Err(Failure::argument(format!(
                "`{topic}` is not a topic of the contract (topics: {})",
                names.join(", ")
            )))
        }
    }
}

/// An error unless `size` is the payload size of `spec`'s messages.
pub(crate) fn check_size(spec: &ServiceSpec, size: usize, buffer: &str) -> Result<(), Failure> {
    if size == spec.payload_size {
        return Ok(());
    }
    Err(Failure::argument(format!(
        "`{}` carries {} of {} bytes; the {buffer} has {size}",
        spec.name, spec.payload, spec.payload_size
    )))
}
