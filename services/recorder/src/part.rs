//! A recording's life on disk. It is written as `<out>.part`, which the writing process holds
//! an advisory lock on (`flock`), so a second run cannot write the same recording. Room for its
//! end is kept allocated beyond the last complete chunk, so a full disk still lets it be
//! *sealed*: cut after the last complete record and ended with notes (MCAP metadata), a data
//! end and a footer without summary — a valid MCAP file that readers read linearly. A `.part`
//! left by a killed recorder is *recovered* the same way. Either is then *installed* under its
//! name; a finished recording already there is kept under the next free `<stem>.<n>.<ext>`.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::os::unix::fs::{FileExt, MetadataExt};
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};

/// MCAP opcodes this module reads or writes.
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const MESSAGE: u8 = 0x05;
    pub const METADATA: u8 = 0x0C;
    pub const DATA_END: u8 = 0x0F;
}

/// Bytes kept allocated beyond the last complete chunk for the seal (notes, data end, footer);
/// the notes the recorder writes take under 2 KiB.
pub(crate) const SEAL_RESERVE: u64 = 16 << 10;

/// Errors of locking, recovering and installing a recording; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum PartError {
    /// Another live process writes this recording.
    #[error(
        "{path} is being recorded by a live run (its recorder holds the lock on {part}); record \
         elsewhere (--record) or wait for that run to end"
    )]
    InUse {
        /// The recording.
        path: PathBuf,
        /// Its `.part` file.
        part: PathBuf,
    },
    /// A file operation failed.
    #[error("{what} {path}: {source}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The `.part` file is not an MCAP recording at all.
    #[error(
        "{path}: not an MCAP recording ({reason}); nothing recovered, the file is left as it is"
    )]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The `.part` ends before the end of its MCAP header: nothing was recorded.
    #[error("{part} holds nothing recorded (it ends inside the MCAP header); it was emptied")]
    NothingRecorded {
        /// The `.part` file.
        part: PathBuf,
    },
    /// There is no unfinished recording to recover.
    #[error("{path}: no unfinished recording ({part} does not exist)")]
    NothingToRecover {
        /// The recording asked for.
        path: PathBuf,
        /// The `.part` file looked for.
        part: PathBuf,
    },
}

fn io_err(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> PartError {
    let path = path.to_path_buf();
    move |source| PartError::Io { what, path, source }
}

/// `<out>.part`.
pub fn part_path(out: &Path) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(".part");
    PathBuf::from(s)
}

/// The recording a path names: `x.mcap.part` and `x.mcap` both name `x.mcap`.
pub fn recording_path(path: &Path) -> PathBuf {
    match path.to_str().and_then(|s| s.strip_suffix(".part")) {
        Some(out) => PathBuf::from(out),
        None => path.to_path_buf(),
    }
}

/// A locked `<out>.part` (the lock goes with the last handle of the file).
pub(crate) struct PartFile {
    pub file: File,
    pub path: PathBuf,
}

/// `flock(LOCK_EX | LOCK_NB)`: `Ok(false)` when another open file holds a lock.
fn try_lock(file: &File) -> std::io::Result<bool> {
    // SAFETY: flock on a file descriptor we own.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

impl PartFile {
    /// Opens `<out>.part` (created if missing, never truncated) and locks it.
    pub fn lock(out: &Path) -> Result<PartFile, PartError> {
        let part = part_path(out);
        loop {
            let file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&part)
                .map_err(io_err("opening", &part))?;
            if !try_lock(&file).map_err(io_err("locking", &part))? {
                return Err(PartError::InUse {
                    path: out.into(),
                    part,
                });
            }
            // Between the open and the lock a finishing recorder may have renamed the file
            // away: then the lock is on the wrong file, and the one at the path is tried anew.
            let held = file.metadata().map_err(io_err("reading", &part))?;
            let at_path = std::fs::metadata(&part).ok();
            if at_path.is_some_and(|m| (m.dev(), m.ino()) == (held.dev(), held.ino())) {
                return Ok(PartFile { file, path: part });
            }
        }
    }

    pub fn len(&self) -> Result<u64, PartError> {
        Ok(self
            .file
            .metadata()
            .map_err(io_err("reading", &self.path))?
            .len())
    }
}

