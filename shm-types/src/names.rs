//! Service names and small fixed-size identifiers.

use iceoryx2::prelude::ZeroCopySend;

use crate::N_CYLINDERS;

/// Cylinder names in wire order.
pub const CYLINDER_NAMES: [&str; N_CYLINDERS] = ["boom", "arm", "bucket"];

/// `xcav/plant/state`: [`PlantState`](crate::PlantState), published by the plant each tick.
pub const PLANT_STATE: &str = "xcav/plant/state";
/// `xcav/plant/truth`: [`PlantTruth`](crate::PlantTruth), simulator only, never used for control.
pub const PLANT_TRUTH: &str = "xcav/plant/truth";
/// `xcav/plan/setpoint`: [`Setpoint`](crate::Setpoint), published by the planner.
pub const SETPOINT: &str = "xcav/plan/setpoint";
/// `xcav/sys/done`: [`TickDone`](crate::TickDone), lockstep acknowledgements of all participants.
pub const TICK_DONE: &str = "xcav/sys/done";
/// `xcav/sys/status`: [`Status`](crate::Status), readiness and life-cycle of every process.
pub const STATUS: &str = "xcav/sys/status";
/// `xcav/sys/control`: [`RunControl`](crate::RunControl), published by the launcher.
pub const RUN_CONTROL: &str = "xcav/sys/control";
/// `xcav/operator`: [`Operator`](crate::Operator), the operator's enable and emergency stop.
pub const OPERATOR: &str = "xcav/operator";

/// Environment of every stack process (CONTRACT.md, "Inputs"): the resolved stack file.
pub const ENV_STACK: &str = "XCAV_STACK";
/// Environment: the iceoryx2 domain.
pub const ENV_DOMAIN: &str = "XCAV_DOMAIN";
/// Environment: `true` when the process acknowledges ticks (a lockstep participant).
pub const ENV_LOCKSTEP: &str = "XCAV_LOCKSTEP";
/// Environment: the process's `[[process]]` name.
pub const ENV_PROCESS: &str = "XCAV_PROCESS";
/// Every variable the launcher sets for the processes it starts.
pub const PROCESS_ENV: [&str; 4] = [ENV_STACK, ENV_DOMAIN, ENV_LOCKSTEP, ENV_PROCESS];

/// Suffix of the event service that accompanies every data service: after each send the
/// publisher notifies `<service>/event` so that subscribers can sleep instead of polling.
pub const EVENT_SUFFIX: &str = "/event";

/// `xcav/ctrl/<cylinder>/command`: [`Command`](crate::Command); exactly one publisher each.
pub fn command_service(cylinder: usize) -> String {
    format!("xcav/ctrl/{}/command", cylinder_name(cylinder))
}

/// `xcav/learn/<cylinder>/weights`: [`Weights`](crate::Weights), published by the learner.
pub fn weights_service(cylinder: usize) -> String {
    format!("xcav/learn/{}/weights", cylinder_name(cylinder))
}

/// The name of cylinder `i`, or `"invalid"` outside 0..3.
pub fn cylinder_name(i: usize) -> &'static str {
    CYLINDER_NAMES.get(i).copied().unwrap_or("invalid")
}

/// Parses `boom`, `arm` or `bucket` into its wire index.
pub fn cylinder_index(name: &str) -> Option<usize> {
    CYLINDER_NAMES.iter().position(|n| *n == name)
}

/// A fixed-size, NUL-padded ASCII name (process roles, participant ids) for use inside messages.
#[derive(Clone, Copy, Default, PartialEq, Eq, Hash, PartialOrd, Ord, ZeroCopySend)]
#[repr(C)]
pub struct Name32 {
    bytes: [u8; 32],
}

impl Name32 {
    /// Builds a name, truncating to 32 bytes (names here are short role ids such as `ctrl-boom`).
    pub fn new(s: &str) -> Self {
        let mut bytes = [0u8; 32];
        for (dst, src) in bytes.iter_mut().zip(s.bytes()) {
            *dst = src;
        }
        Self { bytes }
    }

    /// The name as text, up to the first NUL; non-UTF-8 content yields `"?"`.
    pub fn as_str(&self) -> &str {
        let end = self.bytes.iter().position(|b| *b == 0).unwrap_or(32);
        std::str::from_utf8(&self.bytes[..end]).unwrap_or("?")
    }
}

impl std::fmt::Debug for Name32 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl serde::Serialize for Name32 {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> serde::Deserialize<'de> for Name32 {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Ok(Name32::new(&s))
    }
}

impl schemars::JsonSchema for Name32 {
    fn schema_name() -> String {
        "Name32".into()
    }
    fn json_schema(gen: &mut schemars::gen::SchemaGenerator) -> schemars::schema::Schema {
        String::json_schema(gen)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_truncate() {
        assert_eq!(Name32::new("ctrl-boom").as_str(), "ctrl-boom");
        let long = "x".repeat(40);
        assert_eq!(Name32::new(&long).as_str().len(), 32);
        assert_eq!(Name32::default().as_str(), "");
    }

    #[test]
    fn cylinder_services_are_distinct() {
        assert_eq!(command_service(0), "xcav/ctrl/boom/command");
        assert_eq!(weights_service(2), "xcav/learn/bucket/weights");
        assert_eq!(cylinder_index("arm"), Some(1));
        assert_eq!(cylinder_index("tab"), None);
        assert_eq!(cylinder_name(7), "invalid");
    }
}
