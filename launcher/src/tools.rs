//! Introspection of a running stack, like `ros2 topic`: `xcav domains`, `xcav topics`,
//! `xcav echo TOPIC` (JSON lines) and `xcav hz TOPIC`. They join the domain as an ordinary
//! subscriber; nothing on the control path changes.

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use shm_types::qos::{services, ServiceSpec};
use shm_types::{ForMessage, Message};
use xcav_runtime::introspect::{self, TopicInfo};
use xcav_runtime::{Domain, Runtime};

/// `--domain`, shared by the tools.
#[derive(Debug, Clone, clap::Args)]
pub struct DomainArg {
    /// The stack's domain (default: the only one with live nodes).
    #[arg(long)]
    pub domain: Option<String>,
}

/// `xcav domains`.
#[derive(Debug, clap::Args)]
pub struct DomainsArgs {
    /// One JSON object per line instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `xcav topics`.
#[derive(Debug, clap::Args)]
pub struct TopicsArgs {
    #[command(flatten)]
    pub domain: DomainArg,
    /// One JSON object per line instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `xcav echo`.
#[derive(Debug, clap::Args)]
pub struct EchoArgs {
    /// The topic, e.g. `xcav/plant/state`.
    pub topic: String,
    #[command(flatten)]
    pub domain: DomainArg,
    /// Stop after this many messages (default: until the stack ends or Ctrl-C).
    #[arg(long)]
    pub count: Option<u64>,
    /// Give up after this many seconds without a message (0.01 to 86400).
    #[arg(long, default_value_t = 5.0, value_parser = seconds_in(0.01, MAX_SECONDS))]
    pub timeout: f64,
}

/// `xcav hz`.
#[derive(Debug, clap::Args)]
pub struct HzArgs {
    /// The topic, e.g. `xcav/plant/state`.
    pub topic: String,
    #[command(flatten)]
    pub domain: DomainArg,
    /// How long to measure [s] (0.1 to 86400).
    #[arg(long, default_value_t = 5.0, value_parser = seconds_in(0.1, MAX_SECONDS))]
    pub duration: f64,
}

/// Longest `--timeout` / `--duration` of the tools [s]: a day (a `Duration` from any larger
/// float may not exist, and `now + it` may not be an `Instant`).
pub const MAX_SECONDS: f64 = 86_400.0;

/// A clap parser of a number of seconds in `[lo, hi]`: non-finite, huge or tiny values are
/// refused with the range, never clamped in silence.
fn seconds_in(lo: f64, hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone {
    move |s: &str| {
        let v: f64 = s
            .trim()
            .parse()
            .map_err(|_| format!("`{s}` is not a number of seconds"))?;
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(format!(
                "must be a number of seconds in [{lo}, {hi}], got {s}"
            ))
        }
    }
}

impl DomainArg {
    pub(crate) fn resolve(&self) -> Result<Domain> {
        let name = match &self.domain {
            Some(d) => d.clone(),
            None => {
                let live: Vec<String> = introspect::domains()
                    .into_iter()
                    .filter(|d| d.live_nodes != Some(0))
                    .map(|d| d.name)
                    .collect();
                match live.as_slice() {
                    [one] => one.clone(),
                    [] => bail!(
                        "no stack is running (no domain has live nodes); start one with `xcav run`"
                    ),
                    many => bail!(
                        "several domains are running ({}); choose one with --domain",
                        many.join(", ")
                    ),
                }
            }
        };
        Ok(Domain::new(&name)?)
    }
}

/// `xcav domains`.
pub fn domains(a: DomainsArgs) -> Result<()> {
    let all = introspect::domains();
    if a.json {
        for d in &all {
            println!(
                "{}",
                serde_json::json!({"domain": d.name, "services": d.services, "live_nodes": d.live_nodes})
            );
        }
        return Ok(());
    }
    println!("{:<34} {:>8} {:>10}", "domain", "services", "live nodes");
    for d in &all {
        let live = d.live_nodes.map_or("unknown".into(), |n| n.to_string());
        println!("{:<34} {:>8} {:>10}", d.name, d.services, live);
    }
    Ok(())
}

fn count(x: Option<usize>) -> String {
    x.map_or_else(|| "?".into(), |n| n.to_string())
}

/// `xcav topics`.
pub fn topics(a: TopicsArgs) -> Result<()> {
    let domain = a.domain.resolve()?;
    let topics = introspect::topics(&domain)?;
    if a.json {
        for t in &topics {
            println!(
                "{}",
                serde_json::json!({
                    "topic": t.name, "pattern": t.pattern, "type": t.type_name,
                    "payload_size": t.payload_size, "publishers": t.publishers,
                    "subscribers": t.subscribers,
                })
            );
        }
        return Ok(());
    }
    println!(
        "domain {}: {} services (event services: notifiers / listeners)",
        domain.name(),
        topics.len()
    );
    println!(
        "{:<34} {:<22} {:>6} {:>5} {:>5}",
        "topic", "type", "bytes", "pubs", "subs"
    );
    for t in &topics {
        let ty = if t.pattern == "event" {
            "(event)"
        } else {
            t.type_name.as_str()
        };
        println!(
            "{:<34} {:<22} {:>6} {:>5} {:>5}",
            t.name,
            ty,
            if t.payload_size > 0 {
                t.payload_size.to_string()
            } else {
                String::new()
            },
            count(t.publishers),
            count(t.subscribers)
        );
    }
    Ok(())
}

/// The contract's description of `topic`, once it exists in `domain`.
fn running_topic(domain: &Domain, topic: &str) -> Result<ServiceSpec> {
    let Some(spec) = services().into_iter().find(|s| s.name == topic) else {
        let names: Vec<String> = services().into_iter().map(|s| s.name).collect();
        bail!(
            "`{topic}` is not a topic of the contract (topics: {})",
            names.join(", ")
        );
    };
    let listed: Vec<TopicInfo> = introspect::topics(domain)?;
    if !listed.iter().any(|t| t.name == topic) {
        bail!(
            "`{topic}` does not exist in domain {} (is the stack running? see `xcav domains`)",
            domain.name()
        );
    }
    Ok(spec)
}

/// `xcav echo`: every message as one JSON line, as the recorder writes it.
pub fn echo(a: EchoArgs) -> Result<()> {
    let domain = a.domain.resolve()?;
    let spec = running_topic(&domain, &a.topic)?;
    struct Echo<'a> {
        a: &'a EchoArgs,
        domain: &'a Domain,
        spec: &'a ServiceSpec,
    }
    impl ForMessage for Echo<'_> {
        type Output = Result<u64>;
        fn run<T: Message>(self) -> Result<u64> {
            let rt = Runtime::new(self.domain, "xcav-echo")?;
            let mut sub = rt.subscriber::<T>(&self.spec.name, self.spec.qos, 256)?;
            let timeout = Duration::from_secs_f64(self.a.timeout);
            let mut n = 0u64;
            while self.a.count.is_none_or(|c| n < c) {
                let Some(msg) = sub.recv_timeout(timeout)? else {
                    break;
                };
                println!(
                    "{}",
                    serde_json::to_string(&msg).context("encoding a message")?
                );
                n += 1;
            }
            Ok(n)
        }
    }
    let n = shm_types::for_message(
        spec.payload,
        Echo {
            a: &a,
            domain: &domain,
            spec: &spec,
        },
    )
    .with_context(|| format!("no message type {} in this build", spec.payload))??;
    if n == 0 {
        bail!("no message on `{}` within {} s", a.topic, a.timeout);
    }
    Ok(())
}