/// Whether a live process holds the lock on `<out>.part` (is recording `out`).
pub fn in_use(out: &Path) -> Result<bool, PartError> {
    let part = part_path(out);
    let file = match File::open(&part) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(io_err("opening", &part)(e)),
    };
    Ok(!try_lock(&file).map_err(io_err("locking", &part))?)
}

/// What reserving room found.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Reserve {
    Done,
    /// The disk is full.
    Full,
    /// The file system cannot preallocate (no guarantee for a full disk).
    Unsupported,
}

/// Allocates [`SEAL_RESERVE`] bytes from `at` without growing the file.
pub(crate) fn reserve(file: &File, at: u64) -> std::io::Result<Reserve> {
    // SAFETY: fallocate on a file descriptor we own; KEEP_SIZE leaves the size alone.
    let r = unsafe {
        libc::fallocate(
            file.as_raw_fd(),
            libc::FALLOC_FL_KEEP_SIZE,
            at as libc::off_t,
            SEAL_RESERVE as libc::off_t,
        )
    };
    if r == 0 {
        return Ok(Reserve::Done);
    }
    let e = std::io::Error::last_os_error();
    match e.raw_os_error() {
        Some(libc::ENOSPC) | Some(libc::EDQUOT) => Ok(Reserve::Full),
        Some(libc::EOPNOTSUPP) => Ok(Reserve::Unsupported),
        _ => Err(e),
    }
}

fn push_record(out: &mut Vec<u8>, op: u8, body: &[u8]) {
    out.push(op);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

fn push_string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// The bytes of a seal: the notes as metadata records, a data end, a footer saying "no
/// summary", the closing magic.
fn seal_bytes(notes: &[mcap::records::Metadata]) -> Vec<u8> {
    let mut tail = Vec::new();
    for m in notes {
        let mut body = Vec::new();
        push_string(&mut body, &m.name);
        let mut map = Vec::new();
        for (k, v) in &m.metadata {
            push_string(&mut map, k);
            push_string(&mut map, v);
        }
        body.extend_from_slice(&(map.len() as u32).to_le_bytes());
        body.extend_from_slice(&map);
        push_record(&mut tail, op::METADATA, &body);
    }
    // Data section CRC 0: "not available".
    push_record(&mut tail, op::DATA_END, &0u32.to_le_bytes());
    // summary_start 0 (no summary section), summary_offset_start 0, summary_crc 0.
    push_record(&mut tail, op::FOOTER, &[0u8; 20]);
    tail.extend_from_slice(mcap::MAGIC);
    tail
}

/// Seals the recording in `file` at byte `cut` (the end of its last complete record): the
/// notes, data end and footer overwrite what follows, then the file ends. Returns its length.
pub(crate) fn seal(
    file: &File,
    cut: u64,
    notes: &[mcap::records::Metadata],
) -> std::io::Result<u64> {
    let tail = seal_bytes(notes);
    file.write_all_at(&tail, cut)?;
    let len = cut + tail.len() as u64;
    // Also frees the blocks reserved beyond the end.
    file.set_len(len)?;
    Ok(len)
}

/// What a linear read of a recording found.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub(crate) struct Scan {
    /// End of the last complete, valid record of the data section (0: not even a header).
    pub valid_end: u64,
    /// Messages in the complete chunks.
    pub messages: u64,
    /// Largest message log time in them [ns].
    pub end_log_time: u64,
    /// The file already ends with a data end, footer and magic.
    pub finished: bool,
}

