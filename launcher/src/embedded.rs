//! The defaults compiled into the binary: the stacks, the machine files and the golden-sample
//! models, so that an installed `xcav run` works in any directory.
//!
//! The processes of a stack read their machine file and models from disk, so the first run
//! writes the defaults once into a cache folder named by their content hash
//! (`$XDG_CACHE_HOME/xcav/`, else `~/.cache/xcav/`, else the temp dir), in the repository's
//! layout. An embedded stack reads from there and writes (recordings, checkpoints) as if the
//! current directory were a checkout: to `./runs/`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use xcav_stack::Stack;

/// One embedded file: its path in the repository and its contents.
struct Asset {
    path: &'static str,
    bytes: &'static [u8],
}

macro_rules! asset {
    ($path:literal) => {
        Asset {
            path: $path,
            bytes: include_bytes!(concat!("../../", $path)),
        }
    };
}

const ASSETS: &[Asset] = &[
    asset!("configs/leveling.toml"),
    asset!("configs/collect.toml"),
    asset!("configs/evaluate.toml"),
    asset!("configs/machines/xcav11.toml"),
    asset!("configs/machines/xcav11.sim.toml"),
    asset!("configs/machines/xcav12.toml"),
    asset!("configs/machines/xcav12.sim.toml"),
    asset!("configs/machines/xcav14.toml"),
    asset!("configs/machines/xcav14.sim.toml"),
    asset!("configs/machines/xcav11-aged.sim.toml"),
    asset!("models/golden/boom.json"),
    asset!("models/golden/arm.json"),
    asset!("models/golden/bucket.json"),
];

/// The embedded stacks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmbeddedStack {
    /// `configs/leveling.toml`, the default of `xcav run`.
    Leveling,
    /// `configs/collect.toml`, the default of `xcav collect`.
    Collect,
}

impl EmbeddedStack {
    fn path(self) -> &'static str {
        match self {
            EmbeddedStack::Leveling => "configs/leveling.toml",
            EmbeddedStack::Collect => "configs/collect.toml",
        }
    }

    /// How messages name it.
    pub fn name(self) -> String {
        format!("embedded {}", self.path())
    }

    /// The stack, its inputs from the defaults folder, its outputs below the current directory.
    pub fn load(self) -> Result<Stack> {
        let dir = defaults_dir()?;
        let text = std::str::from_utf8(asset(self.path()).bytes)
            .with_context(|| format!("{} is not UTF-8", self.name()))?;
        // The stack's relative paths are written as seen from `configs/`.
        let cwd = std::env::current_dir().context("reading the current directory")?;
        Ok(Stack::from_toml_at(
            text,
            &self.name(),
            &dir.join("configs"),
            &cwd.join("configs"),
        )?)
    }
}

fn asset(path: &str) -> &'static Asset {
    ASSETS
        .iter()
        .find(|a| a.path == path)
        .expect("every embedded path is in ASSETS")
}

/// The embedded evaluation file and the folder its relative paths resolve against.
pub fn evaluate_file() -> Result<(&'static str, PathBuf)> {
    let text = std::str::from_utf8(asset("configs/evaluate.toml").bytes)
        .context("embedded configs/evaluate.toml is not UTF-8")?;
    Ok((text, defaults_dir()?.join("configs")))
}

/// FNV-1a over every path and content: names the folder, so a binary with other defaults never
/// reads this one's.
fn content_hash() -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for a in ASSETS {
        for b in a.path.bytes().chain([0]).chain(a.bytes.iter().copied()) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn cache_root() -> PathBuf {
    let non_empty = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(d) = non_empty("XDG_CACHE_HOME") {
        d.join("xcav")
    } else if let Some(h) = non_empty("HOME") {
        h.join(".cache").join("xcav")
    } else {
        std::env::temp_dir().join("xcav")
    }
}

/// The folder holding the embedded defaults, written on first use (complete or not at all: a
/// temporary folder renamed into place) and rewritten if a file in it was changed. Safe when
/// several launchers (or threads) get there at once: a complete folder is never removed, and
/// a changed one is renamed away before it is removed.
pub fn defaults_dir() -> Result<PathBuf> {
    defaults_dir_in(&cache_root())
}

/// [`defaults_dir`] under `root`.
fn defaults_dir_in(root: &Path) -> Result<PathBuf> {
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let dir = root.join(format!("defaults-{:016x}", content_hash()));
    if is_complete(&dir) {
        return Ok(dir);
    }
    // Unique per process and call: threads of one process must not share it either.
    let unique = format!(
        "{}-{}-{:016x}",
        std::process::id(),
        CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
        content_hash()
    );
    let tmp = root.join(format!(".defaults-{unique}"));
    let _ = std::fs::remove_dir_all(&tmp);
    for a in ASSETS {
        let path = tmp.join(a.path);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        std::fs::write(&path, a.bytes).with_context(|| format!("writing {}", path.display()))?;
    }
    if is_complete(&dir) {
        // Another launcher got there first with the same contents.
        let _ = std::fs::remove_dir_all(&tmp);
        return Ok(dir);
    }
    if dir.exists() {
        // Changed by hand: moved away whole (one rename), then removed.
        let stale = root.join(format!(".stale-{unique}"));
        if std::fs::rename(&dir, &stale).is_ok() {
            let _ = std::fs::remove_dir_all(&stale);
        }
    }
    match std::fs::rename(&tmp, &dir) {
        Ok(()) => Ok(dir),
        // Another launcher got there first with the same contents.
        Err(_) if is_complete(&dir) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Ok(dir)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(e).with_context(|| format!("moving the defaults into {}", dir.display()))
        }
    }
}

