//! Finds a hung process: one that stopped acknowledging ticks (SIGSTOP, a deadlock, a
//! starved loop) while the plant went on, or a plant that stopped publishing states although
//! every participant had acknowledged its last one. A process that dies is found by
//! `wait4`; this finds the ones that live on without working.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Something that stopped responding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Hang {
    /// A participant's last acknowledged tick is behind the plant's, for longer than the timeout.
    Participant {
        /// Its process name.
        name: String,
        /// The last tick it acknowledged.
        last_tick: u64,
        /// The plant's newest tick.
        plant_tick: u64,
        /// How long since its last acknowledgement.
        silent: Duration,
    },
    /// The plant published nothing for longer than the timeout, with every participant done.
    Plant {
        /// Its newest tick.
        last_tick: u64,
        /// How long since it.
        silent: Duration,
    },
}

/// Tracks the plant's newest state and every participant's newest acknowledgement.
#[derive(Debug)]
pub(crate) struct Watchdog {
    timeout: Duration,
    plant: Option<(u64, Instant)>,
    acks: BTreeMap<String, (u64, Instant)>,
    finished: bool,
}

impl Watchdog {
    /// A watchdog that reports silence longer than `timeout`.
    pub(crate) fn new(timeout: Duration) -> Self {
        Self {
            timeout,
            plant: None,
            acks: BTreeMap::new(),
            finished: false,
        }
    }

    /// The plant published the state of `tick`.
    pub(crate) fn state(&mut self, tick: u64, now: Instant) {
        if self.plant.is_none_or(|(k, _)| tick > k) {
            self.plant = Some((tick, now));
        }
    }

    /// Participant `name` acknowledged `tick`. Only participants that acknowledged once are
    /// watched (a process that never acknowledges is not a participant).
    pub(crate) fn ack(&mut self, name: &str, tick: u64, now: Instant) {
        match self.acks.get_mut(name) {
            Some(a) if tick > a.0 => *a = (tick, now),
            Some(_) => {}
            None => {
                self.acks.insert(name.to_string(), (tick, now));
            }
        }
    }

    /// Participant `name` exited (the launcher saw it): nothing to wait for.
    pub(crate) fn forget(&mut self, name: &str) {
        self.acks.remove(name);
    }

    /// The plant finished its run: silence from now on is expected.
    pub(crate) fn finish(&mut self) {
        self.finished = true;
    }

    /// What has been silent for longer than the timeout at `now`.
    pub(crate) fn check(&self, now: Instant) -> Vec<Hang> {
        let Some((plant_tick, plant_at)) = self.plant else {
            return Vec::new();
        };
        if self.finished {
            return Vec::new();
        }
        let mut hung: Vec<Hang> = self
            .acks
            .iter()
            .filter(|(_, (k, at))| *k < plant_tick && now.duration_since(*at) > self.timeout)
            .map(|(name, (k, at))| Hang::Participant {
                name: name.clone(),
                last_tick: *k,
                plant_tick,
                silent: now.duration_since(*at),
            })
            .collect();
        let all_done = self.acks.values().all(|(k, _)| *k >= plant_tick);
        if hung.is_empty() && all_done && now.duration_since(plant_at) > self.timeout {
            hung.push(Hang::Plant {
                last_tick: plant_tick,
                silent: now.duration_since(plant_at),
            });
        }
        hung
    }
}

/// What the OS says about process `pid` (`/proc/<pid>/stat`), when it is not plainly running
/// or sleeping: "stopped by a signal (SIGSTOP?)", …
pub(crate) fn os_state(pid: u32) -> Option<&'static str> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The state follows the command name, which is in parentheses and may contain spaces.
    let state = stat.rsplit_once(')')?.1.trim_start().chars().next()?;
    match state {
        'T' => Some("the OS reports it stopped by a signal (SIGSTOP?)"),
        't' => Some("the OS reports it stopped by a debugger"),
        'D' => Some("the OS reports it in uninterruptible I/O wait"),
        'Z' => Some("the OS reports it a zombie"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Duration = Duration::from_millis(500);

    #[test]
    fn a_participant_behind_the_plant_for_too_long_is_named() {
        let t0 = Instant::now();
        let mut w = Watchdog::new(T);
        for k in 0..10 {
            let at = t0 + Duration::from_millis(10 * k);
            w.state(k, at);
            w.ack("ctrl-boom", k, at);
            if k < 3 {
                w.ack("learner", k, at);
            }
        }
        // 400 ms after the learner's last ack: within the timeout.
        assert!(w.check(t0 + Duration::from_millis(420)).is_empty());
        let hung = w.check(t0 + Duration::from_millis(600));
        assert_eq!(hung.len(), 1, "{hung:?}");
        assert!(matches!(
            &hung[0],
            Hang::Participant { name, last_tick: 2, plant_tick: 9, .. } if name == "learner"
        ));
    }

    #[test]
    fn a_plant_silent_with_every_participant_done_is_named() {
        let t0 = Instant::now();
        let mut w = Watchdog::new(T);
        w.state(5, t0);
        w.ack("planner", 5, t0);
        assert!(w.check(t0 + Duration::from_millis(400)).is_empty());
        assert_eq!(
            w.check(t0 + Duration::from_millis(501)),
            [Hang::Plant {
                last_tick: 5,
                silent: Duration::from_millis(501)
            }]
        );
        // A lockstep plant waiting for a silent participant is not the one hung.
        w.ack("ctrl-arm", 4, t0);
        let hung = w.check(t0 + Duration::from_millis(600));
        assert!(matches!(&hung[..], [Hang::Participant { name, .. }] if name == "ctrl-arm"));
        w.finish();
        assert!(
            w.check(t0 + Duration::from_secs(9)).is_empty(),
            "after the run"
        );
    }

    #[test]
    fn the_os_state_of_a_stopped_process_is_reported() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .expect("sleep");
        let pid = child.id();
        // Right after the spawn the child may still be loading `sleep` (state D): wait until
        // it sleeps.
        let sleeping = || {
            std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
                s.rsplit_once(')')
                    .is_some_and(|(_, r)| r.trim_start().starts_with('S'))
            })
        };
        for _ in 0..400 {
            if sleeping() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(os_state(pid), None, "sleeping is normal");
        // SAFETY: signalling our own child.
        unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
        let mut state = None;
        for _ in 0..200 {
            state = os_state(pid);
            if state.is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = child.kill();
        let _ = child.wait();
        assert!(state.is_some_and(|s| s.contains("SIGSTOP")), "{state:?}");
    }
}
