//! The command line every xcav process shares, apart from the runtime core (which knows
//! nothing of arguments or log output):
//!
//! - [`CommonArgs`]: the stack's inputs to a process (CONTRACT.md, "Inputs"), as flags or the
//!   environment the launcher sets;
//! - [`Verbosity`]: `-v` / `-q`, the log level of the launcher and, through `RUST_LOG`, of every
//!   process it starts;
//! - [`init_logging`]: human-readable `tracing` lines on stderr.

#![warn(missing_docs)]

use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// Command-line arguments every stack process takes (the launcher passes them as environment).
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// The (resolved) stack file.
    #[arg(long, env = shm_types::ENV_STACK)]
    pub stack: std::path::PathBuf,
    /// iceoryx2 domain of the stack.
    #[arg(long, env = shm_types::ENV_DOMAIN)]
    pub domain: String,
    /// Acknowledge every tick on `xcav/sys/done` (lockstep mode).
    #[arg(long, env = shm_types::ENV_LOCKSTEP, default_value_t = false)]
    pub lockstep: bool,
    /// This process's `[[process]]` name in the stack (its wait strategy and realtime
    /// settings); without it the process blocks and asks for no realtime settings.
    #[arg(long, env = shm_types::ENV_PROCESS)]
    pub process: Option<String>,
}

/// `-v` / `-q`: more or less log output (global: before or after the subcommand).
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct Verbosity {
    /// More log output: `-v` debug, `-vv` trace (the stack's processes too).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Less output: `-q` warnings only and no run summary, `-qq` errors only.
    #[arg(short, long, action = clap::ArgAction::Count, global = true, conflicts_with = "verbose")]
    pub quiet: u8,
}

impl Verbosity {
    /// The `RUST_LOG` filter `-v` / `-q` ask for; `None` without either (then `RUST_LOG`, or
    /// `info`).
    pub fn filter(&self) -> Option<&'static str> {
        match (self.verbose, self.quiet) {
            (0, 0) => None,
            (1, _) => Some("debug"),
            (v, _) if v >= 2 => Some("trace"),
            (_, 1) => Some("warn"),
            _ => Some("error"),
        }
    }

    /// True with `-q`: the launcher prints no run summary.
    pub fn is_quiet(&self) -> bool {
        self.quiet > 0
    }
}

/// The log filter in force: `filter` if given (from [`Verbosity::filter`]), else `RUST_LOG`,
/// else `info`. `RUST_LOG` takes `level` and `target=level` directives, comma-separated
/// (tracing-subscriber's `Targets`: no span filters, whose regex engine `EnvFilter` would add
/// to every process's build); one that does not parse is named on stderr and `info` used.
fn log_filter(filter: Option<&str>) -> Targets {
    let info = || Targets::new().with_default(LevelFilter::INFO);
    let (source, text) = match filter {
        Some(f) => ("-v/-q", f.to_owned()),
        None => match std::env::var("RUST_LOG") {
            Ok(v) if !v.trim().is_empty() => ("RUST_LOG", v),
            _ => return info(),
        },
    };
    text.parse().unwrap_or_else(|e| {
        eprintln!("{source}={text:?} is not a log filter ({e}): logging at info");
        info()
    })
}

/// Initialises `tracing` for a process: human-readable lines on stderr, filtered by `filter`
/// (`-v` / `-q`), else by `RUST_LOG` (default `info`).
pub fn init_logging(role: &str, filter: Option<&str>) {
    let _ = tracing_subscriber::fmt()
        // The level is the filter's to decide (the builder alone stops at info).
        .with_max_level(LevelFilter::TRACE)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .without_time()
        .finish()
        .with(log_filter(filter))
        .try_init();
    tracing::debug!(role, "logging initialised");
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        v: Verbosity,
    }

    fn filter(args: &[&str]) -> Option<&'static str> {
        Cli::try_parse_from(std::iter::once("x").chain(args.iter().copied()))
            .unwrap()
            .v
            .filter()
    }

    #[test]
    fn each_v_and_q_moves_the_level_one_step() {
        assert_eq!(filter(&[]), None);
        assert_eq!(filter(&["-v"]), Some("debug"));
        assert_eq!(filter(&["-vv"]), Some("trace"));
        assert_eq!(filter(&["-vvv"]), Some("trace"));
        assert_eq!(filter(&["-q"]), Some("warn"));
        assert_eq!(filter(&["-qq"]), Some("error"));
        assert_eq!(filter(&["--quiet"]), Some("warn"));
    }

    #[test]
    fn every_verbosity_is_a_filter_and_rust_log_takes_target_directives() {
        for level in ["debug", "trace", "warn", "error"] {
            let t = log_filter(Some(level));
            assert_eq!(t.default_level(), Some(level.parse().unwrap()), "{level}");
        }
        let t: Targets = "warn,xcav_controller=debug".parse().unwrap();
        assert!(t.would_enable("xcav_controller::tick", &tracing::Level::DEBUG));
        assert!(!t.would_enable("xcav_planner", &tracing::Level::INFO));
        // A level that is none is refused (and then named on stderr, `info` used).
        assert!("xcav_controller=loud".parse::<Targets>().is_err());
        assert!("warn,a=b=c".parse::<Targets>().is_err());
    }

    #[test]
    fn verbose_and_quiet_together_are_refused() {
        assert!(Cli::try_parse_from(["x", "-v", "-q"]).is_err());
    }
}
