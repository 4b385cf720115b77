//! The command line every xcav process shares, apart from the runtime core (which knows
//! nothing of arguments or log output):
//!
//! - [`CommonArgs`]: the stack's inputs to a process (CONTRACT.md, "Inputs"), as flags or the
//!   environment the launcher sets;
//! - [`Verbosity`]: `-v` / `-q`, the log level of the launcher and, through `RUST_LOG`, of every
//!   process it starts;
//! - [`init_logging`]: human-readable `tracing` lines on stderr.

#![warn(missing_docs)]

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
/// else `info`.
fn env_filter(filter: Option<&str>) -> tracing_subscriber::EnvFilter {
    use tracing_subscriber::EnvFilter;
    match filter {
        Some(f) => EnvFilter::new(f),
        None => EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
    }
}

/// Initialises `tracing` for a process: human-readable lines on stderr, filtered by `filter`
/// (`-v` / `-q`), else by `RUST_LOG` (default `info`).
pub fn init_logging(role: &str, filter: Option<&str>) {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(env_filter(filter))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .without_time()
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
    fn verbose_and_quiet_together_are_refused() {
        assert!(Cli::try_parse_from(["x", "-v", "-q"]).is_err());
    }
}
