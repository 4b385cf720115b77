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
    let (tx, rx) = mpsc::channel::<Record>();
    let (drops_tx, drops_rx) = mpsc::channel::<BTreeMap<String, String>>();
    let writer = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || write_loop(file, infos, rx, drops_rx))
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
        .map_err(|_| anyhow::anyhow!("the MCAP writer thread panicked"))??;
    std::fs::rename(&part, &args.out)
        .with_context(|| format!("renaming {} to {}", part.display(), args.out.display()))?;
    tracing::info!(
        file = %args.out.display(),
        states,
        messages = written,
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

fn write_loop(
    file: File,
    infos: Vec<ChannelInfo>,
    rx: mpsc::Receiver<Record>,
    drops_rx: mpsc::Receiver<BTreeMap<String, String>>,
) -> Result<u64> {
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("xcav");
    let mut w =
        mcap::Writer::with_options(BufWriter::new(file), opts).context("starting the MCAP file")?;
    let mut channels = Vec::with_capacity(infos.len());
    for info in &infos {
        let sid = w.add_schema(info.schema_name, "jsonschema", &info.schema)?;
        channels.push(w.add_channel(sid, &info.topic, "json", &BTreeMap::new())?);
    }
    let mut written = 0u64;
    for rec in rx {
        let header = mcap::records::MessageHeader {
            channel_id: channels[rec.channel],
            sequence: rec.seq as u32,
            log_time: rec.log_time,
            publish_time: rec.publish_time,
        };
        w.write_to_known_channel(&header, &rec.data)
            .context("writing a message")?;
        written += 1;
    }
    if let Ok(drops) = drops_rx.try_recv() {
        w.write_metadata(&mcap::records::Metadata {
            name: "xcav.drops".into(),
            metadata: drops,
        })?;
    }
    w.finish().context("finishing the MCAP file")?;
    Ok(written)
}
