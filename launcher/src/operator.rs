//! `xcav operator enable | estop`: the operator's side of the safety envelope. `enable` holds
//! the enable while it runs, a heartbeat on `xcav/operator` every `operator.heartbeat_ms` (every
//! command publisher zeroes its commands `operator.timeout_ms` after the last one, so the enable
//! dies with this process); `estop` sets the emergency stop, which every command publisher
//! latches for the rest of the run.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use shm_types::{Header, Operator, OPERATOR, WAIT_NONE};
use xcav_runtime::{Granted, Lifecycle, Runtime, ServiceQos, Shutdown};

use crate::tools::DomainArg;

/// `xcav operator`.
#[derive(Debug, clap::Args)]
pub struct OperatorArgs {
    /// What to send.
    #[command(subcommand)]
    pub action: OperatorAction,
    /// The stack's domain (set by the launcher for a `[[process]]`; default: the only one with
    /// live nodes).
    #[arg(long, global = true, env = shm_types::ENV_DOMAIN)]
    pub domain: Option<String>,
    /// The stack, for `operator.heartbeat_ms` (set by the launcher for a `[[process]]`).
    #[arg(long, global = true, env = shm_types::ENV_STACK)]
    pub stack: Option<std::path::PathBuf>,
    /// Stop after this many seconds (default: `enable` until SIGINT / SIGTERM, `estop` 1 s).
    #[arg(long, global = true)]
    pub duration: Option<f64>,
}

/// What `xcav operator` sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::Subcommand)]
pub enum OperatorAction {
    /// Hold the enable while this runs (a dead-man: stopping it disables the commands).
    Enable,
    /// Set the emergency stop: every command is 0 for the rest of the run.
    Estop,
}

/// Runs `xcav operator`.
pub fn run(a: OperatorArgs) -> Result<()> {
    let domain = DomainArg {
        domain: a.domain.clone(),
    }
    .resolve()?;
    let heartbeat_ms = match &a.stack {
        Some(path) => xcav_stack::Stack::load(path)?
            .operator
            .map_or(50.0, |o| o.heartbeat_ms),
        None => 50.0,
    };
    let duration = match (a.duration, a.action) {
        (Some(d), _) if !(d.is_finite() && d > 0.0 && d <= 86_400.0) => {
            anyhow::bail!("--duration {d}: must be in (0, 86400] s")
        }
        (Some(d), _) => Some(Duration::from_secs_f64(d)),
        (None, OperatorAction::Enable) => None,
        (None, OperatorAction::Estop) => Some(Duration::from_secs(1)),
    };
    let shutdown = Shutdown::install().context("installing the signal handlers")?;
    let rt = Runtime::with_shutdown(&domain, "operator", shutdown.clone())?;
    let mut out = rt
        .publisher::<Operator>(OPERATOR, ServiceQos::SHARED)
        .with_context(|| format!("publishing on {OPERATOR}"))?;
    let mut life = Lifecycle::new(&rt, false)?;
    let (enable, estop) = match a.action {
        OperatorAction::Enable => (1, 0),
        OperatorAction::Estop => (0, 1),
    };
    // The first heartbeat before READY: a stack starts only with the enable already there.
    out.publish(Operator {
        header: Header::default(),
        enable,
        estop,
    })?;
    life.ready(WAIT_NONE, &Granted::current())?;
    let start = Instant::now();
    let period = Duration::from_secs_f64(heartbeat_ms / 1000.0);
    while !shutdown.requested() && duration.is_none_or(|d| start.elapsed() < d) {
        out.publish(Operator {
            header: Header::default(),
            enable,
            estop,
        })?;
        std::thread::sleep(period);
    }
    // Leaving: say so at once instead of letting the heartbeat time out.
    out.publish(Operator {
        header: Header::default(),
        enable: 0,
        estop,
    })?;
    life.done()?;
    Ok(())
}
