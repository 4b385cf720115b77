//! Two stacks side by side in domains whose names collide by prefix (`<x>` and `<x>_b`): the
//! second launcher's start-up cleanup and its shutdown must not touch the first stack's
//! shared memory (it once removed all of it).

use crate::common;

use std::time::{Duration, Instant};

use common::*;
use std::path::PathBuf;
use xcav_runtime::Domain;

#[test]
fn a_launch_keeps_its_hands_off_a_running_stack_whose_domain_extends_its_name() {
    let short = domain("dq");
    let long = format!("{short}_b");
    let dir_long = TempDir::new("dq_b");
    let dir_short = TempDir::new("dq");
    let stack_long = time_shared_stack(&dir_long, 6.0);
    let stack_short = leveling_stack(&dir_short, "lockstep", 2.0);
    let (stack_long, stack_short) = (
        stack_long.display().to_string(),
        stack_short.display().to_string(),
    );

    // The first stack runs in realtime (without realtime privileges), so it is still running
    // while the second one starts, runs its 2 s in lockstep and stops.
    let first = Launcher::start(&[
        "run",
        &stack_long,
        "--domain",
        &long,
        "--no-realtime",
        "--quiet",
    ]);
    let long_domain = Domain::new(&long).expect("domain");
    // Every process and the launcher hold a node once the stack is up.
    wait_for("the first stack's nodes", Duration::from_secs(60), || {
        long_domain
            .live_nodes()
            .is_some_and(|n| n > DEFAULT_PROCESSES.len())
    });
    // Its launcher opens and closes services while it starts the run: wait until its files
    // have stayed the same for 0.5 s.
    let mut before = domain_files(&long);
    let mut same_since = Instant::now();
    wait_for(
        "the first stack's files to settle",
        Duration::from_secs(30),
        || {
            std::thread::sleep(Duration::from_millis(50));
            let now = domain_files(&long);
            if now != before {
                (before, same_since) = (now, Instant::now());
            }
            same_since.elapsed() > Duration::from_millis(500)
        },
    );
    assert!(before.len() >= 100, "{} files: {before:?}", before.len());

    let second = Launcher::start(&["run", &stack_short, "--domain", &short, "--quiet"]);
    // Until the second launcher has stopped, every file of the first stack stays.
    let mut missing: Vec<PathBuf> = Vec::new();
    let mut second = Some(second);
    let mut output = None;
    let start = Instant::now();
    while output.is_none() {
        missing.extend(before.iter().filter(|p| !p.exists()).cloned());
        let l = second.as_mut().expect("running");
        if matches!(l.child.as_mut().map(|c| c.try_wait()), Some(Ok(Some(_)))) {
            output = Some(
                second
                    .take()
                    .expect("running")
                    .finish(Duration::from_secs(1)),
            );
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the second stack hangs"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = output.expect("finished");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "second stack: {err}");
    missing.sort();
    missing.dedup();
    assert!(
        missing.is_empty(),
        "the second launcher removed {} of the first stack's {} files, e.g. {:?}",
        missing.len(),
        before.len(),
        &missing[..missing.len().min(5)]
    );
    assert!(
        long_domain.live_nodes().is_some_and(|n| n > 0),
        "the first stack outlived the second (else the check above proves nothing)"
    );

    let out = first.finish(Duration::from_secs(120));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "first stack: {err}");
    for name in DEFAULT_PROCESSES {
        assert!(err.contains(&format!("{name}=0")), "{name} exited 0: {err}");
    }
    assert!(domain_files(&long).is_empty(), "{:?}", domain_files(&long));
    assert!(
        domain_files(&short).is_empty(),
        "{:?}",
        domain_files(&short)
    );
}
