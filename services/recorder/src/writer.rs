//! The recording process.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use shm_types::*;
use xcav_cli::CommonArgs;
use xcav_runtime::{
    Domain, Executor, Runtime, ServiceQos, Subscriber, Task, TaskError, TaskReport, TickInfo,
};
use xcav_stack::Stack;

use crate::part::{self, part_path, PartFile, Reserve};

/// Command line of `xcav recorder`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecorderArgs {
    /// Stack, domain, lockstep (acknowledging ticks, so no sample is overwritten unread),
    /// process name.
    #[command(flatten)]
    pub common: CommonArgs,
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// One encoded message on its way to the writer thread.
struct Record {
    channel: usize,
    seq: u64,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

/// A subscriber for one topic plus the channel index its messages go to.
trait Tap {
    fn drain(&mut self, out: &mpsc::Sender<Record>) -> Result<()>;
    fn lost(&self) -> u64;
    fn topic(&self) -> &str;
}

struct TypedTap<T: Message> {
    channel: usize,
    sub: Subscriber<T>,
    /// Logged at their publish time instead of when drained: life-cycle events, which a late
    /// subscriber receives from the service's history.
    log_at_publish: bool,
}

impl<T: Message> Tap for TypedTap<T> {
    fn drain(&mut self, out: &mpsc::Sender<Record>) -> Result<()> {
        while let Some(msg) = self.sub.try_recv()? {
            let h = *msg.header();
            let data = serde_json::to_vec(&msg)
                .with_context(|| format!("encoding a message of {}", self.sub.service()))?;
            let log_time = if self.log_at_publish {
                h.t_pub_ns
            } else {
                xcav_runtime::clock::now_ns()
            };
            // A closed channel means the writer failed; its error is reported on join.
            let _ = out.send(Record {
                channel: self.channel,
                seq: h.seq,
                log_time,
                publish_time: h.t_pub_ns,
                data,
            });
        }
        Ok(())
    }
    fn lost(&self) -> u64 {
        self.sub.lost()
    }
    fn topic(&self) -> &str {
        self.sub.service()
    }
}

/// The channel table: (topic, schema name, JSON schema).
struct ChannelInfo {
    topic: String,
    schema_name: &'static str,
    schema: Vec<u8>,
}

fn schema_of<T: Message>() -> Result<Vec<u8>> {
    serde_json::to_vec(&shm_types::json::strict_schema::<T>())
        .with_context(|| format!("encoding the schema of {}", T::TYPE_NAME))
}

fn tap<T: Message>(
    rt: &Runtime,
    topic: &str,
    qos: ServiceQos,
    taps: &mut Vec<Box<dyn Tap>>,
    infos: &mut Vec<ChannelInfo>,
) -> Result<()> {
    let sub = rt.polled_subscriber::<T>(topic, qos, 256)?;
    infos.push(ChannelInfo {
        topic: topic.to_string(),
        schema_name: T::TYPE_NAME,
        schema: schema_of::<T>()?,
    });
    taps.push(Box::new(TypedTap {
        channel: infos.len() - 1,
        sub,
        log_at_publish: topic == STATUS,
    }));
    Ok(())
}

/// Runs the recorder until SIGINT/SIGTERM, then finalises the file.
pub fn run(args: RecorderArgs) -> Result<()> {
    // The lock first: a recording a live run writes is refused before anything else happens.
    let part = lock_part(&args.out)?;
    let stack = Stack::load(&args.common.stack)?;
    let settings = stack.task_settings(args.common.process.as_deref(), args.common.lockstep)?;
    let domain = Domain::new(&args.common.domain)?;
    let exec = Executor::new(&domain, "recorder", settings)?;
    let rt = exec.runtime();

    let mut taps: Vec<Box<dyn Tap>> = Vec::new();
    let mut infos = Vec::new();
    // The plant state is the clock: the recorder wakes on it and then drains every topic.
    let state = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 256)?;
    infos.push(ChannelInfo {
        topic: PLANT_STATE.into(),
        schema_name: PlantState::TYPE_NAME,
        schema: schema_of::<PlantState>()?,
    });
    tap::<PlantTruth>(rt, PLANT_TRUTH, ServiceQos::SINGLE, &mut taps, &mut infos)?;
    tap::<Setpoint>(rt, SETPOINT, ServiceQos::SINGLE, &mut taps, &mut infos)?;
    for c in 0..N_CYLINDERS {
        tap::<Command>(
            rt,
            &command_service(c),
            ServiceQos::SINGLE,
            &mut taps,
            &mut infos,
        )?;
    }
    for c in 0..N_CYLINDERS {
        tap::<Weights>(
            rt,
            &weights_service(c),
            ServiceQos::WEIGHTS,
            &mut taps,
            &mut infos,
        )?;
    }
    tap::<TickDone>(rt, TICK_DONE, ServiceQos::SHARED, &mut taps, &mut infos)?;
    tap::<Status>(rt, STATUS, ServiceQos::LIFECYCLE, &mut taps, &mut infos)?;
    tap::<RunControl>(rt, RUN_CONTROL, ServiceQos::SINGLE, &mut taps, &mut infos)?;
    tap::<Operator>(rt, OPERATOR, ServiceQos::SHARED, &mut taps, &mut infos)?;

