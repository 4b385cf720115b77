//! `xcav bench ipc`: the latency of the ways two xcav processes can exchange a message, measured
//! in one run, on one machine, with the same payload sizes.
//!
//! Side A (the command) spawns side B (the hidden `xcav bench ipc-peer`) once per transport ×
//! payload cell. A stamps `t_send` into a ping and sends it; B stamps `t_recv_b` on receipt and
//! echoes a message of the same size; A records the one-way latency `t_recv_b − t_send` and the
//! round trip `now − t_send` (one CLOCK_MONOTONIC for both processes) in the project's
//! [`LatencyHistogram`](xcav_runtime::LatencyHistogram). See `bench/README.md` for the method.
//!
//! | transport | how |
//! | --- | --- |
//! | `iox-poll` | raw iceoryx2 publish-subscribe, both sides busy-poll (bounded) |
//! | `iox-event` | raw iceoryx2, both sides sleep on an event listener, senders notify |
//! | `iox-deadline` | A pings periodically; B sleeps to shortly before the next ping is due, polls, then falls back to the listener |
//! | `stack-poll` | the stack's ports: `Publisher::publish` / `Subscriber::try_recv` polling |
//! | `stack-deadline` | the stack's ports with `Waiter` and `WaitStrategy::Deadline`, pinged periodically |
//! | `uds`, `tcp`, `pipe` | Unix stream socket, loopback TCP (`TCP_NODELAY`), a pipe pair; blocking |
//! | `zenoh` | the stack's ports, bridged: `xcav-bridge` → Zenoh (loopback TCP) → `xcav-bridge`, each way |

#![warn(missing_docs)]

mod bridged;
mod error;
mod frame;
mod iox;
mod machine;
mod markdown;
mod measure;
mod peer;
mod report;
mod stack;
mod stream;
mod timer;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use xcav_runtime::{Domain, Shutdown, WaitStrategy};

pub use error::BenchError;
pub use frame::Payload;
pub use markdown::{markdown_table, ReportError};
pub use report::{Report, Row};
pub use timer::{run_timer, Stall, TimerArgs, TimerReport};

/// `xcav bench …`.
#[derive(Debug, clap::Subcommand)]
pub enum BenchCmd {
    /// Two-process IPC latency: iceoryx2 (polling, events, deadline), the stack's ports, Unix
    /// sockets, TCP and pipes, for PlantState, Weights, 64 KiB and 1 MiB payloads.
    Ipc(IpcArgs),
    /// The echo side of `xcav bench ipc` (spawned by it).
    #[command(hide = true)]
    IpcPeer(PeerArgs),
    /// How late a lone SCHED_FIFO thread wakes from an absolute-deadline sleep on this machine,
    /// without the stack (like `cyclictest`): the floor under the stack's timing.
    Timer(TimerArgs),
}

impl BenchCmd {
    /// Runs the subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            BenchCmd::Ipc(a) => run_ipc(a),
            BenchCmd::IpcPeer(a) => run_peer(a),
            BenchCmd::Timer(a) => {
                let report = run_timer(&a)?;
                if a.json {
                    println!("{}", report::to_json(&report)?);
                } else {
                    println!("{report}");
                }
                Ok(())
            }
        }
    }
}

/// The transports of the matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum Transport {
    /// Raw iceoryx2, both sides busy-poll.
    IoxPoll,
    /// Raw iceoryx2 with event wake-ups.
    IoxEvent,
    /// Raw iceoryx2, periodic pings, the receiver sleeps to a deadline and polls.
    IoxDeadline,
    /// The stack's `Publisher`/`Subscriber`, both sides poll.
    StackPoll,
    /// The stack's ports with `Waiter` (`deadline`), periodic pings.
    StackDeadline,
    /// Unix domain stream socket.
    Uds,
    /// TCP over loopback with `TCP_NODELAY`.
    Tcp,
    /// A pipe pair.
    Pipe,
    /// The stack's ports through two `xcav-bridge` processes and Zenoh (loopback TCP).
    Zenoh,
}

impl Transport {
    /// Every transport, in table order.
    pub const ALL: [Transport; 9] = [
        Transport::IoxPoll,
        Transport::IoxEvent,
        Transport::IoxDeadline,
        Transport::StackPoll,
        Transport::StackDeadline,
        Transport::Uds,
        Transport::Tcp,
        Transport::Pipe,
        Transport::Zenoh,
    ];

