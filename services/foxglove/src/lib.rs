//! `xcav foxglove-bridge`: serves every topic of a running stack over the Foxglove WebSocket
//! protocol, so Foxglove shows the stack live, without a file. Messages are the recorder's JSON
//! with the same strict JSON Schemas, one channel per service.
//!
//! It is an ordinary subscriber: it wakes on the plant state (like the recorder, after the
//! critical path), drains every other topic without a listener, never acknowledges ticks, and
//! is not critical: the stack runs the same with or without it. `xcav run --foxglove[=HOST:PORT]`
//! adds it to a stack.

#![warn(missing_docs)]

use std::sync::Arc;

use anyhow::{Context, Result};
use foxglove::{ChannelBuilder, RawChannel, Schema, WebSocketServer};
use shm_types::qos::{services, ServiceSpec};
use shm_types::{ForMessage, Message, PlantState, PLANT_STATE};
use xcav_cli::CommonArgs;
use xcav_runtime::{Domain, Executor, Runtime, ServiceQos, Subscriber, Task, TaskError, TickInfo};
use xcav_stack::Stack;

/// Command line of `xcav foxglove-bridge`.
#[derive(Debug, Clone, clap::Args)]
pub struct BridgeArgs {
    /// Stack, domain, process name.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Where the WebSocket server listens (`HOST:PORT`; Foxglove's default port is 8765).
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub listen: String,
}

/// One topic: its subscriber and its Foxglove channel.
trait Tap {
    fn drain(&mut self) -> Result<()>;
}

struct TypedTap<T: Message> {
    sub: Subscriber<T>,
    channel: Arc<RawChannel>,
}

impl<T: Message> Tap for TypedTap<T> {
    fn drain(&mut self) -> Result<()> {
        while let Some(msg) = self.sub.try_recv()? {
            forward(&self.channel, &msg)?;
        }
        Ok(())
    }
}

fn forward<T: Message>(channel: &RawChannel, msg: &T) -> Result<()> {
    let data = serde_json::to_vec(msg).with_context(|| format!("encoding a {}", T::TYPE_NAME))?;
    channel.log(&data);
    Ok(())
}

fn channel<T: Message>(topic: &str) -> Result<Arc<RawChannel>> {
    let schema = serde_json::to_vec(&shm_types::json::strict_schema::<T>())
        .with_context(|| format!("encoding the schema of {}", T::TYPE_NAME))?;
    ChannelBuilder::new(topic)
        .message_encoding("json")
        .schema(Schema::new(T::TYPE_NAME, "jsonschema", schema))
        .build_raw()
        .with_context(|| format!("creating the Foxglove channel {topic}"))
}

/// Makes the tap of one contract service.
struct MakeTap<'a> {
    rt: &'a Runtime,
    spec: &'a ServiceSpec,
}

impl ForMessage for MakeTap<'_> {
    type Output = Result<Box<dyn Tap>>;
    fn run<T: Message>(self) -> Self::Output {
        Ok(Box::new(TypedTap::<T> {
            sub: self
                .rt
                .polled_subscriber::<T>(&self.spec.name, self.spec.qos, 64)?,
            channel: channel::<T>(&self.spec.name)?,
        }))
    }
}

struct Bridge {
    state: Arc<RawChannel>,
    taps: Vec<Box<dyn Tap>>,
}

impl Bridge {
    fn drain(&mut self) -> Result<()> {
        for t in &mut self.taps {
            t.drain()?;
        }
        Ok(())
    }
}

impl Task for Bridge {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, _: &TickInfo) -> Result<(), TaskError> {
        forward(&self.state, st)?;
        Ok(self.drain()?)
    }

    fn idle(&mut self) -> Result<(), TaskError> {
        Ok(self.drain()?)
    }
}

/// Serves the stack's topics until SIGINT/SIGTERM.
pub fn run(args: BridgeArgs) -> Result<()> {
    let stack = Stack::load(&args.common.stack)?;
    let (host, port) = args
        .listen
        .rsplit_once(':')
        .and_then(|(h, p)| Some((h.to_string(), p.parse::<u16>().ok()?)))
        .with_context(|| format!("--listen `{}`: expected HOST:PORT", args.listen))?;
    let settings = stack.task_settings(args.common.process.as_deref(), false)?;
    let domain = Domain::new(&args.common.domain)?;
    let exec = Executor::new(&domain, "foxglove", settings)?;
    let rt = exec.runtime();
    let states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 64)?;
    let mut taps = Vec::new();
    for spec in services().iter().filter(|s| s.name != PLANT_STATE) {
        let tap = shm_types::for_message(spec.payload, MakeTap { rt, spec })
            .with_context(|| format!("no message type {} in this build", spec.payload))??;
        taps.push(tap);
    }
    let mut bridge = Bridge {
        state: channel::<PlantState>(PLANT_STATE)?,
        taps,
    };
    let server = WebSocketServer::new()
        .name(format!("xcav {}", domain.name()))
        .bind(host.clone(), port)
        .start_blocking()
        .with_context(|| format!("starting the Foxglove WebSocket server on {}", args.listen))?;
    tracing::info!(url = %format!("ws://{host}:{}", server.port()), "Foxglove live view");
    exec.run(states, &mut bridge)?;
    let _ = server.stop();
    Ok(())
}
