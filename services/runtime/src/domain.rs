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
    /// (e.g. killed with SIGKILL). Returns (removed, failed).
    pub fn remove_stale_resources(&self) -> (usize, usize) {
        let mut removed = 0;
        let mut failed = 0;
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(dead) = state {
                match dead.try_remove_stale_resources() {
                    Ok(()) => removed += 1,
                    Err(_) => failed += 1,
                }
            }
            CallbackProgression::Continue
        });
        (removed, failed)
    }

    /// Number of live nodes in this domain (used to check that a stack has fully stopped).
    pub fn live_nodes(&self) -> usize {
        let mut alive = 0;
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(_) = state {
                alive += 1;
            }
            CallbackProgression::Continue
        });
        alive
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_validated() {
        assert!(Domain::new("test_1-a").is_ok());
        assert!(Domain::new("").is_err());
        assert!(Domain::new("a/b").is_err());
        assert!(Domain::new(&"x".repeat(33)).is_err());
    }
}