    /// The command-line and table name.
    pub fn name(self) -> &'static str {
        match self {
            Transport::IoxPoll => "iox-poll",
            Transport::IoxEvent => "iox-event",
            Transport::IoxDeadline => "iox-deadline",
            Transport::StackPoll => "stack-poll",
            Transport::StackDeadline => "stack-deadline",
            Transport::Uds => "uds",
            Transport::Tcp => "tcp",
            Transport::Pipe => "pipe",
            Transport::Zenoh => "zenoh",
        }
    }

    /// One line on how it is measured.
    pub fn description(self) -> &'static str {
        match self {
            Transport::IoxPoll => "raw iceoryx2 publish-subscribe, both sides busy-poll",
            Transport::IoxEvent => "raw iceoryx2, both sides sleep on an event listener",
            Transport::IoxDeadline => {
                "raw iceoryx2, periodic pings; B sleeps to a deadline, polls, falls back to the listener; A sleeps on the listener"
            }
            Transport::StackPoll => {
                "xcav_runtime Publisher::publish / Subscriber::try_recv, both sides busy-poll"
            }
            Transport::StackDeadline => {
                "xcav_runtime ports, periodic pings; B waits with Waiter (deadline), A with recv_timeout"
            }
            Transport::Uds => "Unix domain stream socket, blocking",
            Transport::Tcp => "TCP over loopback, TCP_NODELAY, blocking",
            Transport::Pipe => "pipe pair, blocking",
            Transport::Zenoh => {
                "the stack's ports through xcav-bridge, Zenoh over loopback TCP and xcav-bridge \
                 (a bridged hop each way; event-driven)"
            }
        }
    }

    /// The payloads it is measured with (the stack's ports carry only stack messages).
    pub fn payloads(self) -> &'static [Payload] {
        match self {
            Transport::StackPoll | Transport::StackDeadline | Transport::Zenoh => {
                &[Payload::PlantState, Payload::Weights]
            }
            _ => &Payload::ALL,
        }
    }

    /// True for the transports pinged periodically rather than as fast as possible.
    pub fn periodic(self) -> bool {
        matches!(self, Transport::IoxDeadline | Transport::StackDeadline)
    }
}

/// Arguments of `xcav bench ipc`.
#[derive(Debug, Clone, clap::Args)]
pub struct IpcArgs {
    /// Samples per transport × payload cell (recorded after the warm-up).
    #[arg(long, default_value_t = 5000)]
    pub samples: usize,
    /// At most this many samples in the periodic modes (one period each).
    #[arg(long, default_value_t = 1000)]
    pub periodic_samples: usize,
    /// Pings discarded at the start of each cell.
    #[arg(long, default_value_t = 100)]
    pub warmup: usize,
    /// Ping period of the periodic modes (µs).
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// Deadline mode: wake this long before the next ping is due (µs).
    #[arg(long, default_value_t = 200)]
    pub wake_early_us: u64,
    /// Deadline mode: poll at most this long after waking, then sleep on the listener (µs).
    #[arg(long, default_value_t = 1000)]
    pub max_spin_us: u64,
    /// Longest wait for one echo (also bounds every spin) (ms).
    #[arg(long, default_value_t = 2000)]
    pub timeout_ms: u64,
    /// Transports to measure (comma-separated; default: all).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub transports: Vec<Transport>,
    /// Print every number and the machine facts as JSON instead of the table.
    #[arg(long, conflicts_with = "markdown")]
    pub json: bool,
    /// Print the one-way table as Markdown, rendered from the JSON (what docs/ checks its
    /// tables against: `xcav_bench::markdown_table`).
    #[arg(long)]
    pub markdown: bool,
    /// Also plot one-way latency against payload size (log-log) to this PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

impl Default for IpcArgs {
    fn default() -> Self {
        Self {
            samples: 5000,
            periodic_samples: 1000,
            warmup: 100,
            period_us: 1000,
            wake_early_us: 200,
            max_spin_us: 1000,
            timeout_ms: 2000,
            transports: Vec::new(),
            json: false,
            markdown: false,
            png: None,
        }
    }
}

/// Largest accepted `--samples` (bounds the run time, not the memory: histograms are fixed).
pub const MAX_SAMPLES: usize = 10_000_000;

impl IpcArgs {
    /// Checks every bound; the error names the argument.
    pub fn validate(&self) -> Result<(), BenchError> {
        let bad = |m: String| Err(BenchError::Args(m));
        if !(1..=MAX_SAMPLES).contains(&self.samples) {
            return bad(format!(
                "--samples must be in 1..={MAX_SAMPLES}, got {}",
                self.samples
            ));
        }
        if !(1..=MAX_SAMPLES).contains(&self.periodic_samples) {
            return bad(format!(
                "--periodic-samples must be in 1..={MAX_SAMPLES}, got {}",
                self.periodic_samples
            ));
        }
        if self.warmup > 1_000_000 {
            return bad(format!("--warmup must be ≤ 1000000, got {}", self.warmup));
        }
        if !(10..=1_000_000).contains(&self.period_us) {
            return bad(format!(
                "--period-us must be in 10..=1000000, got {}",
                self.period_us
            ));
        }
        if self.wake_early_us >= self.period_us {
            return bad(format!(
                "--wake-early-us ({}) must be below --period-us ({})",
                self.wake_early_us, self.period_us
            ));
        }
        self.strategy()
            .validate()
            .map_err(|m| BenchError::Args(format!("deadline strategy: {m}")))?;
        if !(1..=60_000).contains(&self.timeout_ms) {
            return bad(format!(
                "--timeout-ms must be in 1..=60000, got {}",
                self.timeout_ms
            ));
        }
        if let Some(p) = &self.png {
            if p.as_os_str().is_empty() || p.is_dir() {
                return bad(format!("output `{}` is not a file path", p.display()));
            }
        }
        Ok(())
    }