    // The writer thread gets its own handle; ours keeps the lock until the file is installed.
    let file = part
        .file
        .try_clone()
        .with_context(|| format!("opening {}", part.path.display()))?;
    let max_bytes = stack.record.max_bytes;
    let (tx, rx) = mpsc::channel::<Record>();
    let (drops_tx, drops_rx) = mpsc::channel::<BTreeMap<String, String>>();
    let writer = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || write_loop(file, infos, rx, drops_rx, max_bytes, FLUSH_EVERY))
        .context("spawning the MCAP writer thread")?;

    let mut task = RecorderTask {
        taps,
        tx,
        drops_tx,
        states: 0,
    };
    exec.run(state, &mut task)?;
    let RecorderTask { tx, states, .. } = task;
    drop(tx);
    let written = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the MCAP writer thread panicked"))?
        .with_context(|| {
            format!(
                "recording {} (left unfinished: `xcav recover` may still finish it)",
                part.path.display()
            )
        })?;
    let kept = install(&part.path, &args.out)?;
    drop(part);
    if let Some(k) = kept {
        tracing::info!("{} existed: kept it as {}", args.out.display(), k.display());
    }
    tracing::info!(
        file = %args.out.display(),
        states,
        messages = written.messages,
        left_out = written.left_out,
        "recording finalised"
    );
    if let Some(e) = written.failed {
        return Err(e.context(format!(
            "recording {}: it was finished at that point and holds the {} messages before it \
             ({} later ones left out; the stack ran on)",
            args.out.display(),
            written.messages,
            written.left_out
        )));
    }
    Ok(())
}

/// Locks `<out>.part`; one left by a recorder that was killed is recovered first (installed
/// as `out`), so it is never overwritten.
fn lock_part(out: &Path) -> Result<PartFile> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    loop {
        let part = PartFile::lock(out)?;
        if part.len()? == 0 {
            return Ok(part);
        }
        if let Some(r) = part::recover_locked(part, out, "the next recorder")? {
            tracing::warn!("a stopped recorder left {}: {r}", part_path(out).display());
        }
    }
}

fn install(part: &Path, out: &Path) -> Result<Option<PathBuf>> {
    Ok(part::install(part, out)?)
}

/// The recorder's tick: the state, then whatever else arrived.
struct RecorderTask {
    taps: Vec<Box<dyn Tap>>,
    tx: mpsc::Sender<Record>,
    drops_tx: mpsc::Sender<BTreeMap<String, String>>,
    states: u64,
}

impl RecorderTask {
    fn drain(&mut self) -> Result<()> {
        for t in self.taps.iter_mut() {
            t.drain(&self.tx)?;
        }
        Ok(())
    }
}

impl Task for RecorderTask {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        let h = st.header;
        let data = serde_json::to_vec(st).context("encoding a plant state")?;
        let _ = self.tx.send(Record {
            channel: 0,
            seq: h.seq,
            log_time: at.t_recv_ns,
            publish_time: h.t_pub_ns,
            data,
        });
        self.drain()?;
        self.states += 1;
        Ok(())
    }

    fn idle(&mut self) -> Result<(), TaskError> {
        Ok(self.drain()?)
    }

    fn stop(&mut self, report: &TaskReport) -> Result<(), TaskError> {
        // Final drain: whatever arrived after the last state.
        self.drain()?;
        let mut drops = BTreeMap::new();
        drops.insert(PLANT_STATE.to_string(), report.lost.to_string());
        for t in &self.taps {
            drops.insert(t.topic().to_string(), t.lost().to_string());
        }
        let total: u64 = report.lost + self.taps.iter().map(|t| t.lost()).sum::<u64>();
        if total > 0 {
            tracing::warn!(
                dropped = total,
                "the recorder lost samples to buffer overflow"
            );
        }
        let _ = self.drops_tx.send(drops);
        Ok(())
    }
}

