//! `xcav-bridge`: mirrors chosen topics of a stack between this host's iceoryx2 domain and
//! Zenoh, so that a stack's processes can run on several hosts (the plant's I/O on the
//! machine's controller, the learner on a stronger computer, a monitor in an office).
//!
//! - [`config`]: the bridge file, validated; safe by default (a topic that can move the
//!   machine is imported only when named under `import_actuating`).
//! - [`frame`]: the contract's bytes behind a header naming type, size and sender; a mismatch
//!   is refused, never reinterpreted.
//! - [`export`] / [`import`]: one thread per topic; an import hands messages on with the
//!   original sequence and stamps and takes one source at a time for a single-publisher topic.
//! - [`session`]: Zenoh's configuration (its own file for TLS, authentication and access
//!   control, then the bridge's endpoints) and the presence of the other bridges.
//!
//! The guide is `docs/bridge.md`.

#![warn(missing_docs)]

pub mod config;
pub mod export;
pub mod frame;
pub mod import;
pub mod route;
pub mod session;

use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use shm_types::{ForMessage, Message, Status, STATE_DONE, STATE_FAILED, STATUS, WAIT_BLOCK};
use xcav_runtime::{
    Domain, Granted, Lifecycle, Runtime, RuntimeError, ServiceQos, Shutdown, Subscriber,
};

pub use config::{BridgeConfig, ConfigError, Direction, Route};
use route::RouteStats;

/// What can stop a bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Its configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// iceoryx2, through the runtime.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Zenoh.
    #[error("{what}: {reason}")]
    Zenoh {
        /// What the bridge was doing.
        what: &'static str,
        /// What Zenoh said.
        reason: String,
    },
    /// An imported single-publisher topic has a publisher in this domain already.
    #[error(
        "importing `{topic}`: this domain has its publisher already (one is allowed), so the \
         bridge would be a second source; stop that publisher or do not import the topic \
         ({reason})"
    )]
    SecondSource {
        /// The topic.
        topic: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// The plant this bridge stands in for reported FAILED.
    #[error("the remote plant (pid {pid} on its host) reported FAILED")]
    RemotePlantFailed {
        /// Its pid on its host.
        pid: u32,
    },
    /// A route's thread ended with a panic.
    #[error("the thread of `{0}` panicked")]
    Panicked(String),
}

/// What one route did, for the summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RouteReport {
    /// The topic.
    pub topic: String,
    /// Which way.
    pub direction: Direction,
    /// Messages handed on.
    pub forwarded: u64,
    /// Frames refused.
    pub refused: u64,
    /// Repeats sent (export) or dropped (import).
    pub repeats: u64,
}

/// How often the main thread looks at its routes and the shutdown flag.
const POLL: Duration = Duration::from_millis(50);

/// The remote plant's end, from the statuses imported so far: `Some(Ok)` on its DONE,
/// `Some(Err)` on its FAILED. The remote plant reports role `plant`; this process's own reports
/// (same pid and role) are not its.
fn remote_plant_end(
    watch: &mut Subscriber<Status>,
    own_role: &str,
) -> Result<Option<Result<(), BridgeError>>, BridgeError> {
    while let Some(st) = watch.try_recv()? {
        let own = st.pid == std::process::id() && st.role.as_str() == own_role;
        if own || st.role.as_str() != "plant" {
            continue;
        }
        match st.state {
            STATE_DONE => return Ok(Some(Ok(()))),
            STATE_FAILED => return Ok(Some(Err(BridgeError::RemotePlantFailed { pid: st.pid }))),
            _ => {}
        }
    }
    Ok(None)
}

/// A random source id: a restarted bridge is a new source.
fn source_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(xcav_runtime::clock::now_ns());
    h.write_u32(std::process::id());
    h.finish()
}

struct Spawn<'a> {
    route: &'a Route,
    config: &'a BridgeConfig,
    source: frame::Source,
    domain: Domain,
    role: String,
    shutdown: Shutdown,
    session: zenoh::Session,
    stats: Arc<RouteStats>,
    /// `true` once the route is up, `false` when it ended with an error (its error comes with
    /// the thread's join).
    ready: mpsc::Sender<bool>,
}

impl ForMessage for Spawn<'_> {
    type Output = std::io::Result<std::thread::JoinHandle<Result<(), BridgeError>>>;

    fn run<T: Message>(self) -> Self::Output {
        let Spawn {
            route,
            config,
            source,
            domain,
            role,
            shutdown,
            session,
            stats,
            ready,
        } = self;
        let key = config.key(&route.spec.name);
        let spec = route.spec.clone();
        let (direction, resend, takeover) = (route.direction, config.resend, config.takeover);
        let name = format!("{:?} {}", direction, spec.name);
        std::thread::Builder::new().name(name).spawn(move || {
            let signal = ready.clone();
            let result = (|| {
                let rt = Runtime::with_shutdown(&domain, &role, shutdown)?;
                let up = move || {
                    let _ = signal.send(true);
                };
                match direction {
                    Direction::Export => export::Export {
                        spec,
                        key,
                        source,
                        resend,
                        stats,
                    }
                    .run::<T>(&rt, &session, up),
                    Direction::Import => import::Import {
                        spec,
                        key,
                        me: source,
                        takeover,
                        stats,
                    }
                    .run::<T>(&rt, &session, up),
                }
            })();
            if result.is_err() {
                let _ = ready.send(false);
            }
            result
        })
    }
}

