//! The bridge's configuration file: raw TOML → a validated [`BridgeConfig`].
//!
//! Safe by default: any topic may be exported, but a topic whose messages can move the machine
//! (shm-types' `ServiceSpec::actuating`: commands, setpoints, weights, run control, the operator,
//! the lockstep barrier) is imported only when it is named under `import_actuating`; listed
//! under `import` it is refused, naming the key to use.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;
use shm_types::qos::ServiceSpec;
use shm_types::Name32;
use xcav_runtime::RealtimeSettings;

/// A configuration that cannot be used, naming the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Read {
        /// The file.
        file: String,
        /// What the OS said.
        reason: String,
    },
    /// The file is not TOML of the expected shape.
    #[error("{file}: {reason}")]
    Parse {
        /// The file.
        file: String,
        /// What the parser said (it names the key).
        reason: String,
    },
    /// A field holds a value the bridge refuses.
    #[error("{file}: `{field}`: {reason}")]
    Invalid {
        /// The file.
        file: String,
        /// The field, e.g. `import[0]`.
        field: String,
        /// Why.
        reason: String,
    },
}

/// Zenoh's role in the network (its `mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Talks to the peers it connects to or that connect to it.
    Peer,
    /// Talks through one router (`connect` names it).
    Client,
    /// Routes for clients and peers.
    Router,
}

impl Mode {
    /// Its name in Zenoh's configuration.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawZenoh {
    mode: Mode,
    #[serde(default)]
    listen: Vec<String>,
    #[serde(default)]
    connect: Vec<String>,
    #[serde(default)]
    config: Option<PathBuf>,
    #[serde(default)]
    scouting: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    namespace: String,
    name: String,
    zenoh: RawZenoh,
    #[serde(default)]
    export: Vec<String>,
    #[serde(default)]
    import: Vec<String>,
    #[serde(default)]
    import_actuating: Vec<String>,
    #[serde(default = "default_takeover_ms")]
    takeover_ms: u64,
    #[serde(default = "default_resend_ms")]
    resend_ms: u64,
    #[serde(default)]
    remote_plant: bool,
    #[serde(default)]
    realtime: RealtimeSettings,
}

fn default_takeover_ms() -> u64 {
    1000
}

fn default_resend_ms() -> u64 {
    500
}

/// The accepted range of `takeover_ms` and `resend_ms`.
const MS_RANGE: std::ops::RangeInclusive<u64> = 10..=60_000;

/// Zenoh settings: the keys here override those of `config`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohSettings {
    /// `peer`, `client` or `router`.
    pub mode: Mode,
    /// Endpoints to listen on (`tcp/127.0.0.1:7447`).
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Zenoh's own configuration file (JSON5): TLS, user-password authentication, access
    /// control. Resolved against the bridge file's directory.
    pub config: Option<PathBuf>,
    /// Multicast and gossip scouting: off unless asked, so the bridge talks only to the
    /// endpoints named here.
    pub scouting: bool,
}

/// Which way a topic goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// From this host's iceoryx2 domain to Zenoh.
    Export,
    /// From Zenoh into this host's domain.
    Import,
}

/// One bridged topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Route {
    /// The contract's service.
    pub spec: ServiceSpec,
    /// Which way.
    pub direction: Direction,
}

/// A validated bridge configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BridgeConfig {
    /// Key prefix every bridge of one machine shares: topic `xcav/plant/state` is the Zenoh key
    /// `<namespace>/xcav/plant/state`.
    pub namespace: String,
    /// This bridge's name in the frames it sends (≤ 32 bytes): who a refused source was.
    pub name: String,
    /// Zenoh's settings.
    pub zenoh: ZenohSettings,
    /// The topics, exports first.
    pub routes: Vec<Route>,
    /// How long a single-publisher topic's source must be silent before another may take it.
    pub takeover: Duration,
    /// How often the last message of a topic that is published seldom and must not be missed
    /// (weights, run control) is sent again, for a bridge that joins later (the contract's
    /// history of one); repeats are recognised and dropped by the importer.
    pub resend: Duration,
    /// This bridge is the stack's plant process, standing in for a plant on another host: it
    /// reports no READY of its own (the remote plant's imported READY is the plant's) and
    /// exits when the remote plant reports DONE, failing when it reports FAILED.
    pub remote_plant: bool,
    /// Scheduling of the bridge process, applied before Zenoh starts its threads, which
    /// inherit it: a bridge on a realtime stack's tick path (the plant on another host)
    /// runs at a realtime priority above the processes that spin for what it carries, or they
    /// (and every SCHED_OTHER process of its host) delay it (docs/bridge.md).
    pub realtime: RealtimeSettings,
}