    /// The transports to run, in table order, each once. Without a list, `zenoh` only when
    /// `xcav-bridge` was built (asked for by name, a missing bridge is an error).
    pub fn selected(&self) -> Vec<Transport> {
        let bridge = bridged::bridge_exe().is_some();
        Transport::ALL
            .into_iter()
            .filter(|t| match self.transports.is_empty() {
                true => *t != Transport::Zenoh || bridge,
                false => self.transports.contains(t),
            })
            .collect()
    }

    /// Samples recorded for a cell of `t`.
    pub fn samples_for(&self, t: Transport) -> usize {
        if t.periodic() {
            self.samples.min(self.periodic_samples)
        } else {
            self.samples
        }
    }

    /// The deadline strategy of the periodic modes.
    pub fn strategy(&self) -> WaitStrategy {
        WaitStrategy::Deadline {
            wake_early_us: self.wake_early_us,
            max_spin_us: self.max_spin_us,
            yield_to_peers: false,
        }
    }
}

/// Arguments of the hidden `xcav bench ipc-peer` (the echo side, spawned by `xcav bench ipc`).
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct PeerArgs {
    /// Transport of this cell.
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// Payload of this cell.
    #[arg(long, value_enum)]
    pub payload: Payload,
    /// iceoryx2 domain of side A.
    #[arg(long, default_value = "")]
    pub domain: String,
    /// Service-name stem of this cell (`<stem>/ping`, `<stem>/pong`).
    #[arg(long, default_value = "")]
    pub stem: String,
    /// Unix socket to connect to.
    #[arg(long)]
    pub uds: Option<PathBuf>,
    /// Loopback TCP port to connect to.
    #[arg(long)]
    pub tcp_port: Option<u16>,
    /// Inherited pipe end to read pings from.
    #[arg(long)]
    pub pipe_read_fd: Option<i32>,
    /// Inherited pipe end to write echoes to.
    #[arg(long)]
    pub pipe_write_fd: Option<i32>,
    /// Ping period of the periodic modes (µs).
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// Deadline mode: wake this long before the next ping is due (µs).
    #[arg(long, default_value_t = 200)]
    pub wake_early_us: u64,
    /// Deadline mode: poll at most this long after waking (µs).
    #[arg(long, default_value_t = 1000)]
    pub max_spin_us: u64,
    /// Longest wait for one ping (also bounds every spin) (ms).
    #[arg(long, default_value_t = 2000)]
    pub timeout_ms: u64,
}

impl PeerArgs {
    /// A peer for `transport` × `payload` with the timing settings of `ipc`.
    pub fn for_cell(ipc: &IpcArgs, transport: Transport, payload: Payload) -> Self {
        Self {
            transport,
            payload,
            domain: String::new(),
            stem: String::new(),
            uds: None,
            tcp_port: None,
            pipe_read_fd: None,
            pipe_write_fd: None,
            period_us: ipc.period_us,
            wake_early_us: ipc.wake_early_us,
            max_spin_us: ipc.max_spin_us,
            timeout_ms: ipc.timeout_ms,
        }
    }

