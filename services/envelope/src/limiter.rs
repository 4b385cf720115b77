//! The envelope's command part: the machine description's `[limits]` and the operator's gate.

use excavator::CommandLimits;
use shm_types::{
    Operator, ENVELOPE_COMMAND_LIMIT, ENVELOPE_DISABLED, ENVELOPE_ESTOP, ENVELOPE_RAMP,
    ENVELOPE_SLEW,
};

/// What the operator allows this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gate {
    /// Commands may move the machine.
    Enabled,
    /// No enable (it says disabled, or its heartbeat stopped): commands are 0.
    Disabled,
    /// Emergency stop: commands are 0 for the rest of the run.
    Estop,
}

/// The operator's dead-man and emergency stop, from the `xcav/operator` messages a command
/// publisher receives. Without a required enable (a simulator stack without `[operator]`) the
/// gate is always [`Gate::Enabled`]. The emergency stop latches. Allocation free.
#[derive(Debug, Clone)]
pub struct OperatorGate {
    timeout_ns: Option<u64>,
    /// Receive time [ns, CLOCK_MONOTONIC] and `enable` of the newest message.
    last: Option<(u64, bool)>,
    /// (`header.seq`, `header.t_pub_ns`) of the newest message: its identity, whichever of
    /// several publishers sent it.
    last_id: Option<(u64, u64)>,
    estop: bool,
}

impl OperatorGate {
    /// A gate whose enable lapses `timeout_s` after the newest message; `None`: no enable
    /// required.
    pub fn new(timeout_s: Option<f64>) -> Self {
        OperatorGate {
            timeout_ns: timeout_s.map(|t| (t * 1e9).round() as u64),
            last: None,
            last_id: None,
            estop: false,
        }
    }

    /// Takes in the newest operator message, if any (`now_ns`: when it was received). A message
    /// taken in again (the same `header.seq` and `t_pub_ns`) does not refresh the heartbeat.
    pub fn offer(&mut self, msg: &Operator, now_ns: u64) {
        if msg.estop != 0 {
            self.estop = true;
        }
        let id = (msg.header.seq, msg.header.t_pub_ns);
        if self.last_id == Some(id) {
            return;
        }
        self.last_id = Some(id);
        self.last = Some((now_ns, msg.enable != 0));
    }

    /// What the operator allows at `now_ns`.
    pub fn gate(&self, now_ns: u64) -> Gate {
        if self.estop {
            return Gate::Estop;
        }
        let Some(timeout) = self.timeout_ns else {
            return Gate::Enabled;
        };
        match self.last {
            Some((at, true)) if now_ns.saturating_sub(at) <= timeout => Gate::Enabled,
            _ => Gate::Disabled,
        }
    }
}

/// The command limits of one command stream (one cylinder): |command|, its slew away from 0,
/// the ramp-in after the first tick and after the enable returns, and 0 while the operator does
/// not allow motion. One per cylinder in every command publisher. A command inside every limit
/// passes bit for bit. Allocation free.
#[derive(Debug, Clone)]
pub struct CommandLimiter {
    max: f64,
    slew_per_tick: f64,
    ramp_ticks: f64,
    /// Ticks enabled since the ramp began.
    enabled_ticks: u64,
    last: f64,
    flagged: u64,
}

impl CommandLimiter {
    /// The limits of a validated machine description, at the stack's period [s].
    pub fn new(limits: &CommandLimits, period_s: f64) -> Self {
        CommandLimiter {
            max: limits.command_max_percent,
            slew_per_tick: limits.slew_max_percent_per_s * period_s,
            ramp_ticks: limits.ramp_in_s / period_s,
            enabled_ticks: 0,
            last: 0.0,
            flagged: 0,
        }
    }

    /// The command to publish for the wanted `u` [%] this tick, and the `ENVELOPE_*` bits of
    /// what the limits did. Stopping is never delayed: moving toward 0 is not slew-limited, a
    /// reversal passes 0 at once.
    pub fn limit(&mut self, u: f64, gate: Gate) -> (f64, u32) {
        let (out, flags) = match gate {
            Gate::Estop => (0.0, ENVELOPE_ESTOP),
            Gate::Disabled => {
                // The ramp starts again when the enable returns.
                self.enabled_ticks = 0;
                (0.0, ENVELOPE_DISABLED)
            }
            Gate::Enabled => {
                self.enabled_ticks = self.enabled_ticks.saturating_add(1);
                self.bound(u)
            }
        };
        self.last = out;
        if flags != 0 {
            self.flagged += 1;
        }
        (out, flags)
    }

    fn bound(&self, u: f64) -> (f64, u32) {
        if !u.is_finite() {
            return (0.0, ENVELOPE_COMMAND_LIMIT);
        }
        let mut flags = 0;
        let mut u = u;
        let ramp = if self.ramp_ticks > 0.0 {
            (self.enabled_ticks as f64 / self.ramp_ticks).min(1.0)
        } else {
            1.0
        };
        let lim = self.max * ramp;
        if u.abs() > lim {
            u = lim.copysign(u);
            flags |= if ramp < 1.0 {
                ENVELOPE_RAMP
            } else {
                ENVELOPE_COMMAND_LIMIT
            };
        }
        // Away from 0 (from 0 after a reversal), at most the slew per tick.
        let base = if u * self.last < 0.0 { 0.0 } else { self.last };
        if u.abs() > base.abs() && (u - base).abs() > self.slew_per_tick {
            u = base + self.slew_per_tick.copysign(u - base);
            flags |= ENVELOPE_SLEW;
        }
        (u, flags)
    }