/// A `Write + Seek` that knows how long the file has grown, and that can be disconnected: once
/// the recorder seals the file itself, whatever the MCAP writer still writes goes nowhere.
struct Measured<W> {
    inner: W,
    pos: u64,
    /// Shared with the loop (the MCAP writer owns this writer and does not lend it back).
    len: Rc<Cell<u64>>,
    disconnected: Rc<Cell<bool>>,
}

impl<W: std::io::Write> std::io::Write for Measured<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = if self.disconnected.get() {
            buf.len()
        } else {
            self.inner.write(buf)?
        };
        self.pos += n as u64;
        self.len.set(self.len.get().max(self.pos));
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        if self.disconnected.get() {
            return Ok(());
        }
        self.inner.flush()
    }
}

impl<W: std::io::Seek> std::io::Seek for Measured<W> {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        if self.disconnected.get() {
            self.pos = match to {
                std::io::SeekFrom::Start(p) => p,
                std::io::SeekFrom::Current(d) => self.pos.saturating_add_signed(d),
                std::io::SeekFrom::End(d) => self.len.get().saturating_add_signed(d),
            };
            return Ok(self.pos);
        }
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}

/// Complete chunks reach the file at least this often, so a killed recorder loses at most the
/// last this much of the run.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// Room kept below `record.max_bytes` for the chunk being filled, the summary (schemas,
/// indexes, statistics) and the metadata written at the end.
const SUMMARY_RESERVE: u64 = 256 << 10;

/// Framing of a message record in a chunk (opcode, length, message header).
const MESSAGE_FRAMING: u64 = 9 + 22;

/// What the writer did.
#[derive(Debug, Default)]
struct Written {
    /// Messages in the file.
    messages: u64,
    /// Messages received but not in the file.
    left_out: u64,
    /// Why the recording stopped early, when not at `record.max_bytes`.
    failed: Option<anyhow::Error>,
}

/// Why the writer stopped writing messages.
enum Stop {
    SizeLimit,
    DiskFull,
    Failed(anyhow::Error),
}

impl Stop {
    fn of(e: mcap::McapError, what: &str) -> Stop {
        let full = matches!(&e, mcap::McapError::Io(io)
            if matches!(io.raw_os_error(), Some(libc::ENOSPC) | Some(libc::EDQUOT)));
        if full {
            Stop::DiskFull
        } else {
            Stop::Failed(anyhow::Error::new(e).context(what.to_string()))
        }
    }
}

type McapWriter = mcap::Writer<BufWriter<Measured<File>>>;

/// The MCAP writer with what the loop knows about the file behind it.
struct Sink {
    w: McapWriter,
    /// A second handle on the file: room reservations and the seal.
    file: File,
    len: Rc<Cell<u64>>,
    disconnected: Rc<Cell<bool>>,
    /// The end of the last complete chunk with room for the seal after it.
    sealable: u64,
    /// Messages before `sealable`.
    sealed_messages: u64,
    /// Messages written after `sealable`, and the log time of the first.
    pending: u64,
    pending_from: u64,
    /// Uncompressed bytes in the open chunk.
    chunk_bytes: u64,
    last_flush: Instant,
    /// The end of a complete chunk that found no room to reserve.
    unreserved: Option<u64>,
    /// `fallocate` is unsupported here: warned once, the seal then needs luck on a full disk.
    no_reserve: bool,
}