    /// The command-line arguments after `bench ipc-peer` that parse back into `self`.
    pub fn to_args(&self) -> Vec<String> {
        use clap::ValueEnum;
        let value = |v: Option<clap::builder::PossibleValue>| {
            v.map(|p| p.get_name().to_string()).unwrap_or_default()
        };
        let mut a = vec![
            "--transport".to_string(),
            value(self.transport.to_possible_value()),
            "--payload".to_string(),
            value(self.payload.to_possible_value()),
            format!("--domain={}", self.domain),
            format!("--stem={}", self.stem),
            format!("--period-us={}", self.period_us),
            format!("--wake-early-us={}", self.wake_early_us),
            format!("--max-spin-us={}", self.max_spin_us),
            format!("--timeout-ms={}", self.timeout_ms),
        ];
        if let Some(p) = &self.uds {
            a.push("--uds".to_string());
            a.push(p.display().to_string());
        }
        if let Some(p) = self.tcp_port {
            a.push(format!("--tcp-port={p}"));
        }
        if let Some(fd) = self.pipe_read_fd {
            a.push(format!("--pipe-read-fd={fd}"));
        }
        if let Some(fd) = self.pipe_write_fd {
            a.push(format!("--pipe-write-fd={fd}"));
        }
        a
    }

    fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }
}

/// What side A of every cell shares.
pub(crate) struct Ctx<'a> {
    pub args: &'a IpcArgs,
    pub domain: &'a Domain,
    pub shutdown: &'a Shutdown,
    pub node: &'a iceoryx2::node::Node<iceoryx2::service::ipc::Service>,
    pub rt: &'a xcav_runtime::Runtime,
    pub tmp: &'a std::path::Path,
}

impl Ctx<'_> {
    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.args.timeout_ms)
    }

    /// How A paces the pings of `t`.
    pub fn pace(&self, t: Transport) -> measure::Pace {
        if t.periodic() {
            measure::Pace::Periodic {
                period_ns: self.args.period_us * 1000,
            }
        } else {
            measure::Pace::AsFastAsPossible
        }
    }

    /// The watchdog's bound on a whole cell of `n` samples: far above what a healthy cell
    /// takes (periodic: one period per ping; otherwise well under 5 ms per ping).
    pub fn budget(&self, t: Transport, n: usize) -> Duration {
        let pings = (self.args.warmup + n) as u64;
        let per_ping_us = if t.periodic() {
            self.args.period_us
        } else {
            5_000
        };
        Duration::from_secs(30) + Duration::from_micros(pings * per_ping_us)
    }

    /// The service-name stem of a cell.
    pub fn stem(&self, t: Transport, p: Payload) -> String {
        format!("bench/{}/{}", t.name(), p.name())
    }

    /// Side B of a shared-memory cell on the services under `stem`, started and ready.
    pub fn spawn_shm_peer(
        &self,
        t: Transport,
        p: Payload,
        stem: &str,
        n: usize,
    ) -> Result<peer::Peer, BenchError> {
        let mut args = PeerArgs::for_cell(self.args, t, p);
        args.domain = self.domain.name().to_string();
        args.stem = stem.to_string();
        let mut peer = peer::Peer::spawn(&args, &[], self.budget(t, n), self.shutdown)?;
        peer.wait_ready()?;
        Ok(peer)
    }
}

