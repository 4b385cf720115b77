//! `xcav exciter`: plays the stack's excitation programme on the three command topics, in place
//! of the controllers, with the workspace guard keeping the cylinders off their end stops and
//! the safety envelope on every command.
//!
//! Two ways to excite, chosen by `exciter.abort_on_envelope`:
//!
//! - **The golden sample** (off, the simulator's `configs/collect.toml`): the envelope's
//!   workspace is shrunk by the guard margin and every command passes through it; what it
//!   changes is flagged and left out of training.
//! - **A real machine** (on, [`Programme`] with its safe layer): the exciter keeps itself inside
//!   the machine's envelope — the stroke guard turns a cylinder back `workspace.stroke_margin_m +
//!   guard_margin_m` from its end, a command that would take the TCP or the bucket pin further
//!   into the workspace's `guard_margin_m` band (ground, cab, reach) is 0, every segment's
//!   amplitude ramps in over `exciter.ramp_in_s`, and commands change no faster than the
//!   machine's `limits.slew_max_percent_per_s`. The machine's own envelope, unshrunk, is then
//!   the backstop: a measured pose outside the workspace, or any command the envelope still has
//!   to change (other than the operator's enable, which only pauses the programme, and the
//!   envelope's ramp-in), aborts — every command is 0 from that tick on and the exciter fails
//!   with the violation's text, so the run fails naming it.

#![warn(missing_docs)]

use anyhow::{Context, Result};
use excavator::{Excitation, Kinematics, MachineDescription, WorkspaceGuard};
use shm_types::*;
use xcav_cli::CommonArgs;
use xcav_envelope::{Envelope, WorkspaceCheck, ENVELOPE_BIT_NAMES};
use xcav_runtime::{
    Domain, Executor, Publisher, ServiceQos, Subscriber, Task, TaskError, TickInfo,
};
use xcav_stack::{ExciterSection, Stack};

/// Command line of `xcav exciter`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExciterArgs {
    /// Stack, domain, lockstep.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// The envelope bits that do not abort a safe excitation: the operator's enable (released, the
/// commands are 0 and the programme goes on when it returns) and the envelope's own ramp-in.
const PAUSES: u32 = ENVELOPE_DISABLED | ENVELOPE_RAMP;

/// One segment of the programme.
#[derive(Debug, Clone)]
struct Segment {
    start: f64,
    end: f64,
    signal: Excitation,
    /// The signal's peak |command| [%].
    amplitude: f64,
    /// `aprbs on boom, arm` (for the abort message).
    what: String,
}

/// What makes the exciter safe for a real machine (`abort_on_envelope`).
#[derive(Debug, Clone)]
struct Safe {
    /// The workspace shrunk by the guard margin: motions into this band are 0.
    soft: WorkspaceCheck,
    /// The machine's workspace as described: a pose outside it aborts.
    hard: WorkspaceCheck,
    /// Largest change of a command per tick [%], a little below the machine's slew limit.
    slew_per_tick: f64,
    /// The last command published per cylinder [%].
    last: [f64; N_CYLINDERS],
}

/// The commands of one tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Step {
    /// What is published [%].
    pub u: [f64; N_CYLINDERS],
    /// The programme's signal, before the guard and the envelope [%].
    pub raw: [f64; N_CYLINDERS],
    /// What the guard (and, for a safe excitation, the ramp, the slew and the soft workspace)
    /// made of it, before the envelope [%].
    pub guarded: [f64; N_CYLINDERS],
    /// The envelope's `ENVELOPE_*` bits per cylinder.
    pub envelope: [u32; N_CYLINDERS],
}

/// The excitation programme of a stack on one machine: its segments, the guard, the envelope
/// and (with `abort_on_envelope`) the safe layer. [`Programme::step`] is the tick; it does not
/// allocate until it aborts.
#[derive(Debug, Clone)]
pub struct Programme {
    period: f64,
    ramp_in_s: f64,
    segments: Vec<Segment>,
    guard: WorkspaceGuard,
    envelope: Envelope,
    safe: Option<Safe>,
    aborted: Option<String>,
}

