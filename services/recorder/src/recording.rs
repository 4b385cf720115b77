//! Reading an xcav MCAP recording back into typed messages.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use shm_types::*;

/// Errors while reading a recording; each names the file and, where known, the topic.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a valid MCAP file.
    #[error("{path}: not a valid MCAP recording: {reason}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the MCAP reader reported.
        reason: String,
    },
    /// A message did not decode as its contract type.
    #[error("{path}: topic `{topic}`, message {index}: {reason}")]
    Message {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message within its topic.
        index: usize,
        /// What the JSON decoder reported.
        reason: String,
    },
}

/// All messages of a recording, per topic, in recording order.
#[derive(Debug, Default, Clone)]
pub struct Recording {
    /// `xcav/plant/state`.
    pub states: Vec<PlantState>,
    /// `xcav/plant/truth`.
    pub truths: Vec<PlantTruth>,
    /// `xcav/plan/setpoint`.
    pub setpoints: Vec<Setpoint>,
    /// `xcav/ctrl/<cylinder>/command`, indexed by cylinder.
    pub commands: [Vec<Command>; N_CYLINDERS],
    /// `xcav/learn/<cylinder>/weights`, indexed by cylinder.
    pub weights: [Vec<Weights>; N_CYLINDERS],
    /// `xcav/sys/done`.
    pub acks: Vec<TickDone>,
    /// `xcav/sys/status`.
    pub statuses: Vec<Status>,
    /// `xcav/sys/control`: the launcher's run start and stop.
    pub controls: Vec<RunControl>,
    /// `xcav/operator`: the operator's enable heartbeats and emergency stop.
    pub operators: Vec<Operator>,
    /// Number of messages per topic.
    pub counts: BTreeMap<String, usize>,
    /// Samples the recorder lost per topic (from the `xcav.drops` metadata); `None` when the
    /// file has none (a recorder that did not finish, or another writer).
    pub drops: Option<BTreeMap<String, u64>>,
    /// Set when the recorder stopped recording before the run ended (the `xcav.truncated`
    /// metadata: `record.max_bytes`, a full disk): the stack ran on, the file holds its
    /// beginning.
    pub truncated: Option<Truncation>,
    /// Set when the recording was recovered from the `.part` a stopped recorder left (the
    /// `xcav.recovered` metadata).
    pub recovered: Option<Recovery>,
}

/// Where a recording was cut short.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Truncation {
    /// Why.
    pub reason: TruncationReason,
    /// Messages not recorded.
    pub left_out: u64,
    /// Log time of the first message left out [ns].
    pub at_log_time_ns: u64,
}

/// Why a recording was cut short.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TruncationReason {
    /// `record.max_bytes` [bytes] was reached.
    SizeLimit {
        /// The limit [bytes].
        max_bytes: u64,
    },
    /// The disk was full.
    DiskFull,
    /// Writing failed otherwise (the error).
    WriteError(String),
}

impl std::fmt::Display for TruncationReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::SizeLimit { max_bytes } => write!(f, "record.max_bytes = {max_bytes} bytes"),
            Self::DiskFull => write!(f, "a full disk"),
            Self::WriteError(e) => write!(f, "a write error ({e})"),
        }
    }
}

/// How a recording was recovered.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recovery {
    /// What recovered it (`xcav recover`, the launcher, the next recorder).
    pub by: String,
    /// Bytes of an incomplete chunk left out.
    pub dropped_bytes: u64,
}

/// A missing recording whose `.part` exists is named as such.
fn with_part_hint(path: &Path, e: std::io::Error) -> std::io::Error {
    let part = crate::part::part_path(path);
    if e.kind() == std::io::ErrorKind::NotFound && part.exists() {
        let live = crate::part::in_use(path).unwrap_or(false);
        let what = if live {
            "a live run is recording it"
        } else {
            "left unfinished by a stopped recorder: `xcav recover` finishes it"
        };
        std::io::Error::new(e.kind(), format!("{e}; {} exists ({what})", part.display()))
    } else {
        e
    }
}

