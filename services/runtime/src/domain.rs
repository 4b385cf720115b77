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
        if name.is_empty() || name.len() > Self::MAX_LEN {
            return Err(err("must have 1 to 32 characters"));
        }
        if !name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        {
            return Err(err("only ASCII letters, digits, '-' and '_' are allowed"));
        }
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
    /// Only files named `<prefix><40 hex digits>_…global_mgmt` match, so a domain whose name
    /// extends this one's (`a` and `a_b`) is never touched.
    pub fn remove_management_segment(&self) -> usize {
        // Unknown counts as alive: the segment is never removed from under a live node.
        if self.live_nodes().is_none_or(|n| n > 0) {
            return 0;
        }
        let prefix = format!("xcav_{}_", self.name);
        let Ok(entries) = std::fs::read_dir("/dev/shm") else {
            return 0;
        };
        let mut removed = 0;
        for e in entries.flatten() {
            let file = e.file_name().to_string_lossy().into_owned();
            let Some(rest) = file.strip_prefix(&prefix) else {
                continue;
            };
            let hash_then_node = rest.len() > 41
                && rest.as_bytes()[..40].iter().all(u8::is_ascii_hexdigit)
                && rest.as_bytes()[40] == b'_';
            if hash_then_node
                && file.ends_with(".global_mgmt")
                && std::fs::remove_file(e.path()).is_ok()
            {
                removed += 1;
            }
        }
        removed
    }

    /// Removes every file that carries this domain's prefix, in `/dev/shm` and under the
    /// iceoryx2 root (services, nodes, …), once no node of the domain is alive: what dead nodes
    /// left that iceoryx2 cannot remove itself (a node killed while being created has details
    /// but no monitor). Returns the paths removed; with live nodes (or unknown), none.
    pub fn remove_leftover_files(&self) -> Vec<std::path::PathBuf> {
        let mut removed = Vec::new();
        if self.live_nodes() != Some(0) {
            return removed;
        }
        let prefix = String::from_utf8_lossy(self.config.global.prefix.as_bytes()).into_owned();
        let root = String::from_utf8_lossy(self.config.global.root_path().as_bytes()).into_owned();
        for dir in ["/dev/shm", root.as_str()] {
            remove_prefixed(std::path::Path::new(dir), &prefix, 3, &mut removed);
        }
        removed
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

/// Removes the entries of `dir` (and of its subdirectories, `depth` levels down) whose name
/// starts with `prefix`; a directory left empty by that goes too (iceoryx2 keeps one per node).
fn remove_prefixed(
    dir: &std::path::Path,
    prefix: &str,
    depth: usize,
    removed: &mut Vec<std::path::PathBuf>,
) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        let ours = e.file_name().to_string_lossy().starts_with(prefix);
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        if !ours {
            if is_dir && depth > 0 {
                let before = removed.len();
                remove_prefixed(&path, prefix, depth - 1, removed);
                if removed.len() > before {
                    // Only succeeds when nothing else is in it.
                    let _ = std::fs::remove_dir(&path);
                }
            }
            continue;
        }
        let gone = if is_dir {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        if gone.is_ok() {
            removed.push(path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_management_segment_goes_once_the_domain_is_empty() {
        let name = format!("seg{}", std::process::id());
        let d = Domain::new(&name).expect("domain");
        let longer = Domain::new(&format!("{name}_b")).expect("domain");
        let count = |d: &Domain| {
            std::fs::read_dir("/dev/shm")
                .map(|es| {
                    es.flatten()
                        .filter(|e| {
                            let f = e.file_name().to_string_lossy().into_owned();
                            f.starts_with(&format!("xcav_{}_", d.name()))
                                && f.ends_with(".global_mgmt")
                                && !f[format!("xcav_{}_", d.name()).len()..].starts_with("b_")
                        })
                        .count()
                })
                .unwrap_or(0)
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
}