impl BridgeConfig {
    /// Reads and validates `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_toml(&text, &file, base)
    }

    /// Parses and validates `text` (named `file` in errors; relative paths against `base`).
    pub fn from_toml(text: &str, file: &str, base: &Path) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.into(),
            reason: e.to_string(),
        })?;
        let bad = |field: &str, reason: String| ConfigError::Invalid {
            file: file.into(),
            field: field.into(),
            reason,
        };
        check_namespace(&raw.namespace).map_err(|r| bad("namespace", r))?;
        if raw.name.is_empty() || raw.name.len() > 32 || !raw.name.is_ascii() {
            return Err(bad(
                "name",
                format!("must be 1 to 32 ASCII bytes, got {:?}", raw.name),
            ));
        }
        for (key, ms) in [
            ("takeover_ms", raw.takeover_ms),
            ("resend_ms", raw.resend_ms),
        ] {
            if !MS_RANGE.contains(&ms) {
                return Err(bad(
                    key,
                    format!(
                        "must be within {}..={} ms, got {ms}",
                        MS_RANGE.start(),
                        MS_RANGE.end()
                    ),
                ));
            }
        }
        raw.realtime
            .validate()
            .map_err(|(f, r)| bad(&format!("realtime.{f}"), r))?;
        let zenoh = check_zenoh(raw.zenoh, base).map_err(|(f, r)| bad(&format!("zenoh.{f}"), r))?;

        let mut routes: Vec<Route> = Vec::new();
        let lists = [
            ("export", &raw.export, Direction::Export),
            ("import", &raw.import, Direction::Import),
            ("import_actuating", &raw.import_actuating, Direction::Import),
        ];
        for (key, topics, direction) in lists {
            for (i, topic) in topics.iter().enumerate() {
                let field = format!("{key}[{i}]");
                let spec = shm_types::qos::service(topic).ok_or_else(|| {
                    let known: Vec<String> = shm_types::qos::services()
                        .into_iter()
                        .map(|s| s.name)
                        .collect();
                    bad(
                        &field,
                        format!(
                            "`{topic}` is no topic of contract v{} (topics: {})",
                            shm_types::CONTRACT_VERSION,
                            known.join(", ")
                        ),
                    )
                })?;
                match key {
                    "import" if spec.actuating => {
                        return Err(bad(
                            &field,
                            format!(
                                "`{topic}` can move the machine: a bridge imports it only when \
                                 it is listed under `import_actuating`"
                            ),
                        ))
                    }
                    "import_actuating" if !spec.actuating => {
                        return Err(bad(
                            &field,
                            format!("`{topic}` cannot move the machine: list it under `import`"),
                        ))
                    }
                    _ => {}
                }
                if let Some(first) = routes.iter().find(|r| r.spec.name == *topic) {
                    let how = match (first.direction, direction) {
                        (Direction::Export, Direction::Export)
                        | (Direction::Import, Direction::Import) => "is listed twice",
                        _ => "is both exported and imported: it would come back to itself",
                    };
                    return Err(bad(&field, format!("`{topic}` {how}")));
                }
                routes.push(Route { spec, direction });
            }
        }
        if raw.remote_plant {
            for needed in [shm_types::PLANT_STATE, shm_types::STATUS] {
                let imported = routes
                    .iter()
                    .any(|r| r.spec.name == needed && r.direction == Direction::Import);
                if !imported {
                    return Err(bad(
                        "remote_plant",
                        format!(
                            "a bridge standing in for a remote plant imports `{needed}` (its \
                             state and its READY / DONE)"
                        ),
                    ));
                }
            }
        }
        if routes.is_empty() {
            return Err(bad(
                "export",
                "the bridge names no topic (`export`, `import`, `import_actuating`)".into(),
            ));
        }
        Ok(Self {
            namespace: raw.namespace,
            name: raw.name,
            zenoh,
            routes,
            takeover: Duration::from_millis(raw.takeover_ms),
            resend: Duration::from_millis(raw.resend_ms),
            remote_plant: raw.remote_plant,
            realtime: raw.realtime,
        })
    }

    /// The Zenoh key of a topic.
    pub fn key(&self, topic: &str) -> String {
        format!("{}/{topic}", self.namespace)
    }

    /// The Zenoh key under which every bridge of this namespace announces itself.
    pub fn presence_key(&self, bridge: &str) -> String {
        format!("{}/bridges/{bridge}", self.namespace)
    }

    /// This bridge's name for the frames it sends.
    pub fn source_name(&self) -> Name32 {
        Name32::new(&self.name)
    }
}

