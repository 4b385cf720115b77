//! The bridged hop: the stack's ports in one iceoryx2 domain, `xcav-bridge` out to Zenoh over
//! loopback TCP, `xcav-bridge` into another domain — what a message pays to reach a process on
//! another host (here: on this one, so one clock stamps both ends).
//!
//! Four domains and four bridge processes: A publishes the ping in domain X, whose bridge
//! exports it (namespace `bench-ping-<pid>`) to the bridge of domain Y, where B receives it; B
//! echoes in domain Z, whose bridge exports it (`bench-pong-<pid>`) to the bridge of domain W,
//! where A receives it. Every message is a contract topic (the plant's state, the boom's
//! weights), as the bridge carries only those. `xcav-bridge` is not part of the `xcav` binary
//! (its own crate, so the default build has no Zenoh): it must be beside it.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use shm_types::qos::ServiceSpec;
use shm_types::Message;
use xcav_runtime::{clock, Domain, Runtime, Shutdown};

use crate::frame::{Payload, SEQ_STOP};
use crate::measure::Recorded;
use crate::{signal_ready, BenchError, Ctx, PeerArgs, Transport};

/// Subscriber buffer of both directions (one message in flight).
const BUFFER: usize = 2;
/// The tick of the pings that wait for the four bridges to be connected.
const SEQ_HANDSHAKE: u64 = u64::MAX - 1;
/// How long the bridges may take to connect.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(20);

/// `xcav-bridge` beside the running executable, if it was built.
pub fn bridge_exe() -> Option<PathBuf> {
    let p = std::env::current_exe().ok()?.with_file_name("xcav-bridge");
    p.is_file().then_some(p)
}

/// The contract topic a payload travels on (its name and the settings the bridges create it
/// with), and whether a bridge imports it as actuating.
fn topic(p: Payload) -> Result<(ServiceSpec, &'static str), BenchError> {
    let (name, import) = match p {
        Payload::PlantState => (shm_types::PLANT_STATE.to_string(), "import"),
        Payload::Weights => (shm_types::weights_service(0), "import_actuating"),
        other => {
            return Err(BenchError::Args(format!(
                "zenoh carries only PlantState and Weights, not {}",
                other.label()
            )))
        }
    };
    let spec = shm_types::qos::service(&name)
        .ok_or_else(|| BenchError::Args(format!("`{name}` is no contract topic")))?;
    Ok((spec, import))
}

/// The four domains of a cell, from side A's: X (A sends), Y (B receives), Z (B sends), W (A
/// receives).
fn domains(base: &str) -> Result<[Domain; 4], BenchError> {
    let d = |suffix: &str| {
        Domain::new(&format!("{base}{suffix}")).map_err(|e| BenchError::Args(e.to_string()))
    };
    Ok([d("")?, d("y")?, d("z")?, d("w")?])
}

/// A loopback port nothing listens on now.
fn free_port() -> Result<u16, BenchError> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(BenchError::io("finding a free loopback port"))
}

/// The bridge processes of a cell, stopped (SIGTERM, then SIGKILL) and reaped when dropped.
struct Bridges(Vec<Child>);