impl Programme {
    /// The programme of `section` for `machine` at the period `period_s` [s], seeded by `seed`
    /// (segment i by `seed + 7919 i`); `operator_timeout_s`: the stack's `[operator]` dead-man.
    /// `file` names the stack in errors.
    pub fn new(
        section: &ExciterSection,
        machine: &MachineDescription,
        period_s: f64,
        seed: u64,
        operator_timeout_s: Option<f64>,
        file: &str,
    ) -> Result<Self> {
        let kin = Kinematics::new(machine);
        let mut segments = Vec::with_capacity(section.segments.len());
        let mut end = 0.0;
        for (i, seg) in section.segments.iter().enumerate() {
            let signal = Excitation::new(&seg.signal, seed.wrapping_add(i as u64 * 7919), period_s)
                .with_context(|| format!("{file}: field `exciter.segments[{i}].signal`"))?;
            let cylinders: Vec<&str> = seg
                .signal
                .cylinder_list()
                .iter()
                .map(|c| cylinder_name(*c))
                .collect();
            end += seg.duration_s;
            segments.push(Segment {
                start: end - seg.duration_s,
                end,
                signal,
                amplitude: seg.signal.amplitude(),
                what: format!(
                    "segment {} of {}: {} on {}",
                    i + 1,
                    section.segments.len(),
                    seg.signal.kind(),
                    cylinders.join(", ")
                ),
            });
        }
        let margin = section.guard_margin_m;
        let (guard, envelope, safe) = if section.abort_on_envelope {
            let limits = &machine.limits;
            let guard = WorkspaceGuard::new(&kin, machine.workspace.stroke_margin_m + margin)
                .with_return_percent(50.0_f64.min(limits.command_max_percent));
            let safe = Safe {
                soft: WorkspaceCheck::new(machine).with_margin(margin),
                hard: WorkspaceCheck::new(machine),
                // Rounding must never make a limited step exceed the envelope's limit.
                slew_per_tick: limits.slew_max_percent_per_s * period_s * (1.0 - 1e-9),
                last: [0.0; N_CYLINDERS],
            };
            (
                guard,
                Envelope::new(machine, period_s, operator_timeout_s),
                Some(safe),
            )
        } else {
            (
                WorkspaceGuard::new(&kin, margin),
                Envelope::new(machine, period_s, operator_timeout_s).with_margin(margin),
                None,
            )
        };
        Ok(Programme {
            period: period_s,
            ramp_in_s: section.ramp_in_s,
            segments,
            guard,
            envelope,
            safe,
            aborted: None,
        })
    }

    /// Takes in an operator message received at `now_ns`.
    pub fn offer_operator(&mut self, msg: &Operator, now_ns: u64) {
        self.envelope.offer_operator(msg, now_ns);
    }

