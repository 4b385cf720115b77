//! Plants started the way hardware is started: through a wrapper that forks (`bash -c`, start
//! scripts, environment set-up scripts). The plant under the wrapper reports READY with its
//! own pid, and signals and the parent-death signal reach only the wrapper: the launcher must
//! still find it ready, and stopping the stack — cleanly or by killing the launcher — must leave
//! no process and no file of the domain behind.

use crate::common;

use std::time::Duration;

use common::*;

/// The stack file `path` with its plant behind `bash -c '… ; true'` (the `; true` keeps bash
/// from exec-ing the plant in its place: it forks, as wrappers do).
fn wrap_the_plant(path: std::path::PathBuf) -> std::path::PathBuf {
    let text = std::fs::read_to_string(&path).expect("stack");
    let wrapped = text.replace(
        r#"command = ["{xcav}", "plant-sim"]"#,
        r#"command = ["bash", "-c", "{xcav} plant-sim; true"]"#,
    );
    assert_ne!(wrapped, text, "the plant's command is rewritten");
    std::fs::write(&path, wrapped).expect("write stack");
    path
}

#[test]
fn a_plant_behind_a_forking_wrapper_is_ready_and_stops_with_the_stack() {
    let dir = TempDir::new("wrapped");
    let stack = wrap_the_plant(leveling_stack(&dir, "lockstep", 3.0));
    let domain = domain("wrapready");
    let out = run_xcav(
        &[
            "run",
            stack.to_str().unwrap(),
            "--domain",
            &domain,
            "--no-realtime",
            "--quiet",
        ],
        Duration::from_secs(60),
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("plant=0"), "the wrapper's exit status: {log}");
    assert_no_processes_left(&domain);
    assert!(
        domain_files(&domain).is_empty(),
        "{:?}",
        domain_files(&domain)
    );
}

#[test]
fn a_killed_launcher_takes_a_wrapped_plant_and_its_files_with_it() {
    let dir = TempDir::new("wrapped-kill");
    let stack = wrap_the_plant(time_shared_stack(&dir, 60.0));
    let domain = domain("wrapkill");
    let mut launcher = Launcher::start(&[
        "run",
        stack.to_str().unwrap(),
        "--domain",
        &domain,
        "--no-realtime",
        "--quiet",
    ]);
    // The plant itself (the wrapper's child), not only the wrapper, is running.
    let plant = wait_for_process(&domain, "plant");
    wait_for(
        "the plant under the wrapper",
        Duration::from_secs(30),
        || {
            processes_in_domain(&domain).iter().any(|&pid| {
                pid != plant
                    && std::fs::read_to_string(format!("/proc/{pid}/cmdline"))
                        .is_ok_and(|c| c.contains("plant-sim") && !c.starts_with("bash"))
            })
        },
    );
    wait_for_process(&domain, "recorder");
    std::thread::sleep(Duration::from_millis(500));
    let child = launcher.child.as_mut().expect("running");
    child.kill().expect("SIGKILL the launcher");
    child.wait().expect("reap the launcher");
    // The warden stops every group (SIGTERM, SIGKILL after 5 s) and removes the domain's files.
    assert_no_processes_left(&domain);
    wait_for("the domain's files to go", Duration::from_secs(10), || {
        domain_files(&domain).is_empty()
    });
}
