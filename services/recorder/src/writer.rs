//! The recording process.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

use anyhow::{Context, Result};
use shm_types::*;
use xcav_runtime::{
    CommonArgs, Domain, Executor, Runtime, ServiceQos, Subscriber, Task, TaskError, TaskReport,
    TickInfo,
};
use xcav_stack::Stack;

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
            ServiceQos::SINGLE,
            &mut taps,
            &mut infos,
        )?;
    }
    tap::<TickDone>(rt, TICK_DONE, ServiceQos::SHARED, &mut taps, &mut infos)?;
    tap::<Status>(rt, STATUS, ServiceQos::LIFECYCLE, &mut taps, &mut infos)?;
    tap::<RunControl>(rt, RUN_CONTROL, ServiceQos::SINGLE, &mut taps, &mut infos)?;

    let part = part_path(&args.out);
    let file = File::create(&part).with_context(|| format!("creating {}", part.display()))?;
    let max_bytes = stack.record.max_bytes;
    let (tx, rx) = mpsc::channel::<Record>();
    let (drops_tx, drops_rx) = mpsc::channel::<BTreeMap<String, String>>();
    let writer = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || write_loop(BufWriter::new(file), infos, rx, drops_rx, max_bytes))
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
        .with_context(|| format!("recording {}", part.display()))?;
    std::fs::rename(&part, &args.out)
        .with_context(|| format!("renaming {} to {}", part.display(), args.out.display()))?;
    tracing::info!(
        file = %args.out.display(),
        states,
        messages = written.messages,
        left_out = written.left_out,
        "recording finalised"
    );
    Ok(())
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

fn part_path(out: &Path) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(".part");
    PathBuf::from(s)
}

/// A `Write + Seek` that knows how long the file has grown.
struct Measured<W> {
    inner: W,
    pos: u64,
    /// Shared with the loop (the MCAP writer owns this writer and does not lend it back).
    len: std::rc::Rc<std::cell::Cell<u64>>,
}

impl<W: std::io::Write> std::io::Write for Measured<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        self.len.set(self.len.get().max(self.pos));
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: std::io::Seek> std::io::Seek for Measured<W> {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}

/// Room kept below `record.max_bytes` for the chunk being filled, the summary (schemas,
/// indexes, statistics) and the metadata written at the end.
const SUMMARY_RESERVE: u64 = 256 << 10;

/// What the writer did.
#[derive(Debug, Default, PartialEq, Eq)]
struct Written {
    /// Messages in the file.
    messages: u64,
    /// Messages not recorded because the size limit was reached.
    left_out: u64,
    /// Log time of the first message left out (0 = none).
    truncated_at_ns: u64,
}