impl Sink {
    /// Finishes the open chunk, flushes it to the file and reserves room for the seal after it.
    fn checkpoint(&mut self) -> Option<Stop> {
        self.last_flush = Instant::now();
        self.chunk_bytes = 0;
        if let Err(e) = self.w.flush() {
            return Some(Stop::of(e, "writing a chunk"));
        }
        let at = self.len.get();
        match part::reserve(&self.file, at) {
            Ok(Reserve::Done) => {}
            Ok(Reserve::Unsupported) => {
                if !self.no_reserve {
                    tracing::warn!(
                        "the file system cannot preallocate: on a full disk the recording may be \
                         left unfinished (`xcav recover` finishes it once there is room)"
                    );
                }
                self.no_reserve = true;
            }
            // The chunk is complete but without room reserved after it: the seal tries there
            // first, then at `sealable`.
            Ok(Reserve::Full) => {
                self.unreserved = Some(at);
                return Some(Stop::DiskFull);
            }
            Err(e) => {
                return Some(Stop::Failed(
                    anyhow::Error::new(e).context("reserving room for the end of the file"),
                ))
            }
        }
        self.sealable = at;
        self.sealed_messages += self.pending;
        self.pending = 0;
        None
    }
}

fn warn_stop(s: &Stop, max_bytes: Option<u64>) {
    match s {
        Stop::SizeLimit => tracing::warn!(
            max_bytes = max_bytes.unwrap_or(0),
            "recording reached record.max_bytes: later messages are not recorded (the stack runs on)"
        ),
        Stop::DiskFull => tracing::error!(
            "the disk is full: later messages are not recorded (the stack runs on); the file is \
             finished after its last complete chunk"
        ),
        Stop::Failed(e) => tracing::error!(
            "cannot write the recording ({e:#}); the stack runs on, nothing more is recorded"
        ),
    }
}