    /// Ticks on which the limits or the gate changed the command.
    pub fn flagged_ticks(&self) -> u64 {
        self.flagged
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(max: f64, slew: f64, ramp: f64) -> CommandLimits {
        CommandLimits {
            command_max_percent: max,
            slew_max_percent_per_s: slew,
            ramp_in_s: ramp,
        }
    }

    #[test]
    fn a_command_beyond_the_deflection_limit_is_clipped_and_flagged() {
        let mut l = CommandLimiter::new(&limits(40.0, 1e6, 0.0), 0.01);
        assert_eq!(l.limit(25.0, Gate::Enabled), (25.0, 0));
        assert_eq!(l.limit(80.0, Gate::Enabled), (40.0, ENVELOPE_COMMAND_LIMIT));
        assert_eq!(
            l.limit(-80.0, Gate::Enabled),
            (-40.0, ENVELOPE_COMMAND_LIMIT)
        );
        assert_eq!(
            l.limit(f64::NAN, Gate::Enabled),
            (0.0, ENVELOPE_COMMAND_LIMIT)
        );
        assert_eq!(l.flagged_ticks(), 3);
    }

    #[test]
    fn a_command_beyond_the_slew_limit_rises_at_the_limit_and_stops_at_once() {
        // 200 %/s at 10 ms: 2 % per tick.
        let mut l = CommandLimiter::new(&limits(100.0, 200.0, 0.0), 0.01);
        let mut u = 0.0;
        for k in 1..=10 {
            let (v, f) = l.limit(50.0, Gate::Enabled);
            assert_eq!(f, ENVELOPE_SLEW);
            assert!((v - 2.0 * k as f64).abs() < 1e-9, "tick {k}: {v}");
            u = v;
        }
        assert!((u - 20.0).abs() < 1e-9);
        // Toward 0: at once. A reversal: through 0 at once, then at the limit.
        assert_eq!(l.limit(5.0, Gate::Enabled), (5.0, 0));
        let (v, f) = l.limit(-30.0, Gate::Enabled);
        assert_eq!((v, f), (-2.0, ENVELOPE_SLEW));
        assert_eq!(l.limit(0.0, Gate::Enabled), (0.0, 0));
    }

    #[test]
    fn the_ramp_in_raises_the_limit_after_start_and_after_the_enable_returns() {
        // 1 s ramp at 10 ms: the limit is 100 % · k / 100 on the k-th enabled tick.
        let mut l = CommandLimiter::new(&limits(100.0, 1e6, 1.0), 0.01);
        assert_eq!(l.limit(50.0, Gate::Enabled), (1.0, ENVELOPE_RAMP));
        for _ in 0..48 {
            l.limit(50.0, Gate::Enabled);
        }
        assert_eq!(l.limit(50.0, Gate::Enabled), (50.0, 0));
        assert_eq!(l.limit(50.0, Gate::Disabled), (0.0, ENVELOPE_DISABLED));
        assert_eq!(l.limit(50.0, Gate::Enabled), (1.0, ENVELOPE_RAMP));
    }

    #[test]
    fn inside_every_limit_a_command_passes_bit_for_bit() {
        // The shipped (simulated) limits: the default run's commands pass unchanged.
        let shipped = excavator::MachineDescription::default_machine().limits;
        let mut l = CommandLimiter::new(&shipped, 0.01);
        for u in [
            0.1234567891,
            -100.0,
            100.0,
            -0.0,
            1e-300,
            99.99999999,
            -37.5,
        ] {
            let (v, f) = l.limit(u, Gate::Enabled);
            assert_eq!((v.to_bits(), f), (u.to_bits(), 0), "{u}");
        }
    }

    fn op(seq: u64, enable: u32, estop: u32) -> Operator {
        Operator {
            header: shm_types::Header {
                seq,
                ..Default::default()
            },
            enable,
            estop,
        }
    }

    #[test]
    fn the_enable_is_a_dead_man_and_the_estop_latches() {
        const MS: u64 = 1_000_000;
        let mut g = OperatorGate::new(Some(0.2));
        assert_eq!(g.gate(0), Gate::Disabled, "no enable yet");
        g.offer(&op(0, 1, 0), 10 * MS);
        assert_eq!(g.gate(100 * MS), Gate::Enabled);
        assert_eq!(g.gate(210 * MS), Gate::Enabled);
        // The same message again is no heartbeat.
        g.offer(&op(0, 1, 0), 150 * MS);
        assert_eq!(g.gate(211 * MS), Gate::Disabled, "heartbeat stopped");
        g.offer(&op(1, 1, 0), 300 * MS);
        assert_eq!(g.gate(310 * MS), Gate::Enabled);
        g.offer(&op(2, 0, 0), 320 * MS);
        assert_eq!(g.gate(330 * MS), Gate::Disabled, "says disabled");
        g.offer(&op(3, 1, 1), 340 * MS);
        g.offer(&op(4, 1, 0), 350 * MS);
        assert_eq!(g.gate(360 * MS), Gate::Estop, "latched");
        // No enable required: always enabled, but an e-stop still stops.
        let mut free = OperatorGate::new(None);
        assert_eq!(free.gate(u64::MAX), Gate::Enabled);
        free.offer(&op(0, 0, 1), 0);
        assert_eq!(free.gate(0), Gate::Estop);
    }
}