impl Recording {
    /// Reads a whole recording.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
            path: path.into(),
            source: with_part_hint(path, source),
        })?;
        let mcap_err = |e: mcap::McapError| RecordingError::Mcap {
            path: path.into(),
            reason: e.to_string(),
        };
        let mut rec = Recording::default();
        let notes = check_records(&bytes).map_err(|reason| RecordingError::Mcap {
            path: path.into(),
            reason: if bytes.ends_with(mcap::MAGIC) {
                reason
            } else {
                format!(
                    "{reason}; it does not end like a finished recording (a recorder that was \
                     killed, or is still writing, leaves `<file>.part`: `xcav recover` finishes it)"
                )
            },
        })?;
        let stream = mcap::MessageStream::new(&bytes).map_err(mcap_err)?;
        for msg in stream {
            let msg = msg.map_err(mcap_err)?;
            let topic = msg.channel.topic.clone();
            let index = *rec.counts.get(&topic).unwrap_or(&0);
            rec.counts.insert(topic.clone(), index + 1);
            let data = &msg.data[..];
            let de_err = |e: serde_json::Error| RecordingError::Message {
                path: path.into(),
                topic: topic.clone(),
                index,
                reason: e.to_string(),
            };
            match topic.as_str() {
                PLANT_STATE => rec
                    .states
                    .push(serde_json::from_slice(data).map_err(de_err)?),
                PLANT_TRUTH => rec
                    .truths
                    .push(serde_json::from_slice(data).map_err(de_err)?),
                SETPOINT => rec
                    .setpoints
                    .push(serde_json::from_slice(data).map_err(de_err)?),
                TICK_DONE => rec.acks.push(serde_json::from_slice(data).map_err(de_err)?),
                STATUS => rec
                    .statuses
                    .push(serde_json::from_slice(data).map_err(de_err)?),
                RUN_CONTROL => rec
                    .controls
                    .push(serde_json::from_slice(data).map_err(de_err)?),
                OPERATOR => rec
                    .operators
                    .push(serde_json::from_slice(data).map_err(de_err)?),
                t => {
                    for c in 0..N_CYLINDERS {
                        if t == command_service(c) {
                            rec.commands[c].push(serde_json::from_slice(data).map_err(de_err)?);
                        } else if t == weights_service(c) {
                            rec.weights[c].push(serde_json::from_slice(data).map_err(de_err)?);
                        }
                    }
                }
            }
        }
        // The notes are read from the data section, so a sealed recording (no summary) has
        // them too.
        for meta in notes {
            let count = |k: &str| -> Result<u64, RecordingError> {
                let v = meta.metadata.get(k).map_or("", String::as_str);
                v.parse().map_err(|_| RecordingError::Message {
                    path: path.into(),
                    topic: format!("metadata {}", meta.name),
                    index: 0,
                    reason: format!("`{k}` = `{v}` is not a count"),
                })
            };
            match meta.name.as_str() {
                "xcav.truncated" => {
                    let reason = match meta.metadata.get("reason").map(String::as_str) {
                        Some("record.max_bytes") => TruncationReason::SizeLimit {
                            max_bytes: count("max_bytes")?,
                        },
                        Some("disk full") => TruncationReason::DiskFull,
                        Some(other) => TruncationReason::WriteError(other.to_string()),
                        None => {
                            return Err(RecordingError::Message {
                                path: path.into(),
                                topic: "metadata xcav.truncated".into(),
                                index: 0,
                                reason: "no `reason`".into(),
                            })
                        }
                    };
                    rec.truncated = Some(Truncation {
                        reason,
                        left_out: count("left_out")?,
                        at_log_time_ns: count("at_log_time_ns")?,
                    });
                }
                "xcav.recovered" => {
                    rec.recovered = Some(Recovery {
                        by: meta.metadata.get("by").cloned().unwrap_or_default(),
                        dropped_bytes: count("dropped_bytes")?,
                    });
                }
                "xcav.drops" => {
                    let mut drops = BTreeMap::new();
                    for (k, v) in &meta.metadata {
                        let n = v.parse().map_err(|_| RecordingError::Message {
                            path: path.into(),
                            topic: "metadata xcav.drops".into(),
                            index: 0,
                            reason: format!("`{k}` = `{v}` is not a count"),
                        })?;
                        drops.insert(k.clone(), n);
                    }
                    rec.drops = Some(drops);
                }
                _ => {}
            }
        }
        Ok(rec)
    }

    /// The part of the recording whose messages belong to the plant ticks in `ticks` (header
    /// tick); counts, drops and truncation are the whole file's.
    pub fn window(&self, ticks: std::ops::Range<u64>) -> Recording {
        fn keep<T: Message>(v: &[T], ticks: &std::ops::Range<u64>) -> Vec<T> {
            v.iter()
                .filter(|m| ticks.contains(&m.header().tick))
                .copied()
                .collect()
        }
        Recording {
            states: keep(&self.states, &ticks),
            truths: keep(&self.truths, &ticks),
            setpoints: keep(&self.setpoints, &ticks),
            commands: std::array::from_fn(|c| keep(&self.commands[c], &ticks)),
            weights: std::array::from_fn(|c| keep(&self.weights[c], &ticks)),
            acks: keep(&self.acks, &ticks),
            statuses: self.statuses.clone(),
            controls: self.controls.clone(),
            operators: self.operators.clone(),
            counts: self.counts.clone(),
            drops: self.drops.clone(),
            truncated: self.truncated.clone(),
            recovered: self.recovered.clone(),
        }
    }

    /// Total samples the recorder lost; `None` when the recording does not say.
    pub fn total_drops(&self) -> Option<u64> {
        self.drops.as_ref().map(|d| d.values().sum())
    }
}

