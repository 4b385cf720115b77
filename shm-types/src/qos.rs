//! The settings every service of the contract is created with.
//!
//! iceoryx2 fixes a service's limits when the first process creates it; a process that opens it
//! later must ask for no more than those limits. Every xcav process asks for exactly these
//! values, so it does not matter who comes first; a foreign client must do the same (or only open
//! services the stack created). `CONTRACT.md` lists them, generated from here.

use crate::{
    command_service, weights_service, Command, Message, Operator, PlantState, PlantTruth,
    RunControl, Setpoint, Status, TickDone, Weights, EVENT_SUFFIX, N_CYLINDERS, OPERATOR,
    PLANT_STATE, PLANT_TRUTH, RUN_CONTROL, SETPOINT, STATUS, TICK_DONE,
};

/// The settings of a publish-subscribe service (iceoryx2 `service_builder(..).publish_subscribe()`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceQos {
    /// `max_publishers`: 1 for actuator commands, so that a second controller for a cylinder is
    /// refused instead of mixing commands.
    pub max_publishers: usize,
    /// `max_subscribers`.
    pub max_subscribers: usize,
    /// `max_nodes`.
    pub max_nodes: usize,
    /// `history_size`: a late subscriber receives the last message (the newest state, the
    /// current weights, the run-control start).
    pub history_size: usize,
    /// `subscriber_max_buffer_size`: the largest buffer a subscriber may ask for (the recorder's).
    pub subscriber_max_buffer_size: usize,
    /// `subscriber_max_borrowed_samples`.
    pub subscriber_max_borrowed_samples: usize,
    /// `enable_safe_overflow`: a full subscriber buffer drops its oldest sample; publishers never
    /// block.
    pub safe_overflow: bool,
}

impl ServiceQos {
    /// One publisher (state, truth, setpoints, commands, weights, run control).
    pub const SINGLE: Self = Self {
        max_publishers: 1,
        max_subscribers: 16,
        max_nodes: 32,
        history_size: 1,
        subscriber_max_buffer_size: 256,
        subscriber_max_borrowed_samples: 2,
        safe_overflow: true,
    };
    /// Many publishers (lockstep acknowledgements).
    pub const SHARED: Self = Self {
        max_publishers: 16,
        ..Self::SINGLE
    };
    /// Adapted weights: one publisher, and buffers of at most 16. A publisher's data segment
    /// holds `max_subscribers × subscriber_max_buffer_size` samples, and a 4 KiB message at 256
    /// made it 17 MiB per cylinder, mapped (and with `mlockall`, faulted in and locked) by
    /// every subscriber at its first receive: each controller spent 18 ms of its first tick on
    /// it, the three in a row on their shared CPU, and the plant's first commands went stale.
    /// At 16 it is 1 MiB; the newest weights are what counts, and the recorder drains them
    /// every period (and acknowledges every tick in lockstep).
    pub const WEIGHTS: Self = Self {
        subscriber_max_buffer_size: 16,
        ..Self::SINGLE
    };
    /// Life-cycle reports: many publishers, and a history that holds a process's whole start
    /// (STARTING, READY), so a subscriber that comes later still sees when each happened.
    pub const LIFECYCLE: Self = Self {
        history_size: 4,
        ..Self::SHARED
    };
}

/// The settings of the event service `<service>/event` that accompanies every data service
/// (iceoryx2 `service_builder(..).event()`); unlisted settings are iceoryx2 0.10's defaults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    /// `max_notifiers`.
    pub max_notifiers: usize,
    /// `max_listeners`.
    pub max_listeners: usize,
    /// `max_nodes`.
    pub max_nodes: usize,
}

/// The event settings of every service.
pub const EVENT_QOS: EventQos = EventQos {
    max_notifiers: 16,
    max_listeners: 16,
    max_nodes: 32,
};

/// How xcav's own publishers are built (a port setting, not part of the service: a foreign
/// publisher may choose otherwise): `max_loaned_samples`.
pub const PUBLISHER_MAX_LOANED_SAMPLES: usize = 2;

/// One service of the contract.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceSpec {
    /// Service name.
    pub name: String,
    /// Payload type name (`xcav.v<N>.<Message>`).
    pub payload: &'static str,
    /// Payload size in bytes.
    pub payload_size: usize,
    /// Its settings.
    pub qos: ServiceQos,
    /// Who publishes.
    pub publishers: &'static str,
    /// Whether what arrives on it can move the machine (commands, setpoints, weights, run
    /// control, the operator's enable, the lockstep barrier): a bridge imports such a topic from
    /// a network only when it is named for that (`import_actuating`), never by default.
    pub actuating: bool,
    /// What it carries and when.
    pub notes: &'static str,
}

