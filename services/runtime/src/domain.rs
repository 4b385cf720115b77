//! A stack's iceoryx2 domain: its own file prefix, and cleanup of what dead nodes left behind.

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// An invalid domain name.
#[derive(Debug, thiserror::Error)]
#[error("invalid domain `{name}`: {reason}")]
pub struct DomainError {
    /// The rejected name.
    pub name: String,
    /// Why it was rejected.
    pub reason: &'static str,
}

/// iceoryx2 could not list the nodes of a domain.
#[derive(Debug, thiserror::Error)]
#[error("cannot list the iceoryx2 nodes of domain `{domain}`: {reason}")]
pub struct NodeListError {
    /// The domain.
    pub domain: String,
    /// iceoryx2's error.
    pub reason: String,
}

/// What [`Domain::remove_stale_resources`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cleanup {
    /// Dead nodes whose resources were removed.
    pub removed: usize,
    /// Dead nodes whose resources could not be removed (another process may hold them).
    pub failed: usize,
}

/// One stack's iceoryx2 domain. All its shared-memory files carry the prefix `xcav_<name>_`, so
/// stacks in different domains (e.g. parallel tests) never see each other's services.
#[derive(Debug, Clone)]
pub struct Domain {
    name: String,
    config: Config,
}

impl Domain {
    /// Longest accepted domain name (iceoryx2 file names are length limited).
    pub const MAX_LEN: usize = 32;

    /// Builds the domain `name` (ASCII letters, digits, `-` and `_`, 1..=32 characters).
    pub fn new(name: &str) -> Result<Self, DomainError> {
        let err = |reason| DomainError {
            name: name.to_string(),
            reason,
        };
        valid_name(name).map_err(err)?;
        let prefix = format!("xcav_{name}_");
        let mut config = Config::default();
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|_| err("not usable as an iceoryx2 file prefix"))?;
        Ok(Self {
            name: name.to_string(),
            config,
        })
    }

    /// The domain name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The iceoryx2 configuration of this domain.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Removes the resources of nodes in this domain whose process died without cleaning up
    /// (e.g. killed with SIGKILL).
    pub fn remove_stale_resources(&self) -> Result<Cleanup, NodeListError> {
        let mut done = Cleanup::default();
        Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(dead) = state {
                match dead.try_remove_stale_resources() {
                    Ok(()) => done.removed += 1,
                    Err(_) => done.failed += 1,
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| self.list_error(e))?;
        Ok(done)
    }

    fn list_error(&self, e: impl std::fmt::Debug) -> NodeListError {
        NodeListError {
            domain: self.name.clone(),
            reason: format!("{e:?}"),
        }
    }

    /// Removes the management segment iceoryx2 keeps in `/dev/shm` for this domain's prefix (it
    /// never removes it itself), once no node of the domain is alive. Returns the number of
    /// files removed; with live nodes, removes nothing.
    ///
    /// Only this domain's own segment matches ([`owner_of`]), never one of a domain whose name
    /// extends this one's (`a` and `a_b`).
    pub fn remove_management_segment(&self) -> usize {
        // Unknown counts as alive: the segment is never removed from under a live node.
        if self.live_nodes() != Some(0) {
            return 0;
        }
        self.own_files()
            .into_iter()
            .filter(|p| p.to_string_lossy().ends_with(".global_mgmt"))
            .filter(|p| std::fs::remove_file(p).is_ok())
            .count()
    }

    /// Removes every iceoryx2 file of this domain, in `/dev/shm` and under the iceoryx2 root
    /// (services, nodes, …), once no node of the domain is alive: what dead nodes left that
    /// iceoryx2 cannot remove itself (a node killed while being created has details but no
    /// monitor). A file is this domain's only if [`owner_of`] names it, so no other domain's
    /// file goes, whatever the two names. A node's or service's directory left empty goes too.
    /// Returns the paths removed; with live nodes (or unknown), none.
    pub fn remove_leftover_files(&self) -> Vec<std::path::PathBuf> {
        if self.live_nodes() != Some(0) {
            return Vec::new();
        }
        let removed: Vec<_> = self
            .own_files()
            .into_iter()
            .filter(|p| std::fs::remove_file(p).is_ok())
            .collect();
        for dir in removed.iter().filter_map(|p| p.parent()) {
            if self.is_id_directory(dir) {
                // Only succeeds when nothing else is in it.
                let _ = std::fs::remove_dir(dir);
            }
        }
        removed
    }

    /// The iceoryx2 files of this domain that exist now: in `/dev/shm`, in the iceoryx2 root,
    /// its `services` and `nodes` directories and their per-service and per-node directories
    /// (named by a decimal id, without prefix: iceoryx2 keeps one per node).
    pub fn own_files(&self) -> Vec<std::path::PathBuf> {
        let root = path_of(self.config.global.root_path().as_bytes());
        let services = path_of(self.config.global.service_dir().as_bytes());
        let nodes = path_of(self.config.global.node_dir().as_bytes());
        let mut dirs = vec![std::path::PathBuf::from("/dev/shm"), root];
        for d in [&services, &nodes] {
            dirs.push(d.clone());
            let ids = std::fs::read_dir(d).into_iter().flatten().flatten();
            dirs.extend(ids.map(|e| e.path()).filter(|p| self.is_id_directory(p)));
        }
        let mut found = Vec::new();
        for dir in dirs {
            for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
                let name = e.file_name();
                let ours = name.to_str().and_then(owner_of) == Some(self.name.as_str());
                if ours && e.file_type().is_ok_and(|t| !t.is_dir()) {
                    found.push(e.path());
                }
            }
        }
        found
    }

    /// Whether `dir` is a per-node or per-service directory of iceoryx2 (`<root>/nodes/<id>`,
    /// `<root>/services/<id>`).
    fn is_id_directory(&self, dir: &std::path::Path) -> bool {
        let parent_ok = dir.parent().is_some_and(|p| {
            p == path_of(self.config.global.service_dir().as_bytes())
                || p == path_of(self.config.global.node_dir().as_bytes())
        });
        let id = dir.file_name().and_then(|n| n.to_str());
        parent_ok && id.is_some_and(is_id) && dir.is_dir()
    }

    /// Number of live nodes in this domain (used to check that a stack has fully stopped);
    /// `None` when iceoryx2 cannot list them.
    pub fn live_nodes(&self) -> Option<usize> {
        let mut alive = 0;
        Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(_) = state {
                alive += 1;
            }
            CallbackProgression::Continue
        })
        .ok()?;
        Some(alive)
    }
}