/// Reads the records of a (possibly unfinished) recording until the first one that is
/// incomplete or invalid. Err only when the bytes are not an MCAP file at all.
pub(crate) fn scan(bytes: &[u8]) -> Result<Scan, String> {
    let magic = mcap::MAGIC;
    let head = &bytes[..bytes.len().min(magic.len())];
    if head != &magic[..head.len()] {
        return Err("it does not start with the MCAP magic".into());
    }
    let mut s = Scan::default();
    let mut at = magic.len();
    let mut first = true;
    while let Some(frame) = bytes.get(at..at + 9) {
        let opcode = frame[0];
        let len = u64::from_le_bytes(frame[1..9].try_into().expect("8 bytes"));
        let Some(end) = (at as u64 + 9)
            .checked_add(len)
            .filter(|e| *e <= bytes.len() as u64)
        else {
            break; // incomplete: the writer was stopped inside it
        };
        let body = &bytes[at + 9..end as usize];
        if first != (opcode == op::HEADER) {
            break;
        }
        first = false;
        if opcode == op::DATA_END {
            s.finished = bytes.ends_with(magic);
            break;
        }
        let Ok(record) = mcap::parse_record(opcode, body) else {
            break;
        };
        match record {
            mcap::records::Record::Chunk { header, data } => {
                let Ok(content) = crate::recording::check_chunk(&header, &data) else {
                    break;
                };
                s.messages += count_messages(&content);
                s.end_log_time = s.end_log_time.max(header.message_end_time);
            }
            mcap::records::Record::Footer(_) => break,
            _ => {}
        }
        s.valid_end = end;
        at = end as usize;
    }
    Ok(s)
}

/// Message records among the records of a chunk (already checked to frame exactly).
fn count_messages(content: &[u8]) -> u64 {
    let (mut at, mut n) = (0usize, 0);
    while let Some(frame) = content.get(at..at + 9) {
        n += u64::from(frame[0] == op::MESSAGE);
        at += 9 + u64::from_le_bytes(frame[1..9].try_into().expect("8 bytes")) as usize;
    }
    n
}

/// `<dir>/<stem>.<n>.<ext>` for the first `n` above every one already there.
fn aside_candidates(out: &Path) -> impl Iterator<Item = PathBuf> + '_ {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = out.extension().map(|e| format!(".{}", e.to_string_lossy()));
    let ext = ext.unwrap_or_default();
    let dir = out.parent().filter(|p| !p.as_os_str().is_empty());
    let dir = dir.unwrap_or(Path::new(".")).to_path_buf();
    let taken = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n = name.strip_prefix(&format!("{stem}."))?.strip_suffix(&ext)?;
            n.parse::<u64>().ok()
        })
        .max()
        .unwrap_or(0);
    (taken + 1..).map(move |n| dir.join(format!("{stem}.{n}{ext}")))
}

/// Renames the finished `part` to `out`. A recording already at `out` is first linked to the
/// next free `<stem>.<n>.<ext>` (returned), so it is never replaced and `out` never missing.
pub(crate) fn install(part: &Path, out: &Path) -> Result<Option<PathBuf>, PartError> {
    let kept = if std::fs::symlink_metadata(out).is_ok() {
        let mut kept = None;
        for aside in aside_candidates(out).take(1000) {
            match std::fs::hard_link(out, &aside) {
                Ok(()) => {
                    kept = Some(aside);
                    break;
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(io_err("keeping aside the older recording", out)(e)),
            }
        }
        if kept.is_none() {
            return Err(PartError::Io {
                what: "finding a free name beside",
                path: out.into(),
                source: std::io::ErrorKind::AlreadyExists.into(),
            });
        }
        kept
    } else {
        None
    };
    std::fs::rename(part, out).map_err(io_err("installing the recording as", out))?;
    Ok(kept)
}

/// What a recovery did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    /// The recording now at its name.
    pub path: PathBuf,
    /// Messages it holds.
    pub messages: u64,
    /// Largest log time among them [ns] (0: none).
    pub end_log_time: u64,
    /// Bytes of the incomplete tail left out.
    pub dropped_bytes: u64,
    /// Where a finished recording that was at `path` is now.
    pub kept_aside: Option<PathBuf>,
}

impl std::fmt::Display for Recovered {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "recovered {}: {} messages; {} bytes of an incomplete chunk left out",
            self.path.display(),
            self.messages,
            self.dropped_bytes
        )?;
        if let Some(k) = &self.kept_aside {
            write!(f, "; the recording that was there is now {}", k.display())?;
        }
        Ok(())
    }
}

