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

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::describe::Scalar;
    use shm_types::generate::layouts;
    use shm_types::{Message, PlantState};

    #[test]
    fn topics_are_found_by_name_and_unknown_ones_listed() {
        let spec = lookup("xcav/plant/state").unwrap();
        assert_eq!(spec.payload_size, 232);
        assert!(check_size(&spec, 232, "buffer").is_ok());
        let e = check_size(&spec, 100, "buffer").err().unwrap();
        let expected = format!(
            "`xcav/plant/state` carries {} of 232 bytes; the buffer has 100",
            PlantState::TYPE_NAME
        );
        assert_eq!(e.message, expected);
        let e = lookup("xcav/plant/stat").err().unwrap();
        assert!(
            e.message.contains("topics: xcav/plant/state, "),
            "{}",
            e.message
        );
        assert!(
            e.message.contains("xcav/ctrl/bucket/command"),
            "{}",
            e.message
        );
    }

    /// Publishing reads a message from the caller's bytes, which is sound only because every
    /// bit pattern is a valid message: all fields are integers, floats or arrays of them. A new
    /// kind of field (a `bool`, an enum) fails to compile here.
    #[test]
    fn every_field_accepts_any_bytes() {
        for layout in layouts() {
            for f in layout.fields {
                match f.ty.scalar {
                    Scalar::U8 | Scalar::U32 | Scalar::U64 | Scalar::F64 | Scalar::Header => {}
                }
            }
        }
    }
}