/// `xcav bench ipc`: measures the whole matrix and prints the table (plus `--json`, `--png`).
pub fn run_ipc(args: IpcArgs) -> anyhow::Result<()> {
    args.validate()?;
    let started = Instant::now();
    let shutdown = Shutdown::install().context("cannot install the signal handlers")?;
    let pid = std::process::id();
    let dead = iox::clean_dead_runs();
    if !dead.is_empty() {
        eprintln!(
            "bench: removed what killed earlier runs left: {}",
            dead.join(", ")
        );
    }
    let domain = Domain::new(&format!("bench{pid}")).context("benchmark domain")?;
    let tmp = peer::TempDir::create(&format!("xcav-bench-{pid}"))?;
    let node = iox::node(&domain, "bench-a")?;
    let rt = xcav_runtime::Runtime::with_shutdown(&domain, "bench-a-stack", shutdown.clone())
        .context("the stack runtime of side A")?;
    let ctx = Ctx {
        args: &args,
        domain: &domain,
        shutdown: &shutdown,
        node: &node,
        rt: &rt,
        tmp: tmp.path(),
    };
    if args.transports.is_empty() && bridged::bridge_exe().is_none() {
        eprintln!(
            "bench: zenoh not measured: xcav-bridge is not beside xcav (cargo build --release -p \
             xcav-bridge)"
        );
    }
    let mut rows = Vec::new();
    let result = (|| -> anyhow::Result<()> {
        for t in args.selected() {
            for &p in t.payloads() {
                let cell_start = Instant::now();
                let n = args.samples_for(t);
                let rec = run_cell(&ctx, t, p, n)
                    .with_context(|| format!("{} with {}", t.name(), p.label()))?;
                let row = Row::new(t, p, n, &rec);
                eprintln!(
                    "bench: {:<15} {:<20} one way p50 {:>9.2} µs  ({:.1} s)",
                    t.name(),
                    p.label(),
                    row.summary.one_way.p50_ns as f64 / 1e3,
                    cell_start.elapsed().as_secs_f64()
                );
                rows.push(row);
            }
        }
        Ok(())
    })();
    // Our ports and node go first, then whatever a killed peer left behind.
    drop(rt);
    drop(node);
    let leftovers = iox::clean_up(&domain);
    drop(tmp);
    result?;
    // iceoryx2 keeps a domain's global management segment by design; anything else left
    // over means a peer died without cleaning up.
    let unexpected = leftovers
        .paths
        .iter()
        .filter(|p| !p.to_string_lossy().ends_with(".global_mgmt"))
        .count();
    if leftovers.stale_nodes > 0 || leftovers.failed_nodes > 0 || unexpected > 0 {
        eprintln!(
            "bench: removed the resources of {} dead node(s) ({} could not be removed by iceoryx2) and {} leftover file(s) of domain {}: {:?}",
            leftovers.stale_nodes,
            leftovers.failed_nodes,
            leftovers.paths.len(),
            domain.name(),
            leftovers.paths
        );
    }
    let report = Report::new(&args, rows, started.elapsed());
    if args.json {
        println!("{}", report.to_json()?);
    } else if args.markdown {
        let json = serde_json::to_value(&report).context("encoding the report as JSON")?;
        print!("{}", markdown_table(&json)?);
    } else {
        print!("{}", report.table());
    }
    if let Some(path) = &args.png {
        report.write_png(path)?;
    }
    Ok(())
}

fn run_cell(
    ctx: &Ctx,
    t: Transport,
    p: Payload,
    n: usize,
) -> Result<measure::Recorded, BenchError> {
    match t {
        Transport::IoxPoll | Transport::IoxEvent | Transport::IoxDeadline => {
            frame::with_fill!(p, N => iox::drive::<N>(ctx, t, p, n))
        }
        Transport::StackPoll | Transport::StackDeadline => match p {
            Payload::PlantState => stack::drive::<shm_types::PlantState>(ctx, t, p, n),
            Payload::Weights => stack::drive::<shm_types::Weights>(ctx, t, p, n),
            _ => Err(BenchError::Args(format!(
                "{} carries only PlantState and Weights",
                t.name()
            ))),
        },
        Transport::Uds | Transport::Tcp | Transport::Pipe => stream::drive(ctx, t, p, n),
        Transport::Zenoh => match p {
            Payload::PlantState => bridged::drive::<shm_types::PlantState>(ctx, p, n),
            Payload::Weights => bridged::drive::<shm_types::Weights>(ctx, p, n),
            _ => Err(BenchError::Args(
                "zenoh carries only PlantState and Weights".into(),
            )),
        },
    }
}

/// `xcav bench ipc-peer`: the echo side of one cell; exits when side A says stop (iceoryx2) or
/// closes the stream.
pub fn run_peer(args: PeerArgs) -> anyhow::Result<()> {
    let what = format!(
        "bench peer {} with {}",
        args.transport.name(),
        args.payload.label()
    );
    let r = match args.transport {
        Transport::IoxPoll | Transport::IoxEvent | Transport::IoxDeadline => {
            frame::with_fill!(args.payload, N => iox::echo::<N>(&args))
        }
        Transport::StackPoll | Transport::StackDeadline => match args.payload {
            Payload::PlantState => stack::echo::<shm_types::PlantState>(&args),
            Payload::Weights => stack::echo::<shm_types::Weights>(&args),
            p => Err(BenchError::Args(format!(
                "{} carries only PlantState and Weights, not {}",
                args.transport.name(),
                p.label()
            ))),
        },
        Transport::Uds | Transport::Tcp | Transport::Pipe => stream::echo(&args),
        Transport::Zenoh => match args.payload {
            Payload::PlantState => bridged::echo::<shm_types::PlantState>(&args),
            Payload::Weights => bridged::echo::<shm_types::Weights>(&args),
            p => Err(BenchError::Args(format!(
                "zenoh carries only PlantState and Weights, not {}",
                p.label()
            ))),
        },
    };
    r.with_context(|| what)
}

