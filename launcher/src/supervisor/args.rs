//! The command line of `xcav run` and `xcav collect`: the stack and the overrides.

use std::path::PathBuf;

use xcav_stack::Clock;

/// `xcav run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Stack file; default: the embedded leveling stack (it writes to `./runs/`).
    pub stack: Option<PathBuf>,
    #[command(flatten)]
    pub common: LaunchOptions,
}

/// `xcav collect`.
#[derive(Debug, clap::Args)]
pub struct CollectArgs {
    /// Stack file; default: the embedded golden-sample collection stack.
    pub stack: Option<PathBuf>,
    #[command(flatten)]
    pub common: LaunchOptions,
}

/// Options shared by `run` and `collect`.
#[derive(Debug, Default, clap::Args)]
pub struct LaunchOptions {
    /// iceoryx2 domain (default: one of its own per launcher).
    #[arg(long)]
    pub domain: Option<String>,
    /// Record to this MCAP file instead of the stack's `[record] path`.
    #[arg(long, alias = "out")]
    pub record: Option<PathBuf>,
    /// Replace a finished recording at the recording path (default: it is kept as
    /// `<stem>.<n>.<ext>`, the next free number).
    #[arg(long)]
    pub replace: bool,
    /// Run length [s], overriding `run.duration_s`.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Clock mode, overriding `run.clock`.
    #[arg(long, value_enum)]
    pub clock: Option<ClockArg>,
    /// Seed, overriding `run.seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Control period [ms], overriding `run.period_ms`.
    #[arg(long)]
    pub period_ms: Option<f64>,
    /// Wait strategy for every process, overriding each `[[process]]`'s `wait` (with the
    /// strategy's default parameters).
    #[arg(long, value_enum)]
    pub wait: Option<WaitArg>,
    /// Ask for no realtime settings (drops every `[[process]]`'s `realtime`).
    #[arg(long)]
    pub no_realtime: bool,
    /// No summary at the end: the global `-q` (set by `main`).
    #[arg(skip)]
    pub quiet: bool,
    /// Serve the stack's topics live to Foxglove over WebSocket (a process of its own, off the
    /// control path): `--foxglove` at 127.0.0.1:8765, `--foxglove=HOST:PORT` elsewhere (the
    /// address needs the `=`, so `--foxglove STACK` still reads STACK as the stack).
    #[arg(
        long,
        value_name = "HOST:PORT",
        num_args = 0..=1,
        require_equals = true,
        default_missing_value = "127.0.0.1:8765"
    )]
    pub foxglove: Option<String>,
}

/// `--clock`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    /// Absolute CLOCK_MONOTONIC deadlines.
    Realtime,
    /// Tick k+1 once every participant acknowledged tick k.
    Lockstep,
}

impl ClockArg {
    /// The stack's clock mode.
    pub fn clock(self) -> Clock {
        match self {
            ClockArg::Realtime => Clock::Realtime,
            ClockArg::Lockstep => Clock::Lockstep,
        }
    }
}

/// `--wait`: a strategy with its default parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WaitArg {
    /// Sleep on the event listener.
    Block,
    /// Busy-poll, then sleep on the listener.
    Spin,
    /// Poll with `sched_yield` between polls, then the listener.
    SpinYield,
    /// Sleep until just before the next message is due, then poll.
    Deadline,
    /// Sleep until just after the next message is due, then take it.
    After,
}

impl WaitArg {
    /// The strategy with its default parameters (as a stack file naming only it).
    pub fn strategy(self) -> xcav_stack::WaitStrategy {
        use shm_types::{WAIT_AFTER, WAIT_BLOCK, WAIT_DEADLINE, WAIT_SPIN, WAIT_SPIN_YIELD};
        let code = match self {
            WaitArg::Block => WAIT_BLOCK,
            WaitArg::Spin => WAIT_SPIN,
            WaitArg::SpinYield => WAIT_SPIN_YIELD,
            WaitArg::Deadline => WAIT_DEADLINE,
            WaitArg::After => WAIT_AFTER,
        };
        xcav_stack::WaitStrategy::with_defaults(code).expect("every WAIT_* code has a strategy")
    }
}
