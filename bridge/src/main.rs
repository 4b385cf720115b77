//! `xcav-bridge CONFIG`: the bridge process (see the crate's documentation and docs/bridge.md).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use xcav_bridge::{BridgeConfig, Direction};
use xcav_runtime::{Domain, Shutdown};

/// Mirrors chosen xcav topics between this host's iceoryx2 domain and Zenoh.
#[derive(Debug, Parser)]
#[command(name = "xcav-bridge", version)]
struct Args {
    /// The bridge file (TOML): namespace, name, [zenoh], export, import, import_actuating.
    config: PathBuf,
    /// iceoryx2 domain of this host's stack.
    #[arg(long, env = shm_types::ENV_DOMAIN)]
    domain: String,
    /// Validate the file, print the topics and their Zenoh keys, and exit.
    #[arg(long)]
    check: bool,
    #[command(flatten)]
    verbosity: xcav_cli::Verbosity,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let role = std::env::var(shm_types::ENV_PROCESS).unwrap_or_else(|_| "bridge".into());
    xcav_cli::init_logging(&role, args.verbosity.filter());
    let config = BridgeConfig::load(&args.config)?;
    if args.check {
        for r in &config.routes {
            let way = match r.direction {
                Direction::Export => "export",
                Direction::Import if r.spec.actuating => "import (actuating)",
                Direction::Import => "import",
            };
            println!("{way:<19} {:<26} {}", r.spec.name, config.key(&r.spec.name));
        }
        return Ok(());
    }
    let domain = Domain::new(&args.domain).context("--domain")?;
    // Before Zenoh's runtime starts: its threads inherit this thread's scheduling. A refusal
    // is logged and the bridge carries on, as every process of a stack does.
    if !config.realtime.is_empty() {
        let granted = config.realtime.apply();
        tracing::info!(
            policy = granted.policy.name(),
            priority = granted.priority,
            refused = granted.notes.len(),
            "realtime settings"
        );
    }
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    let reports = xcav_bridge::run(&config, &domain, &role, shutdown)
        .with_context(|| format!("bridge {}", args.config.display()))?;
    for r in reports {
        tracing::info!(
            topic = r.topic,
            direction = ?r.direction,
            forwarded = r.forwarded,
            refused = r.refused,
            repeats = r.repeats,
            "route summary"
        );
    }
    Ok(())
}