/// Writes every embedded file into `dir` in the repository's layout (`configs/…`, `models/…`),
/// so its stacks run from there (`xcav run DIR/configs/leveling.toml`) and can be edited.
/// Refuses, before writing anything, when one of the files exists already; each file is written
/// whole or not at all (a temporary file renamed into place). Returns the paths written.
pub fn write_defaults(dir: &Path) -> Result<Vec<PathBuf>> {
    let targets: Vec<PathBuf> = ASSETS.iter().map(|a| dir.join(a.path)).collect();
    let existing: Vec<String> = targets
        .iter()
        .filter(|p| p.exists())
        .map(|p| p.display().to_string())
        .collect();
    if !existing.is_empty() {
        anyhow::bail!(
            "not overwriting what is there already: {} (move it away or choose another folder)",
            existing.join(", ")
        );
    }
    for (a, path) in ASSETS.iter().zip(&targets) {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
        std::fs::write(&tmp, a.bytes).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path)
            .with_context(|| format!("moving {} into place", path.display()))?;
    }
    Ok(targets)
}

fn is_complete(dir: &Path) -> bool {
    ASSETS
        .iter()
        .all(|a| std::fs::read(dir.join(a.path)).is_ok_and(|b| b == a.bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_written_out_run_from_their_folder_and_are_never_overwritten() {
        let dir = std::env::temp_dir().join(format!("xcav-init-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let written = write_defaults(&dir).expect("write");
        assert_eq!(written.len(), ASSETS.len());
        for (a, p) in ASSETS.iter().zip(&written) {
            assert_eq!(std::fs::read(p).unwrap(), a.bytes, "{}", p.display());
        }
        // The stack resolves inside the folder: machine, models and recording.
        let stack = Stack::load(&dir.join("configs/leveling.toml")).expect("stack");
        assert!(stack.plant.machine.starts_with(&dir));
        assert!(stack.record.path.as_ref().unwrap().starts_with(&dir));
        // An edit survives a second init, which names the file it refuses to overwrite.
        let edited = dir.join("configs/leveling.toml");
        std::fs::write(&edited, "# mine\n").unwrap();
        let err = write_defaults(&dir).unwrap_err().to_string();
        assert!(err.contains("configs/leveling.toml"), "{err}");
        assert_eq!(std::fs::read_to_string(&edited).unwrap(), "# mine\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Launchers starting at once each get a complete folder, and none removes what another
    /// is using (seen: "removing …/defaults-…: Directory not empty" when two test threads
    /// wrote it at once). A folder changed by hand is replaced.
    #[test]
    fn the_defaults_folder_is_safe_to_create_from_many_threads_at_once() {
        let root = std::env::temp_dir().join(format!("xcav-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let dirs: Vec<PathBuf> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..8)
                .map(|_| s.spawn(|| defaults_dir_in(&root).expect("the defaults")))
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert!(dirs.iter().all(|d| d == &dirs[0] && is_complete(d)));
        let first = dirs[0].join(ASSETS[0].path);
        std::fs::write(&first, b"edited").unwrap();
        assert!(!is_complete(&dirs[0]));
        assert_eq!(defaults_dir_in(&root).unwrap(), dirs[0]);
        assert!(is_complete(&dirs[0]));
        let leftovers: Vec<_> = std::fs::read_dir(&root)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn the_embedded_files_are_the_repository_files() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for a in ASSETS {
            let on_disk = std::fs::read(root.join(a.path)).expect(a.path);
            assert_eq!(on_disk, a.bytes, "{}", a.path);
        }
        // Every file the embedded stacks and evaluation name is embedded.
        for s in [EmbeddedStack::Leveling, EmbeddedStack::Collect] {
            let stack = s.load().expect("embedded stack");
            let dir = defaults_dir().unwrap();
            assert!(stack.plant.machine.starts_with(&dir), "{s:?}");
            if let Some(c) = &stack.controller {
                for i in 0..3 {
                    assert!(
                        c.models.get(i).unwrap().starts_with(&dir),
                        "{s:?} model {i}"
                    );
                }
            }
            let cwd = std::env::current_dir().unwrap();
            assert!(stack
                .record
                .path
                .as_ref()
                .unwrap()
                .starts_with(cwd.join("runs")));
        }
    }
}