/// Largest uncompressed chunk accepted (the recorder writes at most 768 KiB).
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Checks every record before `mcap` reads the file, and returns its metadata records.
/// Chunks: mcap 0.26 allocates whatever length a record inside a compressed chunk claims, so
/// one corrupt byte aborted the process ("memory allocation of … bytes failed") instead of
/// giving an error.
fn check_records(bytes: &[u8]) -> Result<Vec<mcap::records::Metadata>, String> {
    let mut notes = Vec::new();
    for record in mcap::read::LinearReader::new(bytes).map_err(|e| e.to_string())? {
        match record.map_err(|e| e.to_string())? {
            mcap::records::Record::Chunk { header, data } => {
                check_chunk(&header, &data)?;
            }
            mcap::records::Record::Metadata(m) => notes.push(m),
            _ => {}
        }
    }
    Ok(notes)
}

/// A chunk's records, once checked: its uncompressed size is plausible, its data decompress
/// to exactly that size with the CRC it names (unless 0), and every record inside fits in it.
pub(crate) fn check_chunk(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
) -> Result<Vec<u8>, String> {
    let claimed = header.uncompressed_size;
    let plausible = (data.len() as u64).saturating_mul(1000).max(1 << 20);
    if claimed > MAX_CHUNK_BYTES.min(plausible) {
        return Err(format!(
            "a chunk claims {claimed} uncompressed bytes from {} compressed",
            data.len()
        ));
    }
    let content = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, claimed as usize)
            .map_err(|e| format!("a zstd chunk does not decompress: {e}"))?,
        other => return Err(format!("chunk compression `{other}` is not supported")),
    };
    if content.len() as u64 != claimed {
        return Err(format!(
            "a chunk decompresses to {} bytes, its header says {claimed}",
            content.len()
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&content) != header.uncompressed_crc {
        return Err("a chunk's CRC does not match its content".into());
    }
    // Records: opcode (1 byte), length (8 bytes, little endian), body.
    let mut at = 0usize;
    while at < content.len() {
        let head = content
            .get(at..at + 9)
            .ok_or("a chunk ends inside a record header")?;
        let len = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        let end = (at as u64 + 9).saturating_add(len);
        if end > content.len() as u64 {
            return Err(format!(
                "a record in a chunk claims {len} bytes, {} are left",
                content.len() - at - 9
            ));
        }
        at = end as usize;
    }
    Ok(content)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(path: &Path, drops: Option<&[(&str, &str)]>) {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
        if let Some(d) = drops {
            w.write_metadata(&mcap::records::Metadata {
                name: "xcav.drops".into(),
                metadata: d
                    .iter()
                    .map(|(k, v)| (k.to_string(), v.to_string()))
                    .collect(),
            })
            .unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn drops_are_unknown_without_their_metadata_and_bad_counts_are_errors() {
        let dir = std::env::temp_dir().join(format!("xcav-rec-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let none = dir.join("none.mcap");
        write(&none, None);
        assert_eq!(Recording::open(&none).unwrap().total_drops(), None);
        let some = dir.join("some.mcap");
        write(
            &some,
            Some(&[("xcav/plant/state", "0"), ("xcav/sys/done", "3")]),
        );
        assert_eq!(Recording::open(&some).unwrap().total_drops(), Some(3));
        let bad = dir.join("bad.mcap");
        write(&bad, Some(&[("xcav/plant/state", "many")]));
        let e = Recording::open(&bad).unwrap_err().to_string();
        assert!(e.contains("xcav.drops") && e.contains("many"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