/// Zenoh key chunks the bridge accepts: no wildcards, no empty chunk, no admin space.
fn check_namespace(ns: &str) -> Result<(), String> {
    let ok_chunk = |c: &str| {
        !c.is_empty()
            && c.bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'))
    };
    if ns.split('/').all(ok_chunk) {
        Ok(())
    } else {
        Err(format!(
            "must be `/`-separated chunks of letters, digits, `_`, `-` and `.`, got {ns:?}"
        ))
    }
}

fn check_zenoh(raw: RawZenoh, base: &Path) -> Result<ZenohSettings, (&'static str, String)> {
    for (key, list) in [("listen", &raw.listen), ("connect", &raw.connect)] {
        for e in list {
            let proto = e.split_once('/').map(|(p, a)| (p, a.is_empty()));
            match proto {
                Some((p, false)) if !p.is_empty() => {}
                _ => {
                    return Err((
                        key,
                        format!("`{e}` is no Zenoh endpoint (`<protocol>/<address>`, e.g. tcp/127.0.0.1:7447)"),
                    ))
                }
            }
        }
    }
    if raw.mode == Mode::Client && raw.connect.is_empty() {
        return Err(("connect", "a client needs the router to connect to".into()));
    }
    if raw.listen.is_empty() && raw.connect.is_empty() && !raw.scouting {
        return Err((
            "listen",
            "with scouting off, the bridge needs an endpoint to listen on or connect to".into(),
        ));
    }
    let config = raw
        .config
        .map(|p| if p.is_absolute() { p } else { base.join(p) });
    if let Some(p) = &config {
        if !p.is_file() {
            return Err(("config", format!("{} is not a file", p.display())));
        }
    }
    Ok(ZenohSettings {
        mode: raw.mode,
        listen: raw.listen,
        connect: raw.connect,
        config,
        scouting: raw.scouting,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<BridgeConfig, ConfigError> {
        BridgeConfig::from_toml(text, "b.toml", Path::new("."))
    }

    const HEAD: &str = "namespace = \"exc-1\"\nname = \"ipc\"\n\
        [zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:7447\"]\n";

    fn with(body: &str) -> String {
        // Top-level keys must come before the [zenoh] table.
        format!("{body}\n{HEAD}")
    }

    #[test]
    fn a_valid_file_gives_its_routes_in_order() {
        let c = parse(&with(
            "export = [\"xcav/plant/state\"]\nimport = [\"xcav/plant/truth\"]\n\
             import_actuating = [\"xcav/learn/boom/weights\"]",
        ))
        .unwrap();
        let r: Vec<_> = c
            .routes
            .iter()
            .map(|r| (r.spec.name.as_str(), r.direction))
            .collect();
        assert_eq!(
            r,
            [
                ("xcav/plant/state", Direction::Export),
                ("xcav/plant/truth", Direction::Import),
                ("xcav/learn/boom/weights", Direction::Import),
            ]
        );
        assert_eq!(c.key("xcav/plant/state"), "exc-1/xcav/plant/state");
        assert_eq!(c.takeover, Duration::from_millis(1000));
        assert!(!c.zenoh.scouting);
    }

    fn error(body: &str) -> String {
        parse(&with(body)).unwrap_err().to_string()
    }

    #[test]
    fn an_actuating_topic_under_import_is_refused_naming_the_key() {
        let e = error("import = [\"xcav/plant/state\", \"xcav/ctrl/arm/command\"]");
        assert!(e.contains("`import[1]`"), "{e}");
        assert!(e.contains("import_actuating"), "{e}");
        for t in ["xcav/sys/control", "xcav/operator", "xcav/plan/setpoint"] {
            let e = error(&format!("import = [\"{t}\"]"));
            assert!(e.contains("can move the machine"), "{t}: {e}");
        }
    }

    #[test]
    fn realtime_settings_are_read_and_a_bad_priority_is_named() {
        let c = parse(&with(
            "export = [\"xcav/plant/state\"]\nrealtime = { policy = \"fifo\", priority = 70 }",
        ))
        .unwrap();
        assert_eq!(c.realtime.policy, xcav_runtime::SchedPolicy::Fifo);
        assert_eq!(c.realtime.priority, 70);
        let e = error("export = [\"xcav/plant/state\"]\nrealtime = { policy = \"fifo\" }");
        assert!(
            e.contains("`realtime.priority`") && e.contains("1..=99"),
            "{e}"
        );
        let none = parse(&with("export = [\"xcav/plant/state\"]")).unwrap();
        assert!(none.realtime.is_empty(), "nothing asked for unless written");
    }

    #[test]
    fn a_measurement_under_import_actuating_is_refused() {
        let e = error("import_actuating = [\"xcav/plant/state\"]");
        assert!(
            e.contains("`import_actuating[0]`") && e.contains("list it under `import`"),
            "{e}"
        );
    }

    #[test]
    fn unknown_duplicate_and_looping_topics_are_refused() {
        let e = error("export = [\"xcav/plant/stat\"]");
        assert!(
            e.contains("`export[0]`") && e.contains("no topic of contract"),
            "{e}"
        );
        let e = error("export = [\"xcav/plant/state\", \"xcav/plant/state\"]");
        assert!(
            e.contains("`export[1]`") && e.contains("listed twice"),
            "{e}"
        );
        let e = error("export = [\"xcav/plant/state\"]\nimport = [\"xcav/plant/state\"]");
        assert!(
            e.contains("`import[0]`") && e.contains("come back to itself"),
            "{e}"
        );
        let e = error("");
        assert!(e.contains("names no topic"), "{e}");
    }

    #[test]
    fn names_endpoints_and_times_are_checked() {
        let ok = "export = [\"xcav/plant/state\"]\n";
        let e = parse(&format!("{ok}{}", HEAD.replace("exc-1", "exc/*"))).unwrap_err();
        assert!(e.to_string().contains("`namespace`"), "{e}");
        let e = parse(&format!("{ok}{}", HEAD.replace("\"ipc\"", "\"\""))).unwrap_err();
        assert!(e.to_string().contains("`name`"), "{e}");
        let e = parse(&format!(
            "{ok}{}",
            HEAD.replace("tcp/127.0.0.1:7447", "7447")
        ))
        .unwrap_err();
        assert!(e.to_string().contains("`zenoh.listen`"), "{e}");
        let e = parse(&format!("{ok}takeover_ms = 0\n{HEAD}")).unwrap_err();
        assert!(e.to_string().contains("`takeover_ms`"), "{e}");
        let client = HEAD.replace("\"peer\"", "\"client\"");
        let e = parse(&format!("{ok}{client}")).unwrap_err();
        assert!(e.to_string().contains("`zenoh.connect`"), "{e}");
        let e = parse(&format!("{ok}{HEAD}config = \"missing.json5\"\n")).unwrap_err();
        assert!(e.to_string().contains("`zenoh.config`"), "{e}");
        let e = parse(&format!("{ok}remote_plant = true\n{HEAD}")).unwrap_err();
        assert!(
            e.to_string().contains("`remote_plant`") && e.to_string().contains("xcav/plant/state"),
            "{e}"
        );
        let e = parse(&format!("{ok}{HEAD}mode2 = 1\n")).unwrap_err();
        assert!(e.to_string().contains("mode2"), "{e}");
    }

    #[test]
    fn the_shipped_bridge_files_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/bridge");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                BridgeConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 2, "{n} files in {}", dir.display());
    }

    /// The annotated file of docs/bridge.md is a valid file and names every key the parser
    /// knows, so the guide cannot drift from the code.
    #[test]
    fn the_guides_example_is_valid_and_complete() {
        let guide = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/bridge.md"),
        )
        .unwrap();
        let block = guide
            .split("```toml\n")
            .nth(1)
            .and_then(|b| b.split("```").next())
            .expect("a toml block in docs/bridge.md");
        let c = BridgeConfig::from_toml(block, "docs/bridge.md", Path::new(".")).unwrap();
        assert_eq!(c.routes.len(), 4);
        for key in [
            "namespace",
            "name",
            "export",
            "import",
            "import_actuating",
            "takeover_ms",
            "resend_ms",
            "remote_plant",
            "realtime",
            "mode",
            "listen",
            "connect",
            "scouting",
            "config",
        ] {
            assert!(
                block.contains(&format!("\n{key} = ")) || block.contains(&format!("# {key} = ")),
                "docs/bridge.md's example has no `{key}`"
            );
        }
        // And the parser knows no other key: an unknown one is refused.
        let e = BridgeConfig::from_toml(&format!("extra = 1\n{block}"), "x", Path::new("."));
        assert!(e.is_err());
    }
}
