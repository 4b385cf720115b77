//! The safety envelope end to end: in a short realtime leveling run, the operator's enable (a
//! stack process, `xcav operator enable --duration 2`) ends while the machine moves; every
//! command after it is 0 and flagged, the run's summary counts them, and before it the commands
//! moved the machine unflagged.

use std::time::Duration;

use crate::common::*;
use shm_types::{ENVELOPE_DISABLED, N_CYLINDERS};
use xcav_recorder::Recording;

#[test]
fn commands_go_to_zero_when_the_operator_enable_stops_mid_motion() {
    let dir = TempDir::new("envelope");
    // The enable counts from the operator's start, the run from every process's READY: 2 s
    // leave more than 0.5 s of enabled run to a stack that takes up to 1.5 s to come up on a
    // loaded machine (1.2 s did not, at 0.8 s: 41 commands before the end).
    let stack = time_shared_stack(&dir, 3.5);
    let base = std::fs::read_to_string(&stack).expect("stack");
    let body = format!(
        "{base}\n[operator]\ntimeout_ms = 200.0\nheartbeat_ms = 20.0\n\n[[process]]\n\
         name = \"operator\"\ncommand = [\"{{xcav}}\", \"operator\", \"enable\", \"--duration\", \"2\"]\n\
         lockstep = false\ncritical = false\n"
    );
    std::fs::write(&stack, body).expect("write stack");
    let domain = domain("envelope");
    let stack = stack.display().to_string();
    let out = run_xcav(
        &["run", &stack, "--domain", &domain, "--no-realtime"],
        Duration::from_secs(120),
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("safety envelope changed commands: disabled"),
        "{log}"
    );
    let rec = Recording::open(&dir.path("run.mcap")).expect("recording");
    // The operator's last message says disabled: when the enable ended.
    let last = rec.operators.last().expect("operator messages recorded");
    assert_eq!(last.enable, 0);
    let ended = last.header.t_pub_ns;
    assert!(rec.operators.iter().filter(|o| o.enable == 1).count() > 20);
    const MS: u64 = 1_000_000;
    for c in 0..N_CYLINDERS {
        let cmds = &rec.commands[c];
        // The first commands of the run may come before the first heartbeat arrived.
        let first_enabled = cmds
            .iter()
            .position(|m| m.envelope & ENVELOPE_DISABLED == 0)
            .expect("enabled commands");
        assert!(
            first_enabled < 10,
            "cylinder {c}: enabled only from command {first_enabled}"
        );
        let before: Vec<_> = cmds[first_enabled..]
            .iter()
            .filter(|m| m.header.t_pub_ns + 20 * MS < ended)
            .collect();
        assert!(
            before.len() > 50,
            "cylinder {c}: {} commands before",
            before.len()
        );
        assert!(
            before.iter().all(|m| m.envelope == 0),
            "cylinder {c}: flagged while enabled"
        );
        let after: Vec<_> = cmds
            .iter()
            .filter(|m| m.header.t_pub_ns > ended + 200 * MS)
            .collect();
        assert!(
            after.len() > 50,
            "cylinder {c}: {} commands after",
            after.len()
        );
        for m in &after {
            assert_eq!(
                m.u, 0.0,
                "cylinder {c}: tick {} commanded after the enable ended",
                m.header.tick
            );
            assert_ne!(
                m.envelope & ENVELOPE_DISABLED,
                0,
                "cylinder {c}: not flagged"
            );
        }
    }
    // Mid-motion: the boom was commanded beyond its dead band just before the enable ended.
    let moving = rec.commands[0]
        .iter()
        .filter(|m| m.header.t_pub_ns < ended && m.header.t_pub_ns + 300 * MS > ended)
        .any(|m| m.u.abs() > 10.0);
    assert!(moving, "the boom was not moving when the enable ended");
}