/// Removes what iceoryx2 keeps of a domain — its management segment and whatever killed
/// processes left — when dropped, once none of the domain's nodes is alive (waiting up to a
/// few seconds for them to go; with a node still alive it removes nothing). The launcher's
/// cleanup, for a domain whose processes a test started itself.
#[derive(Debug)]
pub struct RemovedOnDrop(pub Domain);

impl Drop for RemovedOnDrop {
    fn drop(&mut self) {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while self.0.live_nodes() != Some(0) && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        // Dead nodes first (iceoryx2 removes their services), then any file still left.
        let _ = self.0.remove_stale_resources();
        self.0.remove_leftover_files();
    }
}

impl std::ops::Deref for RemovedOnDrop {
    type Target = Domain;
    fn deref(&self) -> &Domain {
        &self.0
    }
}

fn path_of(bytes: &[u8]) -> std::path::PathBuf {
    String::from_utf8_lossy(bytes).into_owned().into()
}

/// The domain that the iceoryx2 file `file` (a bare file name) belongs to, if it is one of
/// iceoryx2 0.10's files of an xcav domain: `xcav_<domain>_<body><suffix>`, where body and
/// suffix are exactly one of the names iceoryx2 gives its files ([`is_iceoryx2_name`]).
///
/// The answer is exact, not a prefix match: `xcav_a_b_<body>.data` is domain `a_b`'s, never
/// `a`'s. Every body pattern of a suffix has a fixed number of `_`-separated tokens, and the
/// token kinds are disjoint (a hash is exactly 40 hex digits, an id at most 39 decimal digits,
/// the rest are fixed words), so reading `b_<body>` as a body of `a` always fails. Should two
/// readings ever fit, the file is nobody's (`None`): cleanup leaves it alone.
pub fn owner_of(file: &str) -> Option<&str> {
    let rest = file.strip_prefix("xcav_")?;
    let mut owner = None;
    for (i, _) in rest.match_indices('_') {
        let (name, body) = (&rest[..i], &rest[i + 1..]);
        if valid_name(name).is_ok() && is_iceoryx2_name(body) {
            if owner.is_some() {
                return None;
            }
            owner = Some(name);
        }
    }
    owner
}

