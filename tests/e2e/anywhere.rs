//! An installed binary runs its own defaults from any directory: the embedded stack's machine
//! file and golden models come with the binary, and the outputs go to `./runs/` of the current
//! directory.

use crate::common;

use std::time::Duration;

use crate::common::{text, Launcher, TempDir};

#[test]
fn the_embedded_default_runs_in_an_empty_directory_and_writes_to_its_runs_folder() {
    let dir = TempDir::new("anywhere");
    let work = dir.path("work");
    let cache = dir.path("cache");
    std::fs::create_dir_all(&work).unwrap();
    let domain = common::domain("anywhere");
    let env = [("XDG_CACHE_HOME", cache.as_path())];
    let out = Launcher::start_in(
        &work,
        &env,
        &[
            "run",
            "--clock",
            "lockstep",
            "--duration",
            "3",
            "--domain",
            &domain,
            "--quiet",
        ],
    )
    .finish(Duration::from_secs(120));
    assert!(out.status.success(), "xcav run failed:\n{}", text(&out));
    common::assert_no_processes_left(&domain);
    let recording = work.join("runs/leveling.mcap");
    assert!(recording.is_file(), "no {}", recording.display());
    for c in ["boom", "arm", "bucket"] {
        let w = work.join(format!("runs/weights/{c}.weights.json"));
        assert!(w.is_file(), "no checkpoint {}", w.display());
    }
    // The defaults were written once, below the cache folder; nothing else appeared in the
    // working directory.
    let defaults: Vec<_> = std::fs::read_dir(cache.join("xcav"))
        .unwrap()
        .flatten()
        .collect();
    assert_eq!(defaults.len(), 1, "{defaults:?}");
    assert!(defaults[0].path().join("models/golden/boom.json").is_file());
    let top: Vec<_> = std::fs::read_dir(&work)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(top, ["runs"]);
    // The project's own tools read what it wrote.
    let report = Launcher::start_in(&work, &env, &["report", "runs/leveling.mcap"])
        .finish(Duration::from_secs(60));
    assert!(
        report.status.success(),
        "xcav report failed:\n{}",
        text(&report)
    );
}