    /// The programme's length [s].
    pub fn duration_s(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.end)
    }

    /// Why the excitation was aborted, once it was.
    pub fn aborted(&self) -> Option<&str> {
        self.aborted.as_deref()
    }

    /// The envelope's counts, as `name: n` (for the stop message).
    pub fn envelope_summary(&self) -> String {
        self.envelope.summary()
    }

    /// The commands of `tick` at the measured lengths `s` [m] at `now_ns`. After an abort (this
    /// tick's or an earlier one, [`Programme::aborted`] says why) every command is 0.
    pub fn step(&mut self, tick: u64, s: [f64; 3], now_ns: u64) -> Step {
        let t = tick as f64 * self.period;
        let mut step = Step::default();
        let seg = self.segments.iter_mut().position(|g| t < g.end);
        if let Some(i) = seg {
            let g = &mut self.segments[i];
            let into = t - g.start;
            step.raw = g.signal.sample(into);
            if self.safe.is_some() {
                // A multisine's peak is scaled on one period's samples: later periods may pass
                // it by a rounding error, which the envelope would clip (an abort).
                let a = g.amplitude;
                step.raw = step.raw.map(|u| u.clamp(-a, a));
            }
            if self.ramp_in_s > 0.0 && into < self.ramp_in_s {
                let k = into / self.ramp_in_s;
                step.raw = step.raw.map(|u| u * k);
            }
        }
        let mut u = self.guard.filter(s, step.raw);
        if let Some(safe) = &mut self.safe {
            for (c, u) in u.iter_mut().enumerate() {
                if safe.soft.blocks(s, c, *u) != 0 {
                    *u = 0.0;
                }
                // As the envelope's slew limit: away from 0 (from 0 after a reversal) at most
                // the slew per tick; toward 0 at once, so that stopping is never delayed.
                let base = if *u * safe.last[c] < 0.0 {
                    0.0
                } else {
                    safe.last[c]
                };
                if u.abs() > base.abs() && (*u - base).abs() > safe.slew_per_tick {
                    *u = base + safe.slew_per_tick.copysign(*u - base);
                }
            }
        }
        step.guarded = u;
        let mut violation: Option<(usize, u32)> = None;
        for (c, &wanted) in u.iter().enumerate() {
            let (applied, flags) = self.envelope.apply(c, s, wanted, now_ns);
            step.envelope[c] = flags;
            // The guard's command unless the envelope changed it (then flagged).
            step.u[c] = if flags != 0 { applied } else { wanted };
            if let Some(safe) = &mut self.safe {
                safe.last[c] = step.u[c];
                if flags & !PAUSES != 0 && violation.is_none() {
                    violation = Some((c, flags));
                }
            }
        }
        if let Some(safe) = &self.safe {
            if self.aborted.is_none() {
                let pose = safe.hard.check_pose(s).err();
                if pose.is_some() || violation.is_some() {
                    let what =
                        seg.map_or("after the programme", |i| self.segments[i].what.as_str());
                    let mut why =
                        format!("excitation aborted at t = {t:.2} s (tick {tick}, {what}): ");
                    if let Some((c, flags)) = violation {
                        why += &format!(
                            "the safety envelope had to change the {} command ({:.1} % → {:.1} %: {})",
                            cylinder_name(c),
                            u[c],
                            step.u[c],
                            bit_names(flags)
                        );
                        if flags & ENVELOPE_ESTOP != 0 {
                            why += ", the operator's emergency stop";
                        }
                        if pose.is_some() {
                            why += "; ";
                        }
                    }
                    if let Some(v) = pose {
                        why += &format!("the machine left its workspace: {v}");
                    }
                    why +=
                        ". Every command is 0 from this tick on; the machine stands where it is \
                            (move it back inside by hand; a larger exciter.guard_margin_m keeps a \
                            machine that overshoots further inside)";
                    self.aborted = Some(why);
                }
            }
        }
        if self.aborted.is_some() {
            step.u = [0.0; N_CYLINDERS];
            if let Some(safe) = &mut self.safe {
                safe.last = [0.0; N_CYLINDERS];
            }
        }
        step
    }
}