/// Writes every record from `rx` to `out` as MCAP, staying under `max_bytes`, with complete
/// chunks on disk at least every `flush_every`; then the drop counts (if the task sent them)
/// and a truncation note, and the summary. A full disk or a write error stops the writing but
/// not the draining (the recorder never blocks the stack on its disk); the file is then sealed
/// after its last complete chunk, in the room reserved for that.
fn write_loop(
    out: File,
    infos: Vec<ChannelInfo>,
    rx: mpsc::Receiver<Record>,
    drops_rx: mpsc::Receiver<BTreeMap<String, String>>,
    max_bytes: Option<u64>,
    flush_every: Duration,
) -> Result<Written> {
    let chunk = max_bytes.map_or(mcap::WriteOptions::DEFAULT_CHUNK_SIZE, |m| {
        (m / 16).min(mcap::WriteOptions::DEFAULT_CHUNK_SIZE)
    });
    // Chunks end where the loop says (size or time), so each ends at a checkpoint.
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(None)
        .profile("xcav");
    let file = out
        .try_clone()
        .context("opening the recording a second time")?;
    let len = Rc::new(Cell::new(0));
    let disconnected = Rc::new(Cell::new(false));
    let measured = Measured {
        inner: out,
        pos: 0,
        len: len.clone(),
        disconnected: disconnected.clone(),
    };
    let mut w = mcap::Writer::with_options(BufWriter::new(measured), opts)
        .context("starting the MCAP file")?;
    let mut channels = Vec::with_capacity(infos.len());
    for info in &infos {
        let sid = w.add_schema(info.schema_name, "jsonschema", &info.schema)?;
        channels.push(w.add_channel(sid, &info.topic, "json", &BTreeMap::new())?);
    }
    let mut sink = Sink {
        w,
        file,
        len,
        disconnected,
        sealable: 0,
        sealed_messages: 0,
        pending: 0,
        pending_from: 0,
        chunk_bytes: 0,
        last_flush: Instant::now(),
        unreserved: None,
        no_reserve: false,
    };
    // The header, schemas and channels are on disk before the first message.
    let mut stop = sink.checkpoint();
    // Messages go to the file until the limit or an error; after that they are drained.
    let budget = max_bytes.map(|m| m.saturating_sub(SUMMARY_RESERVE + chunk));
    let (mut received, mut first_left_out) = (0u64, None::<u64>);
    loop {
        let wait = flush_every.saturating_sub(sink.last_flush.elapsed());
        let rec = match rx.recv_timeout(wait) {
            Ok(r) => Some(r),
            Err(mpsc::RecvTimeoutError::Timeout) => None,
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let due = sink.last_flush.elapsed() >= flush_every || sink.chunk_bytes >= chunk;
        if due && stop.is_none() && sink.pending > 0 {
            stop = sink.checkpoint();
            if let Some(s) = &stop {
                warn_stop(s, max_bytes);
            }
        } else if due {
            sink.last_flush = Instant::now();
        }
        let Some(rec) = rec else { continue };
        received += 1;
        if stop.is_none() && budget.is_some_and(|b| sink.len.get() + rec.data.len() as u64 > b) {
            stop = Some(Stop::SizeLimit);
            warn_stop(&Stop::SizeLimit, max_bytes);
        }
        if stop.is_some() {
            first_left_out.get_or_insert(rec.log_time);
            continue;
        }
        let header = mcap::records::MessageHeader {
            channel_id: channels[rec.channel],
            sequence: rec.seq as u32,
            log_time: rec.log_time,
            publish_time: rec.publish_time,
        };
        match sink.w.write_to_known_channel(&header, &rec.data) {
            Ok(()) => {
                if sink.pending == 0 {
                    sink.pending_from = rec.log_time;
                }
                sink.pending += 1;
                sink.chunk_bytes += rec.data.len() as u64 + MESSAGE_FRAMING;
            }
            Err(e) => {
                let s = Stop::of(e, "writing a message");
                warn_stop(&s, max_bytes);
                stop = Some(s);
                first_left_out.get_or_insert(rec.log_time);
            }
        }
    }
    let drops = drops_rx.try_recv().ok();
    let note = |reason: String, messages: u64, at: u64| mcap::records::Metadata {
        name: "xcav.truncated".into(),
        metadata: BTreeMap::from([
            ("reason".to_string(), reason),
            ("max_bytes".to_string(), max_bytes.unwrap_or(0).to_string()),
            ("left_out".to_string(), (received - messages).to_string()),
            ("at_log_time_ns".to_string(), at.to_string()),
        ]),
    };
    let drops_note = drops.map(|d| mcap::records::Metadata {
        name: "xcav.drops".into(),
        metadata: d,
    });
    // A clean end (or the size limit): the MCAP writer's own finish, with its summary. The
    // last chunk is checkpointed first, so a finish that fails still has everything sealable.
    if matches!(stop, None | Some(Stop::SizeLimit)) {
        let limited = stop.is_some();
        stop = sink.checkpoint().or(stop);
        if matches!(stop, None | Some(Stop::SizeLimit)) {
            let messages = sink.sealed_messages;
            let mut notes: Vec<_> = drops_note.iter().cloned().collect();
            if limited {
                let at = first_left_out.unwrap_or(0);
                notes.push(note("record.max_bytes".into(), messages, at));
            }
            let finished = notes
                .iter()
                .try_for_each(|m| sink.w.write_metadata(m))
                .and_then(|()| sink.w.finish().map(|_| ()));
            match finished {
                Ok(()) => {
                    return Ok(Written {
                        messages,
                        left_out: received - messages,
                        failed: None,
                    })
                }
                Err(e) => stop = Some(Stop::of(e, "finishing the MCAP file")),
            }
        }
    }
    // The seal: after the last complete chunk, in the room reserved there. A chunk completed
    // without its reservation is tried first.
    let (reason, failed) = match stop {
        Some(Stop::Failed(e)) => (format!("{e:#}"), e),
        _ => (
            "disk full".to_string(),
            anyhow::anyhow!("the disk is full (ENOSPC)"),
        ),
    };
    sink.disconnected.set(true);
    let Sink {
        w,
        file,
        sealable,
        sealed_messages,
        pending,
        pending_from,
        unreserved,
        ..
    } = sink;
    drop(w);
    let after_pending = first_left_out.unwrap_or(0);
    let mut tries = Vec::new();
    if let Some(end) = unreserved {
        tries.push((end, sealed_messages + pending, after_pending));
    }
    let from = if pending > 0 {
        pending_from
    } else {
        after_pending
    };
    tries.push((sealable, sealed_messages, from));
    let mut last_err = None;
    for (cut, messages, at) in tries {
        let mut notes: Vec<_> = drops_note.iter().cloned().collect();
        notes.push(note(reason.clone(), messages, at));
        match part::seal(&file, cut, &notes) {
            Ok(_) => {
                return Ok(Written {
                    messages,
                    left_out: received - messages,
                    failed: Some(failed),
                })
            }
            Err(e) => last_err = Some(e),
        }
    }
    Err(anyhow::Error::new(last_err.expect("one seal was tried"))
        .context(format!("sealing the recording after: {failed:#}")))
}
#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::MetadataExt;

    fn infos() -> Vec<ChannelInfo> {
        vec![ChannelInfo {
            topic: PLANT_STATE.into(),
            schema_name: PlantState::TYPE_NAME,
            schema: schema_of::<PlantState>().unwrap(),
        }]
    }

    /// A record of an incompressible-ish 1 KiB payload.
    fn record(i: u64) -> Record {
        let mut x = 0x9e37_79b9_7f4a_7c15u64 ^ i.wrapping_mul(0x2545_f491_4f6c_dd1d);
        let data: Vec<u8> = (0..1024)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                b'a' + (x % 26) as u8
            })
            .collect();
        Record {
            channel: 0,
            seq: i,
            log_time: i,
            publish_time: i,
            data,
        }
    }

    /// Sends `n` records and the drop counts, and closes the channels.
    fn feed(
        n: u64,
    ) -> (
        mpsc::Receiver<Record>,
        mpsc::Receiver<BTreeMap<String, String>>,
    ) {
        let (tx, rx) = mpsc::channel();
        let (dtx, drx) = mpsc::channel();
        for i in 0..n {
            tx.send(record(i)).unwrap();
        }
        dtx.send(BTreeMap::from([(PLANT_STATE.to_string(), "0".to_string())]))
            .unwrap();
        (rx, drx)
    }

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("xcav-writer-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// The sequence numbers of the messages, checked to be 0, 1, 2, ….
    fn prefix_len(bytes: &[u8]) -> u64 {
        let seqs: Vec<u32> = mcap::MessageStream::new(bytes)
            .unwrap()
            .map(|m| m.unwrap().sequence)
            .collect();
        assert!(seqs.iter().enumerate().all(|(i, s)| *s == i as u32));
        seqs.len() as u64
    }

    fn notes(bytes: &[u8]) -> BTreeMap<String, BTreeMap<String, String>> {
        mcap::read::LinearReader::new(bytes)
            .unwrap()
            .filter_map(|r| match r.unwrap() {
                mcap::records::Record::Metadata(m) => Some((m.name, m.metadata)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn the_size_limit_holds_and_the_file_stays_a_finished_mcap() {
        let d = temp("limit");
        let path = d.join("limit.mcap");
        let limit = xcav_stack::MIN_RECORD_BYTES;
        let (rx, drx) = feed(4000); // about 4 MB of payload
        let file = File::create(&path).unwrap();
        let done = write_loop(file, infos(), rx, drx, Some(limit), FLUSH_EVERY).expect("written");
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.len() as u64 <= limit, "{} bytes", bytes.len());
        assert!(done.left_out > 0 && done.messages > 0, "{done:?}");
        assert!(done.failed.is_none());
        assert_eq!(done.messages + done.left_out, 4000);
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert_eq!(prefix_len(&bytes), done.messages);
        let names: Vec<String> = summary
            .metadata_indexes
            .iter()
            .map(|i| mcap::read::metadata(&bytes, i).unwrap().name)
            .collect();
        assert_eq!(names, ["xcav.drops", "xcav.truncated"]);
        // The limit is used, not wasted: at least half of it holds messages.
        assert!(bytes.len() as u64 > limit / 2, "{} bytes", bytes.len());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_full_disk_leaves_a_sealed_file_with_everything_before_it() {
        let disk = 4u64 << 20;
        let fs = testkit::Tmpfs::mount("writer-full", disk);
        let path = fs.path().join("full.mcap");
        let (rx, drx) = feed(8000); // about 8 MB of payload, 5 MB compressed
        let file = File::create(&path).unwrap();
        let done = write_loop(file, infos(), rx, drx, None, FLUSH_EVERY).expect("sealed");
        let failed = format!("{:#}", done.failed.expect("a full disk is reported"));
        assert!(failed.contains("disk is full"), "{failed}");
        let bytes = std::fs::read(&path).unwrap();
        // A valid MCAP without summary: every message up to the last complete chunk.
        assert!(mcap::Summary::read(&bytes).unwrap().is_none());
        assert_eq!(prefix_len(&bytes), done.messages);
        assert_eq!(done.messages + done.left_out, 8000);
        let n = notes(&bytes);
        let cut = &n["xcav.truncated"];
        assert_eq!(cut["reason"], "disk full");
        assert_eq!(cut["left_out"], done.left_out.to_string());
        assert_eq!(cut["at_log_time_ns"], done.messages.to_string());
        assert_eq!(n["xcav.drops"][PLANT_STATE], "0");
        // Most of the disk holds messages: all but the chunk being written when it filled
        // (about 0.6 MiB compressed) and the reserve.
        let size = bytes.len() as u64;
        eprintln!(
            "full disk: {size} of {disk} bytes, {} messages, {} left out",
            done.messages, done.left_out
        );
        assert!(size > disk - (1 << 20), "{size} of {disk} bytes");
        // The reserve beyond the end is given back.
        let blocks = std::fs::metadata(&path).unwrap().blocks() * 512;
        assert!(blocks < size + 8192, "{blocks} bytes allocated for {size}");
    }

    #[test]
    fn a_killed_writer_leaves_every_chunk_older_than_the_flush_interval_recoverable() {
        let d = temp("killed");
        let path = d.join("run.mcap.part");
        let (tx, rx) = mpsc::channel();
        let (_dtx, drx) = mpsc::channel();
        let file = File::create(&path).unwrap();
        let every = Duration::from_millis(100);
        let writer = std::thread::spawn(move || write_loop(file, infos(), rx, drx, None, every));
        for i in 0..200 {
            tx.send(record(i)).unwrap();
        }
        std::thread::sleep(every * 4);
        // What a SIGKILL leaves: the bytes in the file now (the writer is mid-run).
        let snapshot = std::fs::read(&path).unwrap();
        for i in 200..300 {
            tx.send(record(i)).unwrap();
        }
        drop(tx);
        writer.join().unwrap().unwrap();
        let s = part::scan(&snapshot).unwrap();
        assert_eq!(
            s.messages, 200,
            "every message older than the flush interval"
        );
        assert!(!s.finished);
        // Cut anywhere, the snapshot recovers to a valid file holding a prefix of the
        // messages, never fewer for a longer cut.
        let out = d.join("cut.mcap");
        let mut last = 0;
        for cut in (0..snapshot.len()).step_by(701).chain([snapshot.len()]) {
            std::fs::write(part_path(&out), &snapshot[..cut]).unwrap();
            let r = match crate::recover(&out) {
                // Magic and header (profile, library) take the first 45 bytes.
                Err(crate::PartError::NothingRecorded { .. }) if cut < 45 => continue,
                r => r.unwrap(),
            };
            let bytes = std::fs::read(&out).unwrap();
            let n = prefix_len(&bytes);
            assert_eq!(n, r.messages, "cut at {cut}");
            assert!(n >= last, "cut at {cut}: {n} < {last}");
            assert_eq!(notes(&bytes)["xcav.recovered"]["by"], "xcav recover");
            last = n;
            std::fs::remove_file(&out).unwrap();
        }
        assert_eq!(last, 200);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_part_left_by_a_killed_recorder_is_recovered_before_the_next_recording_starts() {
        let d = temp("stale");
        let out = d.join("run.mcap");
        let (rx, drx) = feed(50);
        let first = d.join("first.mcap");
        write_loop(
            File::create(&first).unwrap(),
            infos(),
            rx,
            drx,
            None,
            FLUSH_EVERY,
        )
        .unwrap();
        let bytes = std::fs::read(&first).unwrap();
        // Its end is missing, and an older recording is at the name.
        std::fs::write(part_path(&out), &bytes[..bytes.len() - 100]).unwrap();
        std::fs::write(&out, b"older").unwrap();
        let part = lock_part(&out).unwrap();
        assert_eq!(
            part.len().unwrap(),
            0,
            "a fresh .part for the new recording"
        );
        assert_eq!(prefix_len(&std::fs::read(&out).unwrap()), 50);
        assert_eq!(std::fs::read(d.join("run.1.mcap")).unwrap(), b"older");
        drop(part);
        // One killed inside the header holds nothing: it is reused.
        std::fs::write(part_path(&out), &bytes[..12]).unwrap();
        assert_eq!(lock_part(&out).unwrap().len().unwrap(), 0);
        let _ = std::fs::remove_dir_all(&d);
    }
}
