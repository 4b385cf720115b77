//! Byte streams: a Unix domain stream socket, loopback TCP with `TCP_NODELAY` and a pipe pair,
//! all blocking. Each side prepares its buffer once, writes the head into it and writes the
//! whole buffer per message: the kernel copies it in and out, which is what this compares
//! against shared memory.

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::net::{Ipv4Addr, Shutdown as NetShutdown, TcpListener, TcpStream};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::{Duration, Instant};

use xcav_runtime::clock;

use crate::frame::{get_head, put_head, Payload, Stamps};
use crate::measure::{ping_pong, Echo, Recorded};
use crate::peer::{Peer, READY_TIMEOUT};
use crate::{signal_ready, BenchError, Ctx, PeerArgs, Transport};

/// Fills a buffer with one whole frame. `Ok(false)` on a clean end of stream before the first
/// byte (the other side closed between frames); a stream that ends inside a frame is an error.
fn read_frame(r: &mut impl Read, buf: &mut [u8], what: &str) -> Result<bool, BenchError> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) if got == 0 => return Ok(false),
            Ok(0) => {
                return Err(BenchError::Io {
                    what: format!("{what}: stream ended after {got} of {} bytes", buf.len()),
                    source: ErrorKind::UnexpectedEof.into(),
                })
            }
            Ok(k) => got += k,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(BenchError::io(format!("{what}: read"))(e)),
        }
    }
    Ok(true)
}

/// Side A's ping-pong over a reader and a writer.
fn ping_side(
    ctx: &Ctx,
    t: Transport,
    p: Payload,
    n: usize,
    mut r: impl Read,
    mut w: impl Write,
) -> Result<Recorded, BenchError> {
    let what = format!("{} {}", t.name(), p.label());
    // Prepared once; per message only the 24-byte head changes.
    let mut out = vec![0x5Au8; p.bytes()];
    let mut back = vec![0u8; p.bytes()];
    ping_pong(
        t.name(),
        n,
        ctx.args.warmup,
        ctx.pace(t),
        ctx.shutdown,
        |seq| {
            let t_send_ns = clock::now_ns();
            put_head(
                &mut out,
                Stamps {
                    seq,
                    t_send_ns,
                    t_recv_b_ns: 0,
                },
            );
            w.write_all(&out)
                .map_err(BenchError::io(format!("{what}: write ping {seq}")))?;
            if !read_frame(&mut r, &mut back, &what)? {
                return Err(BenchError::Io {
                    what: format!("{what}: the peer closed before the echo of ping {seq}"),
                    source: ErrorKind::UnexpectedEof.into(),
                });
            }
            Ok(Echo {
                stamps: get_head(&back),
                t_back_ns: clock::now_ns(),
            })
        },
    )
}

/// Accepts B's connection, bounded by [`READY_TIMEOUT`] and by B staying alive.
fn accept<S>(
    peer: &Peer,
    mut try_accept: impl FnMut() -> std::io::Result<S>,
    what: &str,
) -> Result<S, BenchError> {
    let start = Instant::now();
    loop {
        match try_accept() {
            Ok(s) => return Ok(s),
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted => {
                peer.check_alive()?;
                if start.elapsed() > READY_TIMEOUT {
                    return Err(peer.error(format!(
                        "did not connect to {what} within {READY_TIMEOUT:?}"
                    )));
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(BenchError::io(format!("accepting on {what}"))(e)),
        }
    }
}

fn pipe() -> Result<(OwnedFd, OwnedFd), BenchError> {
    let mut fds = [0 as RawFd; 2];
    // SAFETY: `fds` is a valid array of two descriptors for pipe2 to fill.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(BenchError::io("creating a pipe")(
            std::io::Error::last_os_error(),
        ));
    }
    // SAFETY: pipe2 succeeded, so both descriptors are fresh and owned by nobody else.
    Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
}

