//! What is running, without joining it: the domains on this machine and the services of one,
//! with their payload types and ports (the data behind `xcav domains` and `xcav topics`).

use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use shm_types::{ForMessage, Message};

use crate::{owner_of, Domain, RuntimeError};

/// One domain found on this machine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DomainInfo {
    /// Domain name.
    pub name: String,
    /// Services it holds.
    pub services: usize,
    /// Nodes alive in it (0: leftovers of a stopped stack; `None`: iceoryx2 could not list them).
    pub live_nodes: Option<usize>,
}

/// One service of a domain.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Service name.
    pub name: String,
    /// `publish-subscribe` or `event`.
    pub pattern: &'static str,
    /// Payload type name (publish-subscribe).
    pub type_name: String,
    /// Payload size in bytes (publish-subscribe).
    pub payload_size: usize,
    /// Publishers, or notifiers of an event service (`None` when the payload is not a message
    /// of this contract version, so the service cannot be opened to count them).
    pub publishers: Option<usize>,
    /// Subscribers, or listeners of an event service.
    pub subscribers: Option<usize>,
}

/// The domains whose services exist on this machine (from iceoryx2's service directory, whose
/// entries are named `xcav_<domain>_<hash>.service`; [`owner_of`] reads the domain exactly).
pub fn domains() -> Vec<DomainInfo> {
    let dir = iceoryx2::config::Config::default().global.service_dir();
    let dir = std::path::PathBuf::from(dir.to_string());
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        if let Some(name) = owner_of(&file).filter(|_| file.ends_with(".service")) {
            *counts.entry(name.to_string()).or_default() += 1;
        }
    }
    counts
        .into_iter()
        .map(|(name, services)| {
            let live_nodes = Domain::new(&name).ok().and_then(|d| d.live_nodes());
            DomainInfo {
                name,
                services,
                live_nodes,
            }
        })
        .collect()
}

/// The services of `domain`, sorted by name.
pub fn topics(domain: &Domain) -> Result<Vec<TopicInfo>, RuntimeError> {
    let mut found = Vec::new();
    ipc::Service::list(domain.config(), |details| {
        let s = &details.static_details;
        let name = s.name().to_string();
        match s.messaging_pattern() {
            MessagingPattern::PublishSubscribe(_) => {
                let payload = &s.publish_subscribe().message_type_details().payload;
                found.push((name, true, payload.type_name().to_string(), payload.size()));
            }
            MessagingPattern::Event(_) => found.push((name, false, String::new(), 0)),
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| RuntimeError::Service {
        service: format!("(all of domain {})", domain.name()),
        reason: format!("cannot list: {e:?}"),
    })?;
    let node = NodeBuilder::new()
        .config(domain.config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| RuntimeError::Node {
            node: "introspection".into(),
            reason: format!("{e:?}"),
        })?;
    let mut out: Vec<TopicInfo> = found
        .into_iter()
        .map(|(name, pubsub, type_name, payload_size)| {
            let (publishers, subscribers) = if pubsub {
                count_pubsub(&node, &name, &type_name)
            } else {
                count_event(&node, &name)
            };
            TopicInfo {
                name,
                pattern: if pubsub { "publish-subscribe" } else { "event" },
                type_name,
                payload_size,
                publishers,
                subscribers,
            }
        })
        .collect();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

fn count_pubsub(
    node: &Node<ipc::Service>,
    name: &str,
    type_name: &str,
) -> (Option<usize>, Option<usize>) {
    struct Count<'a> {
        node: &'a Node<ipc::Service>,
        name: ServiceName,
    }
    impl ForMessage for Count<'_> {
        type Output = Option<(usize, usize)>;
        fn run<T: Message>(self) -> Self::Output {
            let s = self
                .node
                .service_builder(&self.name)
                .publish_subscribe::<T>()
                .open()
                .ok()?;
            let d = s.dynamic_config();
            Some((d.number_of_publishers(), d.number_of_subscribers()))
        }
    }
    let Ok(sname) = ServiceName::new(name) else {
        return (None, None);
    };
    match shm_types::for_message(type_name, Count { node, name: sname }).flatten() {
        Some((p, s)) => (Some(p), Some(s)),
        None => (None, None),
    }
}

fn count_event(node: &Node<ipc::Service>, name: &str) -> (Option<usize>, Option<usize>) {
    let Ok(sname) = ServiceName::new(name) else {
        return (None, None);
    };
    match node.service_builder(&sname).event().open() {
        Ok(s) => {
            let d = s.dynamic_config();
            (Some(d.number_of_notifiers()), Some(d.number_of_listeners()))
        }
        Err(_) => (None, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node_with(d: &Domain, service: &str) -> (Node<ipc::Service>, impl Sized) {
        let node = NodeBuilder::new()
            .config(d.config())
            .create::<ipc::Service>()
            .expect("node");
        let s = node
            .service_builder(&service.try_into().expect("name"))
            .publish_subscribe::<u64>()
            .open_or_create()
            .expect("service");
        (node, s)
    }

    #[test]
    fn domains_and_topics_keep_a_domain_apart_from_one_whose_name_extends_it() {
        let name = format!("intro{}", std::process::id());
        let a = crate::RemovedOnDrop(Domain::new(&name).expect("domain"));
        let ab = crate::RemovedOnDrop(Domain::new(&format!("{name}_b")).expect("domain"));
        let _a = node_with(&a, "only/in_a");
        let _ab1 = node_with(&ab, "only/in_ab");
        let _ab2 = node_with(&ab, "also/in_ab");
        let found: Vec<DomainInfo> = domains()
            .into_iter()
            .filter(|d| d.name.starts_with(&name))
            .collect();
        let summary: Vec<(&str, usize, Option<usize>)> = found
            .iter()
            .map(|d| (d.name.as_str(), d.services, d.live_nodes))
            .collect();
        assert_eq!(
            summary,
            [(a.name(), 1, Some(1)), (ab.name(), 2, Some(2))],
            "{found:?}"
        );
        let names = |d: &Domain| -> Vec<String> {
            topics(d)
                .expect("topics")
                .into_iter()
                .map(|t| t.name)
                .collect()
        };
        assert_eq!(names(&a), ["only/in_a"]);
        assert_eq!(names(&ab), ["also/in_ab", "only/in_ab"]);
    }
}