/// `xcav hz`: the publish rate of a topic, from the messages' publish stamps.
pub fn hz(a: HzArgs) -> Result<()> {
    let domain = a.domain.resolve()?;
    let spec = running_topic(&domain, &a.topic)?;
    struct Stamps<'a> {
        domain: &'a Domain,
        spec: &'a ServiceSpec,
        duration: Duration,
    }
    impl ForMessage for Stamps<'_> {
        type Output = Result<Vec<u64>>;
        fn run<T: Message>(self) -> Result<Vec<u64>> {
            let rt = Runtime::new(self.domain, "xcav-hz")?;
            let mut sub = rt.subscriber::<T>(&self.spec.name, self.spec.qos, 256)?;
            // The history sample is old: measure only what is published from now on.
            let _ = sub.latest()?;
            let end = Instant::now() + self.duration;
            let mut stamps = Vec::new();
            while Instant::now() < end && !rt.shutdown().requested() {
                let left = end.saturating_duration_since(Instant::now());
                if let Some(m) = sub.recv_timeout(left.min(Duration::from_millis(100)))? {
                    stamps.push(m.header().t_pub_ns);
                }
            }
            Ok(stamps)
        }
    }
    let stamps = shm_types::for_message(
        spec.payload,
        Stamps {
            domain: &domain,
            spec: &spec,
            duration: Duration::from_secs_f64(a.duration),
        },
    )
    .with_context(|| format!("no message type {} in this build", spec.payload))??;
    if stamps.len() < 2 {
        bail!(
            "{} messages on `{}` in {} s: no rate",
            stamps.len(),
            a.topic,
            a.duration
        );
    }
    let gaps: Vec<f64> = stamps
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]) as f64 * 1e-9)
        .collect();
    let span = gaps.iter().sum::<f64>();
    let mean = span / gaps.len() as f64;
    let sd = (gaps.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / gaps.len() as f64).sqrt();
    let (min, max) = gaps.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), g| {
        (lo.min(*g), hi.max(*g))
    });
    println!(
        "{}: average rate {:.2} Hz over {} messages\n  interval min {:.3} ms, max {:.3} ms, std dev {:.3} ms",
        a.topic,
        1.0 / mean,
        stamps.len(),
        1e3 * min,
        1e3 * max,
        1e3 * sd
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    enum Cli {
        Echo(EchoArgs),
        Hz(HzArgs),
    }

    fn parse(args: &[&str]) -> Result<Cli, String> {
        Cli::try_parse_from(std::iter::once("xcav").chain(args.iter().copied()))
            .map_err(|e| e.to_string())
    }

    /// `--timeout inf` and `--duration 1e300` once panicked in `Duration::from_secs_f64`.
    #[test]
    fn non_finite_or_huge_seconds_are_refused_naming_the_flag_and_range() {
        for (cmd, flag, range) in [
            ("echo", "--timeout", "[0.01, 86400]"),
            ("hz", "--duration", "[0.1, 86400]"),
        ] {
            for v in ["inf", "-inf", "nan", "1e300", "86401", "0", "-1", "x"] {
                let arg = format!("{flag}={v}");
                let e = match parse(&[cmd, "xcav/plant/state", &arg]) {
                    Ok(_) => panic!("{cmd} {flag} {v} accepted"),
                    Err(e) => e,
                };
                assert!(e.contains(flag), "{e}");
                assert!(e.contains(range) || e.contains("not a number"), "{e}");
            }
            let ok = parse(&[cmd, "xcav/plant/state", flag, "86400"]).expect("a day");
            let secs = match ok {
                Cli::Echo(a) => a.timeout,
                Cli::Hz(a) => a.duration,
            };
            assert!(Instant::now()
                .checked_add(Duration::from_secs_f64(secs))
                .is_some());
        }
        assert!(matches!(
            parse(&["echo", "t"]),
            Ok(Cli::Echo(EchoArgs { timeout: 5.0, .. }))
        ));
    }
}