/// Recovers the unfinished recording `path` names (`x.mcap` or `x.mcap.part`): seals its
/// `.part` after the last complete record and installs it as `x.mcap`. Refused while a live
/// recorder holds the `.part`.
pub fn recover(path: &Path) -> Result<Recovered, PartError> {
    let out = recording_path(path);
    let part = part_path(&out);
    if !part.exists() {
        return Err(PartError::NothingToRecover { path: out, part });
    }
    let locked = PartFile::lock(&out)?;
    recover_locked(locked, &out, "xcav recover")?.ok_or(PartError::NothingRecorded { part })
}

/// [`recover`] of a `.part` already locked; `by` goes into the `xcav.recovered` note. A file
/// that ends before the end of its MCAP header holds nothing recorded: it is emptied, and
/// `None` returned.
pub(crate) fn recover_locked(
    locked: PartFile,
    out: &Path,
    by: &str,
) -> Result<Option<Recovered>, PartError> {
    let path = &locked.path;
    let bytes = std::fs::read(path).map_err(io_err("reading", path))?;
    let s = scan(&bytes).map_err(|reason| PartError::NotMcap {
        path: path.clone(),
        reason,
    })?;
    if s.valid_end == 0 {
        locked.file.set_len(0).map_err(io_err("emptying", path))?;
        return Ok(None);
    }
    let dropped = if s.finished {
        0
    } else {
        let dropped = bytes.len() as u64 - s.valid_end;
        let note = mcap::records::Metadata {
            name: "xcav.recovered".into(),
            metadata: BTreeMap::from([
                ("by".to_string(), by.to_string()),
                ("dropped_bytes".to_string(), dropped.to_string()),
            ]),
        };
        seal(&locked.file, s.valid_end, &[note]).map_err(io_err("sealing", path))?;
        dropped
    };
    let kept_aside = install(path, out)?;
    Ok(Some(Recovered {
        path: out.into(),
        messages: s.messages,
        end_log_time: s.end_log_time,
        dropped_bytes: dropped,
        kept_aside,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("xcav-part-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_locked_part_is_refused_and_free_again_once_closed() {
        let d = dir("lock");
        let out = d.join("run.mcap");
        let held = PartFile::lock(&out).unwrap();
        assert!(in_use(&out).unwrap());
        let e = PartFile::lock(&out).err().expect("refused while held");
        let text = e.to_string();
        assert!(
            text.contains("run.mcap is being recorded") && text.contains("run.mcap.part"),
            "{text}"
        );
        drop(held);
        assert!(!in_use(&out).unwrap());
        assert!(PartFile::lock(&out).is_ok());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn installing_keeps_an_older_recording_under_the_next_number() {
        let d = dir("install");
        let out = d.join("run.mcap");
        for (i, text) in ["one", "two", "three"].iter().enumerate() {
            std::fs::write(part_path(&out), text).unwrap();
            let kept = install(&part_path(&out), &out).unwrap();
            let want = (i > 0).then(|| d.join(format!("run.{i}.mcap")));
            assert_eq!(kept, want);
        }
        let read = |n: &str| std::fs::read_to_string(d.join(n)).unwrap();
        assert_eq!(read("run.mcap"), "three");
        assert_eq!(read("run.1.mcap"), "one");
        assert_eq!(read("run.2.mcap"), "two");
        assert!(!part_path(&out).exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_foreign_file_is_not_recovered_and_stays_as_it_is() {
        let d = dir("foreign");
        let out = d.join("run.mcap");
        std::fs::write(part_path(&out), b"not a recording at all").unwrap();
        let e = recover(&out).unwrap_err().to_string();
        assert!(
            e.contains("run.mcap.part") && e.contains("not an MCAP"),
            "{e}"
        );
        assert_eq!(
            std::fs::read(part_path(&out)).unwrap(),
            b"not a recording at all"
        );
        let e = recover(&d.join("none.mcap")).unwrap_err().to_string();
        assert!(e.contains("none.mcap.part does not exist"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
