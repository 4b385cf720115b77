//! The stack's own path: `xcav_runtime::Runtime` ports carrying real stack messages
//! (`PlantState`, `Weights`). `Publisher::publish` stamps the header and copies the message
//! into the loaned sample, `Subscriber::try_recv` copies it out and tracks sequence gaps: that
//! is what every xcav process pays, and what this measures against raw iceoryx2.
//!
//! Stamps travel in the header: A sets `tick` = ping number and `t_origin_ns` = send stamp;
//! B keeps both in its echo and sets `t_recv_ns` on receipt.

use shm_types::Message;
use xcav_runtime::{clock, Domain, Publisher, Runtime, ServiceQos, Shutdown, Subscriber, Waiter};

use crate::frame::{Payload, Stamps, SEQ_STOP};
use crate::measure::{ping_pong, spin_until, Echo, Recorded};
use crate::peer::Peer;
use crate::{signal_ready, BenchError, Ctx, PeerArgs, Transport};

/// Subscriber buffer of both directions (one message in flight).
const BUFFER: usize = 2;

/// Busy-polls `sub` until a message arrives or `until_ns` passes (`None`).
fn spin<T: Message>(
    sub: &mut Subscriber<T>,
    until_ns: u64,
    shutdown: &Shutdown,
) -> Result<Option<T>, BenchError> {
    spin_until(|| Ok(sub.try_recv()?), until_ns, shutdown)
}

fn stamps<T: Message>(m: &T) -> Stamps {
    let h = m.header();
    Stamps {
        seq: h.tick,
        t_send_ns: h.t_origin_ns,
        t_recv_b_ns: h.t_recv_ns,
    }
}

/// Side A of a stack-port cell.
pub fn drive<T: Message>(
    ctx: &Ctx,
    t: Transport,
    p: Payload,
    n: usize,
) -> Result<Recorded, BenchError> {
    let stem = ctx.stem(t, p);
    let mut tx = ctx
        .rt
        .publisher::<T>(&format!("{stem}/ping"), ServiceQos::SINGLE)?;
    let mut rx = ctx
        .rt
        .subscriber::<T>(&format!("{stem}/pong"), ServiceQos::SINGLE, BUFFER)?;
    let peer = ctx.spawn_shm_peer(t, p, &stem, n)?;
    exchange(ctx, t, &stem, n, &mut tx, &mut rx, peer)
}

/// Side A's pings and echoes over the stack's ports `tx` / `rx` with `peer` running, then the
/// stop: polling for the echo with `stack-poll`, sleeping on the listener otherwise. Every
/// stack-port transport shares it (`zenoh` too, once its bridges are connected).
pub(crate) fn exchange<T: Message>(
    ctx: &Ctx,
    t: Transport,
    what: &str,
    n: usize,
    tx: &mut Publisher<T>,
    rx: &mut Subscriber<T>,
    peer: Peer,
) -> Result<Recorded, BenchError> {
    let timeout = ctx.timeout();
    // Built once, like a service's message; `publish` takes it by value (a copy).
    let mut msg = T::default();
    let rec = ping_pong(
        t.name(),
        n,
        ctx.args.warmup,
        ctx.pace(t),
        ctx.shutdown,
        |seq| {
            let h = msg.header_mut();
            h.tick = seq;
            h.t_origin_ns = clock::now_ns();
            tx.publish(msg)?;
            let echo = if t == Transport::StackPoll {
                let until = clock::now_ns().saturating_add(timeout.as_nanos() as u64);
                spin(rx, until, ctx.shutdown)?
            } else {
                rx.recv_timeout(timeout)?
            };
            let t_back_ns = clock::now_ns();
            let echo = echo.ok_or_else(|| {
                if ctx.shutdown.requested() {
                    BenchError::Interrupted
                } else {
                    BenchError::Timeout {
                        what: format!("{what}: echo of ping {seq}"),
                        after: timeout,
                    }
                }
            })?;
            Ok(Echo {
                stamps: stamps(&echo),
                t_back_ns,
            })
        },
    )
    .map_err(|e| peer.explain(e))?;
    msg.header_mut().tick = SEQ_STOP;
    tx.publish(msg)?;
    peer.finish()?;
    Ok(rec)
}

/// Side B of a stack-port cell: echoes every message until the stop tick.
pub fn echo<T: Message>(args: &PeerArgs) -> Result<(), BenchError> {
    let shutdown = Shutdown::install().map_err(BenchError::io("signal handlers"))?;
    let domain = Domain::new(&args.domain).map_err(|e| BenchError::Args(e.to_string()))?;
    let rt = Runtime::with_shutdown(&domain, "bench-b-stack", shutdown.clone())?;
    let mut rx = rt.subscriber::<T>(&format!("{}/ping", args.stem), ServiceQos::SINGLE, BUFFER)?;
    let mut tx = rt.publisher::<T>(&format!("{}/pong", args.stem), ServiceQos::SINGLE)?;
    let mut waiter = match args.transport {
        Transport::StackPoll => None,
        Transport::StackDeadline => Some(Waiter::new(
            xcav_runtime::WaitStrategy::Deadline {
                wake_early_us: args.wake_early_us,
                max_spin_us: args.max_spin_us,
                yield_to_peers: false,
            },
            args.period_us * 1000,
            false,
        )),
        other => {
            return Err(BenchError::Args(format!(
                "{} is not a stack-port transport",
                other.name()
            )))
        }
    };
    if waiter.is_some() {
        // As the stack's executor does for the deadline strategy.
        xcav_runtime::remove_timer_slack();
    }
    signal_ready()?;
    let timeout = args.timeout();
    loop {
        let got = match waiter.as_mut() {
            None => {
                let until = clock::now_ns().saturating_add(timeout.as_nanos() as u64);
                spin(&mut rx, until, &shutdown)?
            }
            Some(w) => w.next(&mut rx, timeout)?,
        };
        let t_recv_b_ns = clock::now_ns();
        let Some(mut m) = got else {
            if shutdown.requested() {
                return Err(BenchError::Interrupted);
            }
            return Err(BenchError::Timeout {
                what: format!("{}: next ping", args.stem),
                after: timeout,
            });
        };
        if m.header().tick == SEQ_STOP {
            return Ok(());
        }
        m.header_mut().t_recv_ns = t_recv_b_ns;
        tx.publish(m)?;
        if let Some(w) = &waiter {
            // After the echo, off the measured path.
            w.after_message(&mut rx)?;
        }
    }
}