/// Side A of a stream cell.
pub fn drive(ctx: &Ctx, t: Transport, p: Payload, n: usize) -> Result<Recorded, BenchError> {
    let mut args = PeerArgs::for_cell(ctx.args, t, p);
    // Not used by a stream peer; it names the run on the peer's command line.
    args.domain = ctx.domain.name().to_string();
    let budget = ctx.budget(t, n);
    let timeout = Some(ctx.timeout());
    match t {
        Transport::Uds => {
            let path = ctx.tmp.join(format!("{}.sock", p.name()));
            let what = format!("unix socket {}", path.display());
            let listener =
                UnixListener::bind(&path).map_err(BenchError::io(format!("binding {what}")))?;
            listener
                .set_nonblocking(true)
                .map_err(BenchError::io(format!("configuring {what}")))?;
            args.uds = Some(path.clone());
            let mut peer = Peer::spawn(&args, &[], budget, ctx.shutdown)?;
            let (s, _) = accept(&peer, || listener.accept(), &what)?;
            s.set_nonblocking(false)
                .and_then(|_| s.set_read_timeout(timeout))
                .map_err(BenchError::io(format!(
                    "configuring the connection on {what}"
                )))?;
            peer.wait_ready()?;
            let rec = ping_side(ctx, t, p, n, &s, &s).map_err(|e| peer.explain(e))?;
            // End of stream tells B to leave.
            let _ = s.shutdown(NetShutdown::Write);
            peer.finish()?;
            let _ = std::fs::remove_file(&path);
            Ok(rec)
        }
        Transport::Tcp => {
            let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0))
                .map_err(BenchError::io("binding a loopback TCP port"))?;
            let port = listener
                .local_addr()
                .map_err(BenchError::io("reading the bound TCP port"))?
                .port();
            let what = format!("127.0.0.1:{port}");
            listener
                .set_nonblocking(true)
                .map_err(BenchError::io(format!("configuring {what}")))?;
            args.tcp_port = Some(port);
            let mut peer = Peer::spawn(&args, &[], budget, ctx.shutdown)?;
            let (s, _) = accept(&peer, || listener.accept(), &what)?;
            s.set_nonblocking(false)
                .and_then(|_| s.set_nodelay(true))
                .and_then(|_| s.set_read_timeout(timeout))
                .map_err(BenchError::io(format!(
                    "configuring the connection on {what}"
                )))?;
            peer.wait_ready()?;
            let rec = ping_side(ctx, t, p, n, &s, &s).map_err(|e| peer.explain(e))?;
            let _ = s.shutdown(NetShutdown::Write);
            peer.finish()?;
            Ok(rec)
        }
        Transport::Pipe => {
            let (ping_r, ping_w) = pipe()?;
            let (pong_r, pong_w) = pipe()?;
            args.pipe_read_fd = Some(ping_r.as_raw_fd());
            args.pipe_write_fd = Some(pong_w.as_raw_fd());
            let mut peer = Peer::spawn(
                &args,
                &[ping_r.as_raw_fd(), pong_w.as_raw_fd()],
                budget,
                ctx.shutdown,
            )?;
            // B's ends are B's now: closed here, so B's exit reads as EOF on our side.
            drop((ping_r, pong_w));
            let w = File::from(ping_w);
            let r = File::from(pong_r);
            peer.wait_ready()?;
            let rec = ping_side(ctx, t, p, n, &r, &w).map_err(|e| peer.explain(e))?;
            drop(w);
            peer.finish()?;
            Ok(rec)
        }
        other => Err(BenchError::Args(format!(
            "{} is not a stream transport",
            other.name()
        ))),
    }
}

/// Side B's echo loop: until A closes the stream.
fn echo_side(
    p: Payload,
    mut r: impl Read,
    mut w: impl Write,
    what: &str,
) -> Result<(), BenchError> {
    let mut ping = vec![0u8; p.bytes()];
    // Prepared once, like A's; only the head changes.
    let mut out = vec![0xA5u8; p.bytes()];
    while read_frame(&mut r, &mut ping, what)? {
        let t_recv_b_ns = clock::now_ns();
        let s = get_head(&ping);
        put_head(
            &mut out,
            Stamps {
                seq: s.seq,
                t_send_ns: s.t_send_ns,
                t_recv_b_ns,
            },
        );
        w.write_all(&out)
            .map_err(BenchError::io(format!("{what}: write echo {}", s.seq)))?;
    }
    Ok(())
}