/// The names of the `ENVELOPE_*` bits set in `flags`, `, `-separated.
fn bit_names(flags: u32) -> String {
    ENVELOPE_BIT_NAMES
        .iter()
        .enumerate()
        .filter(|(b, _)| flags & (1 << b) != 0)
        .map(|(_, n)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Runs the exciter until SIGINT/SIGTERM, the programme's abort (an error naming the violation)
/// or the plant's end.
pub fn run(args: ExciterArgs) -> Result<()> {
    let stack = Stack::load(&args.common.stack)?;
    let file = args.common.stack.display().to_string();
    let section = stack
        .exciter
        .clone()
        .with_context(|| format!("{file}: the stack has no [exciter] section"))?;
    let machine = stack.machine().with_context(|| file.clone())?;
    stack.check_exciter(&machine, &file)?;
    let programme = Programme::new(
        &section,
        &machine,
        stack.period_s(),
        stack.run.seed,
        stack.operator.as_ref().map(|o| o.timeout_s()),
        &file,
    )?;

    let settings = stack.task_settings(args.common.process.as_deref(), args.common.lockstep)?;
    let domain = Domain::new(&args.common.domain)?;
    let exec = Executor::new(&domain, "exciter", settings)?;
    let rt = exec.runtime();
    let states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 8)?;
    let mut outs = Vec::with_capacity(N_CYLINDERS);
    for c in 0..N_CYLINDERS {
        outs.push(
            rt.publisher::<Command>(&command_service(c), ServiceQos::SINGLE)
                .with_context(|| format!("is a controller for `{}` running?", cylinder_name(c)))?,
        );
    }
    let mut task = ExciterTask {
        programme,
        operator: rt.polled_subscriber::<Operator>(OPERATOR, ServiceQos::SHARED, 4)?,
        outs,
    };
    let result = exec.run(states, &mut task);
    tracing::info!(
        envelope = %task.programme.envelope_summary(),
        "exciter stopped"
    );
    if let Some(why) = task.programme.aborted() {
        anyhow::bail!("{why}");
    }
    result?;
    Ok(())
}

/// The exciter's tick: the programme's commands for this instant on all three topics.
struct ExciterTask {
    programme: Programme,
    operator: Subscriber<Operator>,
    outs: Vec<Publisher<Command>>,
}

impl Task for ExciterTask {
    type Trigger = PlantState;

    fn tick(&mut self, st: &PlantState, at: &TickInfo) -> Result<(), TaskError> {
        let now = xcav_runtime::clock::now_ns();
        if let Some(op) = self.operator.latest()? {
            self.programme.offer_operator(&op, now);
        }
        let step = self.programme.step(st.header.tick, st.s, now);
        for (c, out) in self.outs.iter_mut().enumerate() {
            out.publish(Command {
                header: at.header(),
                u: step.u[c],
                u_ff: step.raw[c],
                u_fb: step.guarded[c] - step.raw[c],
                cylinder: c as u32,
                setpoint_tick: TICK_NONE,
                envelope: step.envelope[c],
                ..Command::default()
            })?;
        }
        match self.programme.aborted() {
            // The zeros of this tick are out; the run ends with the reason.
            Some(_) => Err("excitation aborted by the safety envelope".into()),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use excavator::{ExcitationConfig, Pose};
    use xcav_stack::ExcitationSegment;

    #[global_allocator]
    static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

    const DT: f64 = 0.01;

    fn aprbs(amplitude: f64, cylinders: Vec<usize>) -> ExcitationConfig {
        ExcitationConfig::Aprbs {
            hold_min: 0.3,
            hold_max: 1.0,
            amplitude,
            cylinders,
            zero_probability: 0.0,
        }
    }

    fn section(abort: bool, ramp_in_s: f64, signals: Vec<ExcitationConfig>) -> ExciterSection {
        ExciterSection {
            segments: signals
                .into_iter()
                .map(|signal| ExcitationSegment {
                    duration_s: 10.0,
                    signal,
                })
                .collect(),
            guard_margin_m: 0.05,
            ramp_in_s,
            abort_on_envelope: abort,
        }
    }

    /// A real machine's description: a ground plane, 60 % and 300 %/s.
    fn real_machine() -> MachineDescription {
        let mut m = MachineDescription::default_machine();
        m.workspace.ground_z_m = -2.0;
        m.limits.command_max_percent = 60.0;
        m.limits.slew_max_percent_per_s = 300.0;
        m
    }

    fn lengths(m: &MachineDescription, x: f64, z: f64) -> [f64; 3] {
        Kinematics::new(m)
            .inverse(Pose::new(x, z, -0.8))
            .expect("a reachable pose")
    }

    #[test]
    fn segments_ramp_in_and_commands_rise_no_faster_than_the_slew_limit() {
        let m = real_machine();
        let sec = section(true, 2.0, vec![aprbs(60.0, vec![0]), aprbs(60.0, vec![1])]);
        let mut p = Programme::new(&sec, &m, DT, 3, None, "s.toml").unwrap();
        let s = lengths(&m, 5.5, -1.0);
        let mut last = [0.0; 3];
        for k in 0..2000u64 {
            let step = p.step(k, s, 0);
            assert!(p.aborted().is_none(), "tick {k}: {:?}", p.aborted());
            let t = k as f64 * DT;
            let into = t % 10.0;
            if into < 2.0 {
                // The amplitude rises linearly over the first 2 s of each segment.
                let bound = 60.0 * into / 2.0 + 1e-9;
                assert!(
                    step.raw.iter().all(|u| u.abs() <= bound),
                    "tick {k}: {step:?}"
                );
            }
            for (c, &before) in last.iter().enumerate() {
                // Away from 0 at most 3 % per tick (300 %/s); toward 0 at once.
                let base = if step.u[c] * before < 0.0 {
                    0.0
                } else {
                    before
                };
                if step.u[c].abs() > base.abs() {
                    assert!((step.u[c] - base).abs() <= 3.0, "tick {k}: {step:?}");
                }
                assert_eq!(step.envelope[c], 0, "tick {k}: the envelope had to act");
            }
            // Per cylinder: only the segment's cylinder moves.
            let active = if t < 10.0 { 0 } else { 1 };
            assert!((0..3).all(|c| c == active || step.raw[c] == 0.0));
            last = step.u;
        }
    }

    /// Found on the example plant: a multisine at the machine's limit passed it by a rounding
    /// error in a later period, and the envelope's clipping aborted the collection.
    #[test]
    fn a_multisine_at_the_limit_stays_inside_it_in_every_period() {
        let m = real_machine();
        let ms = ExcitationConfig::Multisine {
            f_min: 0.05,
            f_max: 1.5,
            period: 20.0,
            amplitude: 60.0,
            cylinders: vec![0, 1, 2],
        };
        let mut sec = section(true, 0.0, vec![ms]);
        sec.segments[0].duration_s = 200.0;
        let mut p = Programme::new(&sec, &m, DT, 3, None, "s.toml").unwrap();
        let s = lengths(&m, 5.5, -1.0);
        let mut peak: f64 = 0.0;
        for k in 0..20_000 {
            let step = p.step(k, s, 0);
            peak = peak.max(step.raw.iter().fold(0.0, |a, u| a.max(u.abs())));
        }
        assert!(p.aborted().is_none(), "{:?}", p.aborted());
        assert!(peak <= 60.0 && peak > 59.9, "{peak}");
    }

    #[test]
    fn an_amplitude_beyond_the_machines_limit_aborts_at_the_first_command() {
        // check_exciter refuses it before anything starts; were it run anyway, the envelope's
        // clipping is a violation, not carried on at the edge.
        let m = real_machine();
        let sec = section(true, 0.0, vec![aprbs(90.0, vec![0, 1, 2])]);
        let mut p = Programme::new(&sec, &m, DT, 3, None, "s.toml").unwrap();
        let s = lengths(&m, 5.5, -1.0);
        let mut k = 0;
        while p.aborted().is_none() {
            let step = p.step(k, s, 0);
            if p.aborted().is_some() {
                assert_eq!(step.u, [0.0; 3]);
            }
            k += 1;
            assert!(k < 1000, "never aborted");
        }
        let why = p.aborted().unwrap();
        assert!(why.contains("command limit"), "{why}");
        assert!(
            why.contains("segment 1 of 1: aprbs on boom, arm, bucket"),
            "{why}"
        );
        // Zero from then on, whatever the programme says.
        for j in k..k + 300 {
            assert_eq!(p.step(j, s, 0).u, [0.0; 3]);
        }
    }

    #[test]
    fn the_guard_keeps_the_tcp_above_the_ground_and_a_pose_below_it_aborts() {
        let m = real_machine();
        let sec = section(true, 0.0, vec![aprbs(60.0, vec![0, 1, 2])]);
        let mut p = Programme::new(&sec, &m, DT, 3, None, "s.toml").unwrap();
        // Inside the guard's band (ground −2.0, margin 0.05): nothing may lower the TCP.
        let s = lengths(&m, 5.5, -1.97);
        let kin = Kinematics::new(&m);
        let j = kin.cylinder_jacobian(s).unwrap();
        for k in 0..500 {
            let step = p.step(k, s, 0);
            assert!(p.aborted().is_none(), "{:?}", p.aborted());
            for c in 0..3 {
                assert!(
                    j[(1, c)] * step.u[c] >= -1e-6,
                    "tick {k}: cylinder {c} lowers the TCP ({step:?})"
                );
            }
        }
        // Below the ground itself (an overshoot beyond the margin): aborted, naming it.
        let below = lengths(&m, 5.5, -2.02);
        let step = p.step(500, below, 0);
        assert_eq!(step.u, [0.0; 3]);
        let why = p.aborted().expect("aborted");
        assert!(why.contains("below the ground plane"), "{why}");
        assert!(why.contains("workspace.ground_z_m"), "{why}");
        assert!(why.contains("t = 5.00 s (tick 500"), "{why}");
    }

    #[test]
    fn the_emergency_stop_aborts_and_a_released_enable_only_pauses() {
        let m = real_machine();
        let sec = section(true, 0.0, vec![aprbs(60.0, vec![0, 1, 2])]);
        let mut p = Programme::new(&sec, &m, DT, 3, Some(0.2), "s.toml").unwrap();
        let s = lengths(&m, 5.5, -1.0);
        const MS: u64 = 1_000_000;
        let op = |seq, enable, estop| Operator {
            header: Header {
                seq,
                ..Header::default()
            },
            enable,
            estop,
        };
        // No enable: paused (0, flagged), not aborted.
        for k in 0..50 {
            let step = p.step(k, s, k * 10 * MS);
            assert_eq!(step.u, [0.0; 3]);
            assert!(step.envelope.iter().all(|f| *f == ENVELOPE_DISABLED));
        }
        assert!(p.aborted().is_none());
        for k in 50..150 {
            p.offer_operator(&op(k, 1, 0), k * 10 * MS);
            p.step(k, s, k * 10 * MS);
        }
        assert!(p.aborted().is_none(), "{:?}", p.aborted());
        assert!(p.step(150, s, 1500 * MS).u.iter().any(|u| *u != 0.0));
        p.offer_operator(&op(151, 1, 1), 1510 * MS);
        assert_eq!(p.step(151, s, 1510 * MS).u, [0.0; 3]);
        let why = p.aborted().expect("aborted");
        assert!(
            why.contains("e-stop") && why.contains("emergency stop"),
            "{why}"
        );
    }

    #[test]
    fn the_golden_collection_is_unchanged_by_the_safe_layer() {
        // Off: no ramp, no slew, the envelope shrunk by the margin, as before.
        let m = MachineDescription::default_machine();
        let sec = section(false, 0.0, vec![aprbs(100.0, vec![0, 1, 2])]);
        let mut p = Programme::new(&sec, &m, DT, 3, None, "s.toml").unwrap();
        let mut e = Excitation::new(&aprbs(100.0, vec![0, 1, 2]), 3, DT).unwrap();
        let s = lengths(&m, 5.5, -1.0);
        let mut jumps = 0;
        let mut last = [0.0; 3];
        for k in 0..1000 {
            let step = p.step(k, s, 0);
            assert_eq!(step.u, e.sample(k as f64 * DT), "tick {k}");
            jumps += (0..3)
                .filter(|c| (step.u[*c] - last[*c]).abs() > 50.0)
                .count();
            last = step.u;
        }
        assert!(jumps > 5, "full steps pass: {jumps}");
        assert!(p.aborted().is_none());
    }

    #[test]
    fn a_tick_allocates_nothing() {
        let m = real_machine();
        let sec = section(
            true,
            1.0,
            vec![
                aprbs(60.0, vec![0]),
                ExcitationConfig::Multisine {
                    f_min: 0.1,
                    f_max: 1.0,
                    period: 10.0,
                    amplitude: 50.0,
                    cylinders: vec![0, 1, 2],
                },
            ],
        );
        let mut p = Programme::new(&sec, &m, DT, 3, None, "s.toml").unwrap();
        let s = lengths(&m, 5.5, -1.0);
        let (_, n) = testkit::count_allocations(|| {
            for k in 0..2500 {
                p.step(k, s, k * 10_000_000);
            }
        });
        assert_eq!(n, 0);
    }
}
