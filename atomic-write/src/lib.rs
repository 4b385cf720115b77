//! One way to write a whole file: to a hidden sibling, synced, then renamed over the path.
//!
//! Readers (and a crash at any instant) see either the previous file or the complete new one,
//! never a half-written file; a failed write removes its sibling. Every output of the project
//! that is written whole (models, reports, figures) goes through [`write_atomically`]; streamed
//! recordings have their own `.part` mechanism in the recorder.

#![warn(missing_docs)]

use std::io::Write;
use std::path::{Path, PathBuf};

/// The sibling `bytes` go to first: `.<name>.<pid>.tmp` in the same folder (so the rename
/// stays on one file system, and two processes writing one path never share a sibling).
fn sibling(path: &Path) -> std::io::Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{} has no file name", path.display()),
        )
    })?;
    Ok(path.with_file_name(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    )))
}

/// Writes `bytes` to `path` atomically: sibling, `fsync`, rename, then `fsync` of the folder
/// (so the rename itself survives a power cut). On error the sibling is removed and `path` is
/// as it was.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = sibling(path)?;
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    // Best effort: some file systems refuse to sync a directory; the file itself is synced.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("atomic-write-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn replaces_the_file_and_leaves_nothing_beside_it() {
        let d = dir("replace");
        let p = d.join("f.json");
        write_atomically(&p, b"one").unwrap();
        write_atomically(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn a_failed_write_names_nothing_new_and_keeps_the_old_file() {
        let d = dir("fail");
        let e = write_atomically(&d.join("missing/x.json"), b"x").unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::NotFound);
        // A folder in the way of the rename: the old content stays, the sibling goes.
        let p = d.join("taken");
        std::fs::create_dir(&p).unwrap();
        std::fs::write(p.join("inside"), b"old").unwrap();
        assert!(write_atomically(&p, b"new").is_err());
        assert_eq!(std::fs::read(p.join("inside")).unwrap(), b"old");
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            1,
            "the sibling is removed"
        );
        assert!(
            write_atomically(Path::new("/"), b"x").is_err(),
            "no file name"
        );
        std::fs::remove_dir_all(d).unwrap();
    }
}