/// Runs the bridge in `domain` until `shutdown` is requested or a route fails: reports
/// STARTING, opens Zenoh, starts every route, reports READY once all are up, DONE at the end.
pub fn run(
    config: &BridgeConfig,
    domain: &Domain,
    role: &str,
    shutdown: Shutdown,
) -> Result<Vec<RouteReport>, BridgeError> {
    let rt = Runtime::with_shutdown(domain, role, shutdown.clone())?;
    let mut life = Lifecycle::new(&rt, false)?;
    // Standing in for a remote plant: its life cycle arrives through the status route.
    let mut plant_watch = match config.remote_plant {
        true => Some(rt.polled_subscriber::<Status>(STATUS, ServiceQos::LIFECYCLE, 64)?),
        false => None,
    };
    let result = run_routes(
        config,
        domain,
        role,
        &shutdown,
        &mut life,
        plant_watch.as_mut(),
    );
    match &result {
        Ok(_) => life.done()?,
        Err(_) => {
            let _ = life.failed();
        }
    }
    result
}

fn run_routes(
    config: &BridgeConfig,
    domain: &Domain,
    role: &str,
    shutdown: &Shutdown,
    life: &mut Lifecycle,
    mut plant_watch: Option<&mut Subscriber<Status>>,
) -> Result<Vec<RouteReport>, BridgeError> {
    let session = session::open(config)?;
    let _presence = session::Presence::announce(&session, config)?;
    let source = frame::Source {
        id: source_id(),
        name: config.source_name(),
    };
    let (tx, rx) = mpsc::channel();
    let mut threads = Vec::new();
    let mut stats = Vec::new();
    for route in &config.routes {
        let s = Arc::new(RouteStats::default());
        let spawn = Spawn {
            route,
            config,
            source,
            domain: domain.clone(),
            role: role.to_string(),
            shutdown: shutdown.clone(),
            session: session.clone(),
            stats: Arc::clone(&s),
            ready: tx.clone(),
        };
        let handle = shm_types::for_message(route.spec.payload, spawn)
            .ok_or_else(|| BridgeError::Zenoh {
                what: "starting a route",
                reason: format!("no message type {} in this build", route.spec.payload),
            })?
            .map_err(|e| BridgeError::Zenoh {
                what: "starting a route's thread",
                reason: e.to_string(),
            })?;
        threads.push((route, handle));
        stats.push(s);
    }
    drop(tx);
    // Every route up, or the first that failed (its error comes with the join below).
    let mut up = 0;
    let mut failure = None;
    let mut start_failed = false;
    while up < threads.len() && !start_failed {
        match rx.recv_timeout(POLL) {
            Ok(true) => up += 1,
            Ok(false) => start_failed = true,
            Err(mpsc::RecvTimeoutError::Timeout) if shutdown.requested() => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    if !start_failed && up == threads.len() {
        if plant_watch.is_some() {
            tracing::info!(
                routes = threads.len(),
                namespace = config.namespace,
                "bridge up, standing in for the remote plant: its READY is the plant's"
            );
        } else {
            life.ready(WAIT_BLOCK, &Granted::current())?;
            tracing::info!(
                routes = threads.len(),
                namespace = config.namespace,
                "bridge ready"
            );
        }
        while !shutdown.requested() && threads.iter().all(|(_, h)| !h.is_finished()) {
            if let Some(watch) = plant_watch.as_deref_mut() {
                match remote_plant_end(watch, role)? {
                    Some(Ok(())) => {
                        tracing::info!("the remote plant finished");
                        break;
                    }
                    Some(Err(e)) => {
                        failure = Some(e);
                        break;
                    }
                    None => {}
                }
            }
            std::thread::sleep(POLL);
        }
    }
    shutdown.request();
    let mut first_error = failure;
    let mut reports = Vec::new();
    for ((route, handle), s) in threads.into_iter().zip(&stats) {
        let joined = handle
            .join()
            .unwrap_or_else(|_| Err(BridgeError::Panicked(route.spec.name.clone())));
        if let Err(e) = joined {
            first_error.get_or_insert(e);
        }
        use std::sync::atomic::Ordering::Relaxed;
        reports.push(RouteReport {
            topic: route.spec.name.clone(),
            direction: route.direction,
            forwarded: s.forwarded.load(Relaxed),
            refused: s.refused.load(Relaxed),
            repeats: s.repeats.load(Relaxed),
        });
    }
    match first_error {
        Some(e) => Err(e),
        None => Ok(reports),
    }
}