impl ServiceSpec {
    fn of<T: Message>(
        name: impl Into<String>,
        qos: ServiceQos,
        publishers: &'static str,
        notes: &'static str,
    ) -> Self {
        Self {
            name: name.into(),
            payload: T::TYPE_NAME,
            payload_size: core::mem::size_of::<T>(),
            qos,
            publishers,
            actuating: true,
            notes,
        }
    }

    /// Marks a topic whose messages cannot move the machine (a measurement or a report).
    fn observed(mut self) -> Self {
        self.actuating = false;
        self
    }

    /// Its event service.
    pub fn event_service(&self) -> String {
        format!("{}{EVENT_SUFFIX}", self.name)
    }
}

/// The service named `name`, if the contract has one.
pub fn service(name: &str) -> Option<ServiceSpec> {
    services().into_iter().find(|s| s.name == name)
}

/// Every service of a stack, in the order the contract lists them.
pub fn services() -> Vec<ServiceSpec> {
    use ServiceQos as Q;
    let mut v = vec![
        ServiceSpec::of::<PlantState>(
            PLANT_STATE,
            Q::SINGLE,
            "the plant",
            "one per tick, from tick 0",
        )
        .observed(),
        ServiceSpec::of::<PlantTruth>(
            PLANT_TRUTH,
            Q::SINGLE,
            "a simulated plant",
            "the true state, same tick as the state; evaluation only",
        )
        .observed(),
        ServiceSpec::of::<Setpoint>(
            SETPOINT,
            Q::SINGLE,
            "the planner",
            "for tick k + 1, sent on tick k",
        ),
    ];
    for c in 0..N_CYLINDERS {
        v.push(ServiceSpec::of::<Command>(
            command_service(c),
            Q::SINGLE,
            "that cylinder's controller",
            "one per tick, answering the state of that tick",
        ));
    }
    for c in 0..N_CYLINDERS {
        v.push(ServiceSpec::of::<Weights>(
            weights_service(c),
            Q::WEIGHTS,
            "the learner",
            "asynchronous, when adapted weights pass the rollback guard",
        ));
    }
    v.extend([
        ServiceSpec::of::<TickDone>(
            TICK_DONE,
            Q::SHARED,
            "every participant",
            "one per participant per tick: the lockstep barrier's acknowledgements; in realtime \
             mode a record only (no notification)",
        ),
        ServiceSpec::of::<Status>(
            STATUS,
            Q::LIFECYCLE,
            "every process",
            "life cycle: STARTING, READY, DONE or FAILED",
        )
        .observed(),
        ServiceSpec::of::<RunControl>(
            RUN_CONTROL,
            Q::SINGLE,
            "the launcher",
            "RUN_START once every process is READY",
        ),
        ServiceSpec::of::<Operator>(
            OPERATOR,
            // Several: the enable's holder and an emergency-stop button.
            Q::SHARED,
            "`xcav operator` (the operator's enable and emergency stop)",
            "a heartbeat at least every `operator.heartbeat_ms` while it runs; read by every \
             command publisher",
        ),
    ]);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_once_and_commands_single() {
        let s = services();
        let mut names: Vec<_> = s.iter().map(|x| x.name.clone()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), s.len());
        assert_eq!(s.len(), 3 + 2 * N_CYLINDERS + 4);
        for x in s.iter().filter(|x| x.name.contains("/ctrl/")) {
            assert_eq!(x.qos.max_publishers, 1, "{}", x.name);
        }
        // Only measurements and reports may be imported without naming them.
        let observed: Vec<_> = s
            .iter()
            .filter(|x| !x.actuating)
            .map(|x| &x.name[..])
            .collect();
        assert_eq!(observed, [PLANT_STATE, PLANT_TRUTH, STATUS]);
        assert_eq!(service(OPERATOR).map(|x| x.actuating), Some(true));
        assert!(service("xcav/nothing").is_none());
    }

    #[test]
    fn the_settings_the_contract_lists_as_shared_are_shared() {
        let q = ServiceQos::SINGLE;
        for x in services() {
            let shared = ServiceQos {
                max_publishers: q.max_publishers,
                history_size: q.history_size,
                subscriber_max_buffer_size: q.subscriber_max_buffer_size,
                ..x.qos
            };
            assert_eq!(shared, q, "{}", x.name);
        }
    }

    #[test]
    fn no_data_segment_is_larger_than_two_mib() {
        // A publisher's segment holds max_subscribers × subscriber_max_buffer_size samples
        // (plus history and loans); every subscriber maps and, with mlockall, locks it.
        for x in services() {
            let bytes = x.qos.max_subscribers * x.qos.subscriber_max_buffer_size * x.payload_size;
            assert!(bytes <= 2 << 20, "{}: {bytes} bytes", x.name);
        }
    }
}