/// Takes an inherited pipe end after checking that it is open.
fn inherited(fd: Option<i32>, role: &str) -> Result<File, BenchError> {
    let fd = fd.ok_or_else(|| BenchError::Args(format!("pipe: --pipe-{role}-fd missing")))?;
    // SAFETY: F_GETFD only queries the descriptor's flags.
    if fd <= 2 || unsafe { libc::fcntl(fd, libc::F_GETFD) } == -1 {
        return Err(BenchError::Args(format!(
            "pipe: --pipe-{role}-fd {fd} is not an inherited descriptor"
        )));
    }
    // SAFETY: side A passed this pipe end to us alone across exec and nothing else in this
    // process knows the number, so the `File` becomes its only owner.
    Ok(unsafe { File::from_raw_fd(fd) })
}

/// Side B of a stream cell.
pub fn echo(args: &PeerArgs) -> Result<(), BenchError> {
    let timeout = Some(args.timeout());
    let what = format!("{} {}", args.transport.name(), args.payload.label());
    match args.transport {
        Transport::Uds => {
            let path = args
                .uds
                .as_ref()
                .ok_or_else(|| BenchError::Args("uds: --uds missing".into()))?;
            let s = UnixStream::connect(path)
                .map_err(BenchError::io(format!("connecting to {}", path.display())))?;
            s.set_read_timeout(timeout)
                .map_err(BenchError::io(format!("configuring {}", path.display())))?;
            signal_ready()?;
            echo_side(args.payload, &s, &s, &what)
        }
        Transport::Tcp => {
            let port = args
                .tcp_port
                .ok_or_else(|| BenchError::Args("tcp: --tcp-port missing".into()))?;
            let s = TcpStream::connect((Ipv4Addr::LOCALHOST, port))
                .map_err(BenchError::io(format!("connecting to 127.0.0.1:{port}")))?;
            s.set_nodelay(true)
                .and_then(|_| s.set_read_timeout(timeout))
                .map_err(BenchError::io(format!("configuring 127.0.0.1:{port}")))?;
            signal_ready()?;
            echo_side(args.payload, &s, &s, &what)
        }
        Transport::Pipe => {
            let r = inherited(args.pipe_read_fd, "read")?;
            let w = inherited(args.pipe_write_fd, "write")?;
            signal_ready()?;
            echo_side(args.payload, r, w, &what)
        }
        other => Err(BenchError::Args(format!(
            "{} is not a stream transport",
            other.name()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_read_whole_and_a_clean_end_is_not_an_error() {
        let data: Vec<u8> = (0..10u8).collect();
        let mut r = &data[..];
        let mut buf = [0u8; 5];
        assert!(read_frame(&mut r, &mut buf, "t").expect("first"));
        assert_eq!(buf, [0, 1, 2, 3, 4]);
        assert!(read_frame(&mut r, &mut buf, "t").expect("second"));
        assert!(!read_frame(&mut r, &mut buf, "t").expect("clean end"));
        let mut cut = &data[..7];
        let mut big = [0u8; 5];
        assert!(read_frame(&mut cut, &mut big, "t").expect("whole"));
        let e = read_frame(&mut cut, &mut big, "t").expect_err("cut frame");
        assert!(e.to_string().contains("after 2 of 5 bytes"), "{e}");
    }

    #[test]
    fn the_echo_side_answers_every_frame_in_the_same_size() {
        let p = Payload::PlantState;
        let mut pings = Vec::new();
        for seq in 0..3 {
            let mut f = vec![0u8; p.bytes()];
            put_head(
                &mut f,
                Stamps {
                    seq,
                    t_send_ns: 100 + seq,
                    t_recv_b_ns: 0,
                },
            );
            pings.extend_from_slice(&f);
        }
        let mut out = Vec::new();
        echo_side(p, &pings[..], &mut out, "t").expect("echo");
        assert_eq!(out.len(), 3 * p.bytes());
        for (i, f) in out.chunks(p.bytes()).enumerate() {
            let s = get_head(f);
            assert_eq!((s.seq, s.t_send_ns), (i as u64, 100 + i as u64));
            assert!(s.t_recv_b_ns > 0);
        }
    }
}