impl Drop for Bridges {
    fn drop(&mut self) {
        for c in &self.0 {
            // SAFETY: a plain kill(2) on our own, not yet reaped child.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        }
        let until = Instant::now() + Duration::from_secs(5);
        for c in &mut self.0 {
            while c.try_wait().ok().flatten().is_none() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The bench's bridges are scheduled as the shipped plant bridges are
/// (`configs/bridge/plant-*.toml`, SCHED_FIFO 95). Measured (bridged PlantState p50, runs on
/// this 2-core VM, docs/bridge.md): time-shared 131–213 µs (median 179, 10 runs), FIFO 70
/// 100–168 µs (median 143, 13 runs), FIFO 95 105–197 µs (median 151, 10 runs). Without the
/// privilege a bridge logs the refusal and runs time-shared.
const BRIDGE_REALTIME: &str = "realtime = { policy = \"fifo\", priority = 95 }";

fn start_bridges(
    exe: &Path,
    dir: &Path,
    p: Payload,
    d: &[Domain; 4],
) -> Result<Bridges, BenchError> {
    let (spec, import) = topic(p)?;
    let topic = &spec.name;
    let pid = std::process::id();
    let (ping, pong) = (free_port()?, free_port()?);
    // (domain, namespace, route, zenoh endpoint)
    let ends = [
        (
            &d[0],
            "ping",
            format!("export = [{topic:?}]"),
            format!("listen = [\"tcp/127.0.0.1:{ping}\"]"),
        ),
        (
            &d[1],
            "ping",
            format!("{import} = [{topic:?}]"),
            format!("connect = [\"tcp/127.0.0.1:{ping}\"]"),
        ),
        (
            &d[2],
            "pong",
            format!("export = [{topic:?}]"),
            format!("listen = [\"tcp/127.0.0.1:{pong}\"]"),
        ),
        (
            &d[3],
            "pong",
            format!("{import} = [{topic:?}]"),
            format!("connect = [\"tcp/127.0.0.1:{pong}\"]"),
        ),
    ];
    let mut bridges = Bridges(Vec::new());
    for (i, (domain, ns, route, endpoint)) in ends.iter().enumerate() {
        let file = dir.join(format!("bridge-{}-{i}.toml", p.name()));
        let text = format!(
            "namespace = \"bench-{ns}-{pid}\"\nname = \"bench-{i}\"\n{route}\n{BRIDGE_REALTIME}\n\
             [zenoh]\nmode = \"peer\"\n{endpoint}\n"
        );
        std::fs::write(&file, text)
            .map_err(BenchError::io(format!("writing {}", file.display())))?;
        let mut cmd = Command::new(exe);
        cmd.arg(&file)
            .arg(format!("--domain={}", domain.name()))
            .arg("-q")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        xcav_runtime::die_with_parent(&mut cmd);
        let child = cmd
            .spawn()
            .map_err(BenchError::io(format!("starting {}", exe.display())))?;
        bridges.0.push(child);
    }
    Ok(bridges)
}

/// Side A of a zenoh cell.
pub fn drive<T: Message>(ctx: &Ctx, p: Payload, n: usize) -> Result<Recorded, BenchError> {
    let t = Transport::Zenoh;
    let exe = bridge_exe().ok_or_else(|| {
        BenchError::Args(
            "zenoh needs xcav-bridge beside xcav: cargo build --release -p xcav-bridge".into(),
        )
    })?;
    let (spec, _) = topic(p)?;
    let d = domains(ctx.domain.name())?;
    let rx_rt = Runtime::with_shutdown(&d[3], "bench-a-bridged", ctx.shutdown.clone())?;
    let mut tx = ctx.rt.publisher::<T>(&spec.name, spec.qos)?;
    let mut rx = rx_rt.subscriber::<T>(&spec.name, spec.qos, BUFFER)?;
    let bridges = start_bridges(&exe, ctx.tmp, p, &d)?;
    let mut args = PeerArgs::for_cell(ctx.args, t, p);
    args.domain = ctx.domain.name().to_string();
    let mut peer = crate::peer::Peer::spawn(&args, &[], ctx.budget(t, n), ctx.shutdown)?;
    peer.wait_ready()?;
    let mut msg = T::default();
    // Until the four bridges are connected, pings are lost: send until one comes back.
    let until = Instant::now() + CONNECT_TIMEOUT;
    loop {
        msg.header_mut().tick = SEQ_HANDSHAKE;
        tx.publish(msg)?;
        if rx.recv_timeout(Duration::from_millis(50))?.is_some() {
            break;
        }
        peer.check_alive()?;
        if Instant::now() > until {
            return Err(peer.error(format!(
                "the bridges did not connect within {CONNECT_TIMEOUT:?}"
            )));
        }
    }
    // Echoes of the last handshakes still on their way.
    std::thread::sleep(Duration::from_millis(200));
    while rx.try_recv()?.is_some() {}
    let rec = crate::stack::exchange(
        ctx,
        t,
        &format!("zenoh {}", p.label()),
        n,
        &mut tx,
        &mut rx,
        peer,
    )?;
    drop(bridges);
    drop((tx, rx, rx_rt));
    for domain in &d[1..] {
        crate::iox::clean_up(domain);
    }
    Ok(rec)
}

/// Side B of a zenoh cell: echoes every ping arriving in domain Y into domain Z.
pub fn echo<T: Message>(args: &PeerArgs) -> Result<(), BenchError> {
    let shutdown = Shutdown::install().map_err(BenchError::io("signal handlers"))?;
    let (spec, _) = topic(args.payload)?;
    let d = domains(&args.domain)?;
    let rx_rt = Runtime::with_shutdown(&d[1], "bench-b-bridged", shutdown.clone())?;
    let tx_rt = Runtime::with_shutdown(&d[2], "bench-b-bridged", shutdown.clone())?;
    let mut rx = rx_rt.subscriber::<T>(&spec.name, spec.qos, BUFFER)?;
    let mut tx = tx_rt.publisher::<T>(&spec.name, spec.qos)?;
    signal_ready()?;
    // The handshake may take the bridges' connection time; after it, a ping per timeout.
    let timeout = Duration::from_millis(args.timeout_ms).max(CONNECT_TIMEOUT);
    loop {
        let Some(mut m) = rx.recv_timeout(timeout)? else {
            if shutdown.requested() {
                return Err(BenchError::Interrupted);
            }
            return Err(BenchError::Timeout {
                what: format!("zenoh {}: next ping", args.payload.label()),
                after: timeout,
            });
        };
        let t_recv_b_ns = clock::now_ns();
        if m.header().tick == SEQ_STOP {
            return Ok(());
        }
        m.header_mut().t_recv_ns = t_recv_b_ns;
        tx.publish(m)?;
    }
}