/// Whether `name` (what follows a domain's prefix) is one of the names iceoryx2 0.10 gives the
/// files of an `ipc` service, node or domain (read from its source: `config.rs`,
/// `service/naming_scheme.rs`, `service/config_scheme.rs` and iceoryx2-cal's dynamic storage,
/// which puts the 40-hex-digit hash of the stored type before the name). `H` is a 40-digit
/// hex hash, `D` a decimal u128 id:
///
/// | suffix | body | what |
/// | --- | --- | --- |
/// | `.data` | `H_D`, `H_D__D`, `H_D__mgmt` | a port's data segment (resizable: segments, management) |
/// | `.connection` | `H_D_D` | a sender–receiver connection |
/// | `.dynamic`, `.event_mgmt`, `.blackboard_mgmt`, `.blackboard_data` | `H_D` | a service's dynamic config, a listener's event state, a blackboard |
/// | `.<D>_<D>_<D>.global_mgmt` | `H_node` | the domain's management segment (the iceoryx2 version) |
/// | `.event` | `D` | a listener's socket |
/// | `.node_monitor`, `.node_monitor_context`, `.node_monitor_owner_lock` | `D` | a node's monitor |
/// | `.port_tag` | `D` | a port of a node |
/// | `.service`, `.service_tag` | `H` | a service's static config, a node's use of it |
/// | `.details` | `node` | a node's details |
/// | `.type_definition` | `payload`, `request`, `response` | a service's type definition |
pub fn is_iceoryx2_name(name: &str) -> bool {
    let Some(dot) = name.find('.') else {
        return false;
    };
    let (body, suffix) = name.split_at(dot);
    let t: Vec<&str> = body.split('_').collect();
    let (h, d) = (|s: &str| is_hash(s), |s: &str| is_id(s));
    match suffix {
        ".data" => match t[..] {
            [a, b] => h(a) && d(b),
            [a, b, "", c] => h(a) && d(b) && (d(c) || c == "mgmt"),
            _ => false,
        },
        ".connection" => matches!(t[..], [a, b, c] if h(a) && d(b) && d(c)),
        ".dynamic" | ".event_mgmt" | ".blackboard_mgmt" | ".blackboard_data" => {
            matches!(t[..], [a, b] if h(a) && d(b))
        }
        ".event"
        | ".node_monitor"
        | ".node_monitor_context"
        | ".node_monitor_owner_lock"
        | ".port_tag" => matches!(t[..], [a] if d(a)),
        ".service" | ".service_tag" => matches!(t[..], [a] if h(a)),
        ".details" => body == "node",
        ".type_definition" => matches!(body, "payload" | "request" | "response"),
        _ => {
            let version = suffix
                .strip_prefix('.')
                .and_then(|v| v.strip_suffix(".global_mgmt"))
                .is_some_and(|v| {
                    let parts: Vec<&str> = v.split('_').collect();
                    parts.len() == 3 && parts.iter().all(|p| is_digits(p))
                });
            version && matches!(t[..], [a, "node"] if h(a))
        }
    }
}

/// A hash in an iceoryx2 file name: SHA-1 as 40 lowercase hex digits.
fn is_hash(s: &str) -> bool {
    s.len() == 40
        && s.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// An id in an iceoryx2 file name: a u128 in decimal (at most 39 digits, so never a hash).
fn is_id(s: &str) -> bool {
    is_digits(s) && s.len() <= 39 && s.parse::<u128>().is_ok()
}

fn is_digits(s: &str) -> bool {
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit())
}