/// Writes every record from `rx` to `out` as MCAP, staying under `max_bytes`; then the drop
/// counts (if the task sent them) and a truncation note, and the summary. A write error
/// stops the writing but not the draining: the recorder never blocks the stack on its disk.
fn write_loop<W: std::io::Write + std::io::Seek>(
    out: W,
    infos: Vec<ChannelInfo>,
    rx: mpsc::Receiver<Record>,
    drops_rx: mpsc::Receiver<BTreeMap<String, String>>,
    max_bytes: Option<u64>,
) -> Result<Written> {
    let chunk = max_bytes.map_or(mcap::WriteOptions::DEFAULT_CHUNK_SIZE, |m| {
        (m / 16).min(mcap::WriteOptions::DEFAULT_CHUNK_SIZE)
    });
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(chunk))
        .profile("xcav");
    let len = std::rc::Rc::new(std::cell::Cell::new(0));
    let file = Measured {
        inner: out,
        pos: 0,
        len: len.clone(),
    };
    let mut w = mcap::Writer::with_options(file, opts).context("starting the MCAP file")?;
    let mut channels = Vec::with_capacity(infos.len());
    for info in &infos {
        let sid = w.add_schema(info.schema_name, "jsonschema", &info.schema)?;
        channels.push(w.add_channel(sid, &info.topic, "json", &BTreeMap::new())?);
    }
    // Messages go to the file until the limit or an error; after that they are drained.
    let budget = max_bytes.map(|m| m.saturating_sub(SUMMARY_RESERVE + chunk));
    let mut done = Written::default();
    let mut failed: Option<anyhow::Error> = None;
    for rec in rx {
        if failed.is_some() {
            continue;
        }
        let full = budget.is_some_and(|b| len.get() + rec.data.len() as u64 > b);
        if full || done.left_out > 0 {
            if done.left_out == 0 {
                done.truncated_at_ns = rec.log_time;
                tracing::warn!(
                    max_bytes = max_bytes.unwrap_or(0),
                    messages = done.messages,
                    "recording reached record.max_bytes: later messages are not recorded (the stack runs on)"
                );
            }
            done.left_out += 1;
            continue;
        }
        let header = mcap::records::MessageHeader {
            channel_id: channels[rec.channel],
            sequence: rec.seq as u32,
            log_time: rec.log_time,
            publish_time: rec.publish_time,
        };
        match w.write_to_known_channel(&header, &rec.data) {
            Ok(()) => done.messages += 1,
            Err(e) => {
                tracing::error!(
                    "cannot write the recording ({e}); the stack runs on, nothing more is recorded"
                );
                failed = Some(anyhow::Error::new(e).context("writing a message"));
            }
        }
    }
    if let Some(e) = failed {
        return Err(e);
    }
    if let Ok(drops) = drops_rx.try_recv() {
        w.write_metadata(&mcap::records::Metadata {
            name: "xcav.drops".into(),
            metadata: drops,
        })?;
    }
    if done.left_out > 0 {
        w.write_metadata(&mcap::records::Metadata {
            name: "xcav.truncated".into(),
            metadata: BTreeMap::from([
                ("reason".to_string(), "record.max_bytes".to_string()),
                ("max_bytes".to_string(), max_bytes.unwrap_or(0).to_string()),
                ("left_out".to_string(), done.left_out.to_string()),
                (
                    "at_log_time_ns".to_string(),
                    done.truncated_at_ns.to_string(),
                ),
            ]),
        })?;
    }
    w.finish().context("finishing the MCAP file")?;
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn infos() -> Vec<ChannelInfo> {
        vec![ChannelInfo {
            topic: PLANT_STATE.into(),
            schema_name: PlantState::TYPE_NAME,
            schema: schema_of::<PlantState>().unwrap(),
        }]
    }

    /// Sends `n` records of incompressible-ish 1 KiB payloads and closes the channels.
    fn feed(
        n: u64,
    ) -> (
        mpsc::Receiver<Record>,
        mpsc::Receiver<BTreeMap<String, String>>,
    ) {
        let (tx, rx) = mpsc::channel();
        let (dtx, drx) = mpsc::channel();
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for i in 0..n {
            let data: Vec<u8> = (0..1024)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    b'a' + (x % 26) as u8
                })
                .collect();
            tx.send(Record {
                channel: 0,
                seq: i,
                log_time: i,
                publish_time: i,
                data,
            })
            .unwrap();
        }
        dtx.send(BTreeMap::from([(PLANT_STATE.to_string(), "0".to_string())]))
            .unwrap();
        (rx, drx)
    }

    #[test]
    fn the_size_limit_holds_and_the_file_stays_a_finished_mcap() {
        let limit = xcav_stack::MIN_RECORD_BYTES;
        let (rx, drx) = feed(4000); // about 4 MB of payload
        let mut file = Cursor::new(Vec::new());
        let done = write_loop(&mut file, infos(), rx, drx, Some(limit)).expect("written");
        let bytes = file.into_inner();
        assert!(bytes.len() as u64 <= limit, "{} bytes", bytes.len());
        assert!(done.left_out > 0 && done.messages > 0, "{done:?}");
        assert_eq!(done.messages + done.left_out, 4000);
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let count = mcap::MessageStream::new(&bytes).unwrap().count() as u64;
        assert_eq!(count, done.messages);
        let names: Vec<String> = summary
            .metadata_indexes
            .iter()
            .map(|i| mcap::read::metadata(&bytes, i).unwrap().name)
            .collect();
        assert_eq!(names, ["xcav.drops", "xcav.truncated"]);
        // The limit is used, not wasted: at least half of it holds messages.
        assert!(bytes.len() as u64 > limit / 2, "{} bytes", bytes.len());
    }

    /// A file that takes `room` bytes, then fails as a full disk does.
    struct FullDisk {
        inner: Cursor<Vec<u8>>,
        room: u64,
    }

    impl std::io::Write for FullDisk {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.inner.position() + buf.len() as u64 > self.room {
                return Err(std::io::Error::from_raw_os_error(libc_enospc()));
            }
            self.inner.write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl std::io::Seek for FullDisk {
        fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
            self.inner.seek(to)
        }
    }

    fn libc_enospc() -> i32 {
        28 // ENOSPC on Linux
    }

    #[test]
    fn a_full_disk_is_an_error_after_every_record_was_drained() {
        let (rx, drx) = feed(3000);
        let disk = FullDisk {
            inner: Cursor::new(Vec::new()),
            room: 500_000,
        };
        let err = write_loop(disk, infos(), rx, drx, None).expect_err("the disk is full");
        let text = format!("{err:#}");
        assert!(
            text.contains("writing a message") || text.contains("finishing"),
            "{text}"
        );
    }
}
