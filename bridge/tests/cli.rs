//! The `xcav-bridge` command line: a file is validated before anything starts, and a refusal
//! names the file, the field and what to do. (Being an integration test, this also makes
//! `cargo test --workspace` build the binary that the end-to-end tests and `xcav bench ipc`
//! start from beside `xcav`.)

use std::process::Command;

fn bridge(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_xcav-bridge"))
        .args(args)
        .output()
        .expect("run xcav-bridge")
}

fn file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("xcav-bridge-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn an_actuating_topic_under_import_is_refused_naming_file_and_field() {
    let f = file(
        "refuse.toml",
        "namespace = \"m\"\nname = \"office\"\n\
         import = [\"xcav/plant/state\", \"xcav/ctrl/boom/command\"]\n\
         [zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:1\"]\n",
    );
    let out = bridge(&[f.to_str().unwrap(), "--domain", "unused", "--check"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("refuse.toml")
            && err.contains("`import[1]`")
            && err.contains("import_actuating"),
        "{err}"
    );
}

#[test]
fn check_lists_every_topic_with_its_key_and_direction() {
    let shipped = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/bridge/learner-machine.toml"
    );
    let out = bridge(&[shipped, "--domain", "unused", "--check"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 7, "{text}");
    assert!(lines[0].starts_with("export") && lines[0].ends_with("excavator-1/xcav/plant/state"));
    assert!(
        lines[6].starts_with("import (actuating)")
            && lines[6].ends_with("excavator-1/xcav/learn/bucket/weights"),
        "{text}"
    );
}