/// Checks a domain name: 1..=[`Domain::MAX_LEN`] ASCII letters, digits, `-` and `_`.
fn valid_name(name: &str) -> Result<(), &'static str> {
    if name.is_empty() || name.len() > Domain::MAX_LEN {
        return Err("must have 1 to 32 characters");
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        return Err("only ASCII letters, digits, '-' and '_' are allowed");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_domain_removed_on_drop_leaves_no_file_once_its_nodes_are_gone() {
        let d = Domain::new(&format!("rod{}", std::process::id())).expect("domain");
        let node = NodeBuilder::new()
            .config(d.config())
            .create::<ipc::Service>()
            .expect("node");
        assert!(!d.own_files().is_empty(), "iceoryx2 made its files");
        let guard = RemovedOnDrop(d.clone());
        drop(node);
        drop(guard);
        assert_eq!(d.own_files(), Vec::<std::path::PathBuf>::new());
    }

    #[test]
    fn the_management_segment_goes_once_the_domain_is_empty() {
        let name = format!("seg{}", std::process::id());
        let d = Domain::new(&name).expect("domain");
        let longer = Domain::new(&format!("{name}_b")).expect("domain");
        let count = |d: &Domain| {
            d.own_files()
                .iter()
                .filter(|p| p.to_string_lossy().ends_with(".global_mgmt"))
                .count()
        };
        let node = NodeBuilder::new()
            .config(d.config())
            .create::<ipc::Service>()
            .expect("node");
        let other = NodeBuilder::new()
            .config(longer.config())
            .create::<ipc::Service>()
            .expect("node");
        assert_eq!(count(&d), 1, "iceoryx2 created the segment");
        assert_eq!(d.remove_management_segment(), 0, "a live node keeps it");
        drop(node);
        assert_eq!(d.remove_management_segment(), 1);
        assert_eq!(count(&d), 0);
        assert_eq!(
            count(&longer),
            1,
            "the longer domain's segment is untouched"
        );
        drop(other);
        assert_eq!(longer.remove_management_segment(), 1);
    }

    #[test]
    fn names_are_validated() {
        assert!(Domain::new("test_1-a").is_ok());
        assert!(Domain::new("").is_err());
        assert!(Domain::new("a/b").is_err());
        assert!(Domain::new(&"x".repeat(33)).is_err());
    }

    const HASH: &str = "0354a209029e7d094a819e2d4030ea331e6caaf0";
    const ID: &str = "1109194622629950549980426012127";

    /// One body (what follows the prefix) of every kind of file iceoryx2 0.10 names.
    fn bodies(hash: &str, id: &str) -> Vec<String> {
        let max = u128::MAX.to_string();
        vec![
            format!("{hash}_{id}.data"),
            format!("{hash}_{id}__3.data"),
            format!("{hash}_{id}__mgmt.data"),
            format!("{hash}_{id}_{max}.connection"),
            format!("{hash}_{id}.dynamic"),
            format!("{hash}_{id}.event_mgmt"),
            format!("{hash}_{id}.blackboard_mgmt"),
            format!("{hash}_{id}.blackboard_data"),
            format!("{hash}_node.0_10_0.global_mgmt"),
            format!("{id}.event"),
            format!("{id}.node_monitor"),
            format!("{id}.node_monitor_context"),
            format!("{id}.node_monitor_owner_lock"),
            format!("{id}.port_tag"),
            format!("{hash}.service"),
            format!("{hash}.service_tag"),
            "node.details".to_string(),
            "payload.type_definition".to_string(),
        ]
    }

    #[test]
    fn every_iceoryx2_file_name_is_recognised() {
        for body in bodies(HASH, ID) {
            assert!(is_iceoryx2_name(&body), "{body}");
            assert_eq!(owner_of(&format!("xcav_a_{body}")), Some("a"), "{body}");
        }
    }

    #[test]
    fn names_that_are_not_iceoryx2_files_belong_to_nobody() {
        let short_hash = &HASH[..39];
        let upper = HASH.to_uppercase();
        let past_u128 = format!("{}0", u128::MAX);
        for body in [
            format!("{short_hash}_{ID}.data"),
            format!("{upper}_{ID}.data"),
            format!("{HASH}_{past_u128}.data"),
            format!("{HASH}_{ID}.unknown"),
            format!("{HASH}_{ID}"),
            format!("{HASH}_-1.dynamic"),
            format!("{HASH}_{ID}_{ID}.data"),
            format!("{HASH}.data"),
            format!("{ID}.service"),
            "node.event".to_string(),
            "x.details".to_string(),
            format!("{HASH}_node.0_10.global_mgmt"),
            String::new(),
        ] {
            assert!(!is_iceoryx2_name(&body), "{body}");
            assert_eq!(owner_of(&format!("xcav_a_{body}")), None, "{body}");
        }
        assert_eq!(owner_of(&format!("iox2_{HASH}.service")), None);
        assert_eq!(owner_of(&format!("xcav_{HASH}.service")), None, "no domain");
        let too_long = "x".repeat(Domain::MAX_LEN + 1);
        assert_eq!(owner_of(&format!("xcav_{too_long}_{HASH}.service")), None);
    }

    /// Domain names built to collide: each a prefix of the next, names made of the tokens that
    /// iceoryx2 puts in its bodies (ids, `node`, `mgmt`, empty tokens), a trailing `_`. Every
    /// file of every one of them is its own and nobody else's.
    #[test]
    fn no_domain_owns_the_files_of_a_domain_whose_name_extends_its_own() {
        let tokens = ["", "b", "1", ID, "node", "mgmt", "3", "-", "0354a2"];
        let mut names = vec!["a".to_string()];
        for _ in 0..3 {
            let longer: Vec<String> = names
                .iter()
                .flat_map(|n| tokens.iter().map(move |t| format!("{n}_{t}")))
                .filter(|n| valid_name(n).is_ok())
                .collect();
            names.extend(longer);
        }
        names.sort();
        names.dedup();
        assert!(names.len() > 500, "{} names", names.len());
        let mut checked = 0;
        for name in &names {
            for body in bodies(HASH, ID) {
                let file = format!("xcav_{name}_{body}");
                assert_eq!(owner_of(&file), Some(name.as_str()), "{file}");
                checked += 1;
            }
        }
        assert!(checked > 9000);
    }

    /// Real iceoryx2 files of three domains, each name a prefix of the next: the shortest one's
    /// cleanup, with the others alive, removes only its own files.
    #[test]
    fn cleanup_removes_exactly_the_domains_own_files() {
        let name = format!("own{}", std::process::id());
        let names = [name.clone(), format!("{name}_"), format!("{name}_b")];
        let domains: Vec<Domain> = names
            .iter()
            .map(|n| Domain::new(n).expect("domain"))
            .collect();
        // Independent of `own_files`: every file under /dev/shm and the iceoryx2 root, any depth.
        fn walk(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
            for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
                if e.path().is_dir() {
                    walk(&e.path(), out);
                } else {
                    out.push(e.path());
                }
            }
        }
        let root = path_of(domains[0].config().global.root_path().as_bytes());
        let files_of = |d: &Domain| {
            let mut all = Vec::new();
            walk(std::path::Path::new("/dev/shm"), &mut all);
            walk(&root, &mut all);
            let prefix = format!("xcav_{}_", d.name());
            all.retain(|p| {
                let file = p.file_name().unwrap_or_default().to_string_lossy();
                let ours = owner_of(&file) == Some(d.name());
                assert!(!ours || file.starts_with(&prefix), "{file}");
                ours
            });
            all.sort();
            all
        };
        let mut held = Vec::new();
        for d in &domains {
            let node = NodeBuilder::new()
                .config(d.config())
                .create::<ipc::Service>()
                .expect("node");
            let service = node
                .service_builder(&"test/topic".try_into().expect("name"))
                .publish_subscribe::<u64>()
                .open_or_create()
                .expect("service");
            let publisher = service.publisher_builder().create().expect("publisher");
            let subscriber = service.subscriber_builder().create().expect("subscriber");
            let event = node
                .service_builder(&"test/event".try_into().expect("name"))
                .event()
                .open_or_create()
                .expect("event");
            let listener = event.listener_builder().create().expect("listener");
            held.push((node, service, publisher, subscriber, event, listener));
        }
        let before: Vec<Vec<_>> = domains.iter().map(files_of).collect();
        for (d, files) in domains.iter().zip(&before) {
            assert!(files.len() >= 10, "{}: {files:?}", d.name());
            let mut own = d.own_files();
            own.sort();
            assert_eq!(&own, files, "{}", d.name());
        }
        assert!(
            domains[0].remove_leftover_files().is_empty(),
            "a live node keeps them"
        );
        held.remove(0);
        // What a node killed while being created leaves: details without a monitor, in a
        // directory of its own, and one shared with another domain's node (ids are unique, so
        // this only happens here, but cleanup must not care).
        let nodes = path_of(domains[0].config().global.node_dir().as_bytes());
        let lone = nodes.join("4242424242424242");
        let shared = nodes.join("4343434343434343");
        for dir in [&lone, &shared] {
            std::fs::create_dir_all(dir).expect("node dir");
            std::fs::write(dir.join(format!("xcav_{name}_node.details")), b"").expect("details");
        }
        let foreign = shared.join(format!("xcav_{name}_b_node.details"));
        std::fs::write(&foreign, b"").expect("details");
        let removed = domains[0].remove_leftover_files();
        assert!(
            files_of(&domains[0]).is_empty(),
            "left: {:?}",
            files_of(&domains[0])
        );
        assert!(
            removed
                .iter()
                .all(|p| before[0].contains(p) || p.starts_with(&lone) || p.starts_with(&shared)),
            "removed another domain's files: {removed:?}"
        );
        assert!(!lone.exists(), "the emptied node directory goes");
        assert!(
            foreign.exists(),
            "the other domain's file in a shared directory stays"
        );
        std::fs::remove_dir_all(&shared).expect("remove");
        for (d, files) in domains.iter().zip(&before).skip(1) {
            assert_eq!(&files_of(d), files, "{} lost files", d.name());
            assert_eq!(d.remove_management_segment(), 0, "{} is alive", d.name());
        }
        drop(held);
        for d in &domains[1..] {
            d.remove_leftover_files();
            assert!(files_of(d).is_empty(), "{}", d.name());
        }
    }
}