/// Tells side A that B's endpoints exist (A reads this line from B's stdout).
pub(crate) fn signal_ready() -> Result<(), BenchError> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", peer::READY_LINE)
        .and_then(|_| out.flush())
        .map_err(BenchError::io("telling side A that the peer is ready"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: BenchCmd,
    }

    fn parse(args: &[&str]) -> Result<BenchCmd, clap::Error> {
        Cli::try_parse_from(std::iter::once("bench").chain(args.iter().copied())).map(|c| c.cmd)
    }

    #[test]
    fn defaults_are_valid_and_select_every_transport() {
        let BenchCmd::Ipc(a) = parse(&["ipc"]).expect("parses") else {
            panic!("ipc expected")
        };
        a.validate().expect("defaults valid");
        let mut all = Transport::ALL.to_vec();
        if bridged::bridge_exe().is_none() {
            all.retain(|t| *t != Transport::Zenoh);
        }
        assert_eq!(a.selected(), all);
        assert_eq!(a.samples_for(Transport::IoxPoll), 5000);
        assert_eq!(a.samples_for(Transport::IoxDeadline), 1000);
        let few = IpcArgs {
            samples: 200,
            ..IpcArgs::default()
        };
        assert_eq!(
            few.samples_for(Transport::StackDeadline),
            200,
            "the cap only lowers"
        );
    }

    #[test]
    fn bad_arguments_are_named() {
        let cases: [(IpcArgs, &str); 6] = [
            (
                IpcArgs {
                    samples: 0,
                    ..IpcArgs::default()
                },
                "--samples",
            ),
            (
                IpcArgs {
                    period_us: 5,
                    ..IpcArgs::default()
                },
                "--period-us",
            ),
            (
                IpcArgs {
                    wake_early_us: 1000,
                    ..IpcArgs::default()
                },
                "--wake-early-us",
            ),
            (
                IpcArgs {
                    max_spin_us: 0,
                    ..IpcArgs::default()
                },
                "max_spin_us",
            ),
            (
                IpcArgs {
                    timeout_ms: 0,
                    ..IpcArgs::default()
                },
                "--timeout-ms",
            ),
            (
                IpcArgs {
                    png: Some(std::env::temp_dir()),
                    ..IpcArgs::default()
                },
                "not a file path",
            ),
        ];
        for (a, needle) in cases {
            let e = a.validate().expect_err(needle).to_string();
            assert!(e.contains(needle), "{e}");
        }
        assert!(parse(&["ipc", "--transports", "iox-poll,carrier-pigeon"]).is_err());
    }

    #[test]
    fn a_transport_list_keeps_table_order() {
        let BenchCmd::Ipc(a) =
            parse(&["ipc", "--transports", "pipe,iox-poll,pipe"]).expect("parses")
        else {
            panic!("ipc expected")
        };
        assert_eq!(a.selected(), vec![Transport::IoxPoll, Transport::Pipe]);
    }

    #[test]
    fn peer_arguments_round_trip_through_the_command_line() {
        let ipc = IpcArgs::default();
        for t in Transport::ALL {
            for &p in t.payloads() {
                let mut want = PeerArgs::for_cell(&ipc, t, p);
                want.domain = "bench42".into();
                want.stem = format!("bench/{}/{}", t.name(), p.name());
                match t {
                    Transport::Uds => want.uds = Some("/tmp/x y/s.sock".into()),
                    Transport::Tcp => want.tcp_port = Some(40_000),
                    Transport::Pipe => (want.pipe_read_fd, want.pipe_write_fd) = (Some(5), Some(8)),
                    _ => {}
                }
                let args = want.to_args();
                let mut argv = vec!["ipc-peer"];
                argv.extend(args.iter().map(String::as_str));
                let BenchCmd::IpcPeer(got) = parse(&argv).expect("peer args parse") else {
                    panic!("ipc-peer expected")
                };
                assert_eq!(got, want);
            }
        }
    }

    #[test]
    fn the_stack_transports_carry_only_stack_messages() {
        for t in Transport::ALL {
            let p = t.payloads();
            assert!(p.contains(&Payload::PlantState) && p.contains(&Payload::Weights));
            let stack_messages = t.name().starts_with("stack") || t == Transport::Zenoh;
            assert_eq!(p.len() == 2, stack_messages, "{t:?}");
        }
    }
}
