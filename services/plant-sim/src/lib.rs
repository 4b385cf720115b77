//! `xcav plant-sim`: the `excavator` plant model behind the plant contract.
//!
//! The plant owns the clock. Each period it samples its sensors, publishes `PlantState(k)` (and
//! `PlantTruth(k)`), then — in lockstep mode after every participant acknowledged tick k —
//! applies the newest command of each cylinder and integrates one period at h = 1 ms. Commands
//! older than `plant.stale_ticks` are replaced by the safe command 0 ([`CommandGate`]). The two
//! clock modes come from `xcav_runtime` (`PeriodicClock`, `Barrier`), which a hardware plant
//! process uses the same way.

#![warn(missing_docs)]

mod service;

pub use service::{run, PlantArgs};

use shm_types::{Command, FAULT_STALE_COMMANDS, N_CYLINDERS};

/// Chooses the command to apply for each cylinder from the newest received ones.
#[derive(Debug, Clone)]
pub struct CommandGate {
    newest: [Option<Command>; N_CYLINDERS],
    stale_ticks: u64,
    late: u64,
}

impl CommandGate {
    /// A gate that treats commands older than `stale_ticks` ticks as stale.
    pub fn new(stale_ticks: u64) -> Self {
        Self {
            newest: [None; N_CYLINDERS],
            stale_ticks,
            late: 0,
        }
    }

    /// Offers a received command for cylinder `c` (newest tick wins).
    pub fn offer(&mut self, c: usize, cmd: Command) {
        if let Some(slot) = self.newest.get_mut(c) {
            if slot.is_none_or(|old| cmd.header.tick >= old.header.tick) {
                *slot = Some(cmd);
            }
        }
    }

    /// The commands to apply during the period after tick `tick`: u per cylinder, the tick of
    /// each command used (`u64::MAX` = none), and fault bits. Counts commands that are not for
    /// `tick` as late (after the first `stale_ticks` ticks of a run).
    pub fn select(&mut self, tick: u64) -> ([f64; N_CYLINDERS], [u64; N_CYLINDERS], u32) {
        let mut u = [0.0; N_CYLINDERS];
        let mut used = [u64::MAX; N_CYLINDERS];
        let mut faults = 0;
        for c in 0..N_CYLINDERS {
            match self.newest[c] {
                Some(cmd) if cmd.header.tick + self.stale_ticks >= tick && cmd.u.is_finite() => {
                    if cmd.header.tick < tick {
                        self.late += 1;
                    }
                    u[c] = cmd.u.clamp(-100.0, 100.0);
                    used[c] = cmd.header.tick;
                }
                _ => {
                    if tick >= self.stale_ticks {
                        faults |= FAULT_STALE_COMMANDS;
                        self.late += 1;
                    }
                }
            }
        }
        (u, used, faults)
    }

    /// Commands that missed their tick so far.
    pub fn late(&self) -> u64 {
        self.late
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::Header;

    fn cmd(tick: u64, u: f64) -> Command {
        Command {
            header: Header {
                tick,
                ..Header::default()
            },
            u,
            ..Command::default()
        }
    }

    #[test]
    fn fresh_commands_apply_stale_ones_go_to_zero() {
        let mut g = CommandGate::new(3);
        for c in 0..3 {
            g.offer(c, cmd(10, 40.0));
        }
        let (u, used, faults) = g.select(10);
        assert_eq!((u, used, faults), ([40.0; 3], [10; 3], 0));
        assert_eq!(g.late(), 0);
        // Older commands never replace newer ones.
        g.offer(0, cmd(9, -10.0));
        assert_eq!(g.select(11).0[0], 40.0);
        assert_eq!(g.late(), 3);
        let (u, _, faults) = g.select(14);
        assert_eq!(u, [0.0; 3]);
        assert_eq!(faults, FAULT_STALE_COMMANDS);
    }

    #[test]
    fn non_finite_and_out_of_range_commands_are_made_safe() {
        let mut g = CommandGate::new(3);
        g.offer(0, cmd(0, f64::NAN));
        g.offer(1, cmd(0, 250.0));
        let (u, _, _) = g.select(0);
        assert_eq!(u[0], 0.0);
        assert_eq!(u[1], 100.0);
    }
}
