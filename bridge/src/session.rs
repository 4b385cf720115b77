//! The Zenoh session: Zenoh's own configuration file (TLS, user-password authentication,
//! access control) with the bridge file's mode, endpoints and scouting on top; and the
//! presence of the bridges of one namespace, so that a link that drops and comes back is
//! reported.

use zenoh::sample::SampleKind;
use zenoh::Wait;

use crate::config::{BridgeConfig, ZenohSettings};
use crate::BridgeError;

fn zenoh_error(what: &'static str) -> impl Fn(zenoh::Error) -> BridgeError {
    move |e| BridgeError::Zenoh {
        what,
        reason: e.to_string(),
    }
}

/// Zenoh's configuration for these settings.
pub fn zenoh_config(z: &ZenohSettings) -> Result<zenoh::Config, BridgeError> {
    let mut config = match &z.config {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| BridgeError::Zenoh {
            what: "reading zenoh.config",
            reason: format!("{}: {e}", path.display()),
        })?,
        None => zenoh::Config::default(),
    };
    let set = |config: &mut zenoh::Config, key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| BridgeError::Zenoh {
                what: "configuring zenoh",
                reason: format!("{key} = {value}: {e}"),
            })
    };
    set(&mut config, "mode", json(z.mode.name()))?;
    // Always: Zenoh's default for a peer is to listen on every interface at a random port,
    // and this bridge listens only where its file says.
    set(&mut config, "listen/endpoints", json(&z.listen))?;
    if !z.connect.is_empty() {
        set(&mut config, "connect/endpoints", json(&z.connect))?;
    }
    let scouting = json(&z.scouting);
    set(&mut config, "scouting/multicast/enabled", scouting.clone())?;
    set(&mut config, "scouting/gossip/enabled", scouting)?;
    Ok(config)
}

/// JSON text of a value (strings quoted and escaped).
fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// Opens the session.
pub fn open(config: &BridgeConfig) -> Result<zenoh::Session, BridgeError> {
    let z = zenoh_config(&config.zenoh)?;
    zenoh::open(z)
        .wait()
        .map_err(zenoh_error("opening the zenoh session"))
}

/// This bridge's presence token and the watch on the others': every bridge of the namespace
/// joining or leaving is logged (a dropped link shows as the remote bridge leaving, its
/// return as joining again).
pub struct Presence {
    _token: zenoh::liveliness::LivelinessToken,
    _watch: zenoh::pubsub::Subscriber<()>,
}

impl Presence {
    /// Announces this bridge and watches the others.
    pub fn announce(session: &zenoh::Session, config: &BridgeConfig) -> Result<Self, BridgeError> {
        let token = session
            .liveliness()
            .declare_token(config.presence_key(&config.name))
            .wait()
            .map_err(zenoh_error("announcing the bridge"))?;
        let me = config.presence_key(&config.name);
        let prefix = config.presence_key("");
        let watch = session
            .liveliness()
            .declare_subscriber(config.presence_key("*"))
            .history(true)
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                if key == me {
                    return;
                }
                let who = key.strip_prefix(&prefix).unwrap_or(key);
                match sample.kind() {
                    SampleKind::Put => tracing::info!(bridge = who, "a bridge joined"),
                    SampleKind::Delete => {
                        tracing::warn!(bridge = who, "a bridge left (or its link dropped)")
                    }
                }
            })
            .wait()
            .map_err(zenoh_error("watching the other bridges"))?;
        Ok(Self {
            _token: token,
            _watch: watch,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Mode;

    #[test]
    fn the_file_settings_reach_zenoh() {
        let z = ZenohSettings {
            mode: Mode::Client,
            listen: vec![],
            connect: vec!["tcp/127.0.0.1:7447".into()],
            config: None,
            scouting: false,
        };
        let c = zenoh_config(&z).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(
            c.get_json("connect/endpoints").unwrap(),
            "[\"tcp/127.0.0.1:7447\"]"
        );
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("listen/endpoints").unwrap(), "[]");
    }
}
