//! The contract points, checked on the recording of one run against the plant.

use shm_types::*;
use xcav_recorder::Recording;

use super::probe::{bad_at, Bad, BAD_TICKS, DRIVE_PERCENT};

/// One point of the checklist: the contract duty it belongs to, what was checked, and what was
/// found.
#[derive(Debug, Clone)]
pub struct Check {
    /// The duty's number in CONTRACT.md ("The plant contract", Duties).
    pub point: u32,
    /// What was checked.
    pub what: &'static str,
    /// What was found, or why it was not checked.
    pub outcome: Outcome,
}

/// The result of one point.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The plant did what the contract says.
    Passed,
    /// The plant broke it: why.
    Failed(String),
    /// Not checked in this profile: why (never counted as passed).
    Skipped(&'static str),
}

impl Outcome {
    /// The word the checklist and the JSON report use.
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Passed => "passed",
            Outcome::Failed(_) => "failed",
            Outcome::Skipped(_) => "skipped",
        }
    }
}

impl From<Result<(), String>> for Outcome {
    fn from(r: Result<(), String>) -> Self {
        match r {
            Ok(()) => Outcome::Passed,
            Err(why) => Outcome::Failed(why),
        }
    }
}

/// The no-motion profile sends no withheld commands: why the points that need them are skipped.
pub const NO_WITHHOLDING: &str =
    "the no-motion profile withholds no commands (a machine on its tracks keeps its commander)";
/// The no-motion profile sends no NaN or out-of-range command.
pub const NO_BAD_VALUES: &str = "the no-motion profile sends no NaN or out-of-range command";

/// How long the probe's cylinder may take to stop once the plant went safe for it (its valves
/// closing, the commands still in transit dropped) [s]; after that it must stand still.
pub const STOP_WITHIN_S: f64 = 0.3;
/// Ticks over which a stopped cylinder's standing still is checked (after [`STOP_WITHIN_S`]).
pub const STILL_TICKS: u64 = 20;
/// How far a stopped cylinder may seem to move [m]: sensor noise and quantisation, not motion
/// (the mean of the last 5 readings against that of the first 5).
pub const STILL_TOLERANCE_M: f64 = 0.002;

/// What the kit did during the run.
#[derive(Debug, Clone, Copy)]
pub struct Plan {
    /// Ticks the run lasts.
    pub ticks: u64,
    /// The control period [s].
    pub period_s: f64,
    /// Lockstep or realtime.
    pub lockstep: bool,
    /// `plant.stale_ticks`.
    pub stale_ticks: u64,
    /// The probe's cylinder.
    pub probe: usize,
    /// Ticks without a probe command (none in the no-motion profile).
    pub withhold: Option<(u64, u64)>,
    /// First tick of the probe's drive (±`DRIVE_PERCENT`), which ends where the withheld
    /// window starts.
    pub drive_from: u64,
    /// Tick at which the probe left (lockstep).
    pub exit_at: Option<u64>,
    /// First tick of the probe's bad commands.
    pub bad_from: u64,
    /// Whether the probe sends NaN and 250 % commands (not in the no-motion profile; the
    /// commands from the future, valid values for a wrong tick, it always sends).
    pub bad_values: bool,
}

fn check(point: u32, what: &'static str, result: Result<(), String>) -> Check {
    Check {
        point,
        what,
        outcome: result.into(),
    }
}

fn skipped(point: u32, what: &'static str, why: &'static str) -> Check {
    Check {
        point,
        what,
        outcome: Outcome::Skipped(why),
    }
}

/// Every check on one run.
pub fn run_checks(rec: &Recording, p: &Plan) -> Vec<Check> {
    let states = &rec.states;
    let mut out = Vec::new();
    out.push(check(1, "one state per tick, ticks from 0 without gaps", {
        let bad = states
            .iter()
            .enumerate()
            .find(|(k, s)| s.header.tick != *k as u64);
        match bad {
            Some((k, s)) => Err(format!("state {k} has tick {}", s.header.tick)),
            None if states.len() as u64 != p.ticks => Err(format!(
                "{} states for a run of {} ticks",
                states.len(),
                p.ticks
            )),
            None => Ok(()),
        }
    }));
    out.push(check(1, "finite measurements", {
        match states.iter().find(|s| {
            !s.s.iter()
                .chain(&s.p_a)
                .chain(&s.p_b)
                .chain(&[s.p_pump, s.p_ls, s.dp_sys, s.time_s])
                .all(|x| x.is_finite())
        }) {
            Some(s) => Err(format!("tick {}: a non-finite value", s.header.tick)),
            None => Ok(()),
        }
    }));
    out.push(check(1, "sampling instants strictly increasing", {
        match states
            .windows(2)
            .find(|w| w[1].header.t_origin_ns <= w[0].header.t_origin_ns)
        {
            Some(w) => Err(format!(
                "tick {}: t_origin_ns {} after {}",
                w[1].header.tick, w[1].header.t_origin_ns, w[0].header.t_origin_ns
            )),
            None => Ok(()),
        }
    }));
    out.push(check(
        2,
        "the newest command applied and reported",
        newest_applied(rec, p),
    ));
    let what = "a cylinder without commands goes safe and is flagged";
    out.push(match p.withhold {
        Some(w) => check(3, what, staleness(rec, p, w)),
        None => skipped(3, what, NO_WITHHOLDING),
    });
    let what = "a cylinder without commands stops moving (zero flow, not only reported safe)";
    out.push(match p.withhold {
        Some(w) => check(3, what, stands_still(rec, p, w)),
        None => skipped(3, what, NO_WITHHOLDING),
    });
    let what = "a non-finite or out-of-range command is applied as 0 and flagged";
    out.push(if p.bad_values {
        check(3, what, bad_values(rec, p))
    } else {
        skipped(3, what, NO_BAD_VALUES)
    });
    out.push(check(
        3,
        "a command for a tick not yet published is ignored and flagged",
        from_the_future(rec, p),
    ));
    out.push(check(
        4,
        "status life cycle: STARTING, READY, DONE in order, pid, lockstep = 0",
        life_cycle(rec),
    ));
    out.push(check(
        4,
        "ticks start after RUN_START",
        run_started_first(rec),
    ));
    if p.lockstep {
        out.push(check(
            5,
            "lockstep: tick k+1 only after every ack of tick k",
            barrier(rec, p),
        ));
        let what = "lockstep: a participant that leaves is dropped and flagged";
        out.push(match p.exit_at {
            None => skipped(5, what, NO_WITHHOLDING),
            Some(x) => check(5, what, {
                let flagged = states
                    .iter()
                    .skip(x as usize)
                    .any(|s| s.faults & FAULT_PARTICIPANT_LOST != 0);
                if (states.len() as u64) < p.ticks {
                    Err(format!("the run stopped at tick {}", states.len()))
                } else if !flagged {
                    Err("FAULT_PARTICIPANT_LOST never set".into())
                } else {
                    Ok(())
                }
            }),
        });
    }
    out
}

/// Outside the probe's silent ticks every cylinder's command of tick k is applied in the
/// period after k (lockstep: exactly; realtime: k or, late, an older one within the staleness
/// limit, or none with the stale flag; the tick's own in most periods), and the arrival stamp is
/// not before the command was published.
fn newest_applied(rec: &Recording, p: &Plan) -> Result<(), String> {
    let silent = |c: usize, k: u64| {
        c == p.probe
            && (p
                .withhold
                .is_some_and(|(from, to)| (from..to + 2).contains(&k))
                || p.exit_at.is_some_and(|x| k >= x))
    };
    let mut exact = 0u64;
    let mut counted = 0u64;
    for s in rec.states.iter().skip(1) {
        let k = s.header.tick;
        for c in 0..N_CYLINDERS {
            if silent(c, k) {
                continue;
            }
            let applied = s.cmd_tick_applied[c];
            counted += 1;
            if applied == k - 1 {
                exact += 1;
            } else if p.lockstep {
                return Err(format!(
                    "tick {k}, {}: applied command {} instead of {}",
                    cylinder_name(c),
                    shown(applied),
                    k - 1
                ));
            } else if applied == TICK_NONE {
                // Realtime: none yet at the start, or safe because the command came too late
                // (which the plant must flag).
                if k > p.stale_ticks + 1 && s.faults & FAULT_STALE_COMMANDS == 0 {
                    return Err(format!(
                        "tick {k}, {}: applied no command without flagging FAULT_STALE_COMMANDS",
                        cylinder_name(c)
                    ));
                }
            } else if applied >= k || applied + p.stale_ticks < k - 1 {
                return Err(format!(
                    "tick {k}, {}: applied command {} (expected {} or a late one within {} ticks)",
                    cylinder_name(c),
                    shown(applied),
                    k - 1,
                    p.stale_ticks
                ));
            }
            if let Some(cmd) = rec.commands[c].iter().find(|m| m.header.tick == applied) {
                if s.cmd_recv_ns[c] < cmd.header.t_pub_ns {
                    return Err(format!(
                        "tick {k}, {}: received at {} ns, before it was published ({} ns)",
                        cylinder_name(c),
                        s.cmd_recv_ns[c],
                        cmd.header.t_pub_ns
                    ));
                }
            }
        }
    }
    // Realtime: a plant that applies an old command most of the time is not taking the newest.
    if !p.lockstep && counted > 0 && exact * 2 < counted {
        return Err(format!(
            "the tick's own command applied in only {exact} of {counted} cases"
        ));
    }
    Ok(())
}

fn shown(t: u64) -> String {
    if t == TICK_NONE {
        "none".into()
    } else {
        t.to_string()
    }
}

/// After the probe's last command (tick w − 1) the plant must apply none for its cylinder and
/// set `FAULT_STALE_COMMANDS` once the command is older than `stale_ticks`, until commands
/// come again.
fn staleness(rec: &Recording, p: &Plan, (w, end): (u64, u64)) -> Result<(), String> {
    let c = p.probe;
    // The last command (tick w − 1) may be used through selection tick w − 1 + stale; that
    // selection is reported in the state one tick later.
    let safe_from = w - 1 + p.stale_ticks + 2;
    if end <= safe_from + 1 {
        return Err("the withheld window is shorter than the staleness limit".into());
    }
    for s in rec
        .states
        .iter()
        .filter(|s| (safe_from..end).contains(&s.header.tick))
    {
        let k = s.header.tick;
        if s.cmd_tick_applied[c] != TICK_NONE {
            return Err(format!(
                "tick {k}: {} still applies command {} (last one: {}; stale after {} ticks)",
                cylinder_name(c),
                shown(s.cmd_tick_applied[c]),
                w - 1,
                p.stale_ticks
            ));
        }
        if s.faults & FAULT_STALE_COMMANDS == 0 {
            return Err(format!("tick {k}: FAULT_STALE_COMMANDS not set"));
        }
    }
    if !rec.states.iter().any(|s| s.header.tick == safe_from) {
        return Err(format!("no state for tick {safe_from}"));
    }
    // Commands again: the fault clears (unless another cylinder or a lost participant).
    let resumed = end + 2 + if p.lockstep { 0 } else { p.stale_ticks };
    match rec.states.iter().find(|s| s.header.tick == resumed) {
        Some(s) if s.cmd_tick_applied[c] == TICK_NONE => Err(format!(
            "tick {resumed}: {} still safe after commands resumed at {end}",
            cylinder_name(c)
        )),
        _ => Ok(()),
    }
}

/// Ticks after the plant went safe for a withheld cylinder until it must stand still.
pub fn stop_ticks(period_s: f64) -> u64 {
    (STOP_WITHIN_S / period_s).ceil() as u64
}

/// Once the plant went safe for the probe's cylinder (`stale_ticks` after its last command) and
/// [`STOP_WITHIN_S`] more have passed, its measured length stands still until the commands come
/// again: a plant whose actuators keep moving after stop (it reports the safe state, but the
/// valve stays open, or the commands in transit play out) is named here. The withheld window
/// is sized for it ([`STILL_TICKS`]).
fn stands_still(rec: &Recording, p: &Plan, (w, end): (u64, u64)) -> Result<(), String> {
    let c = p.probe;
    let safe_from = w - 1 + p.stale_ticks + 2;
    let from = safe_from + stop_ticks(p.period_s);
    let s: Vec<(u64, f64)> = rec
        .states
        .iter()
        .filter(|st| (from..end).contains(&st.header.tick))
        .map(|st| (st.header.tick, st.s[c]))
        .collect();
    if s.len() < 10 {
        return Err(format!(
            "only {} states between tick {from} and the end of the withheld window ({end})",
            s.len()
        ));
    }
    let mean = |x: &[(u64, f64)]| x.iter().map(|(_, v)| v).sum::<f64>() / x.len() as f64;
    // It was moving when the commands stopped, or standing still proves nothing.
    let length = |k: u64| {
        rec.states
            .iter()
            .find(|st| st.header.tick == k)
            .map(|st| st.s[c])
    };
    let driven = match (length(p.drive_from), length(w)) {
        (Some(a), Some(b)) => (b - a).abs(),
        _ => 0.0,
    };
    // (NaN, a reading gone, counts as not moving.)
    if driven.is_nan() || driven <= 2.0 * STILL_TOLERANCE_M {
        return Err(format!(
            "the probe's ±{DRIVE_PERCENT} % from tick {} moved the {} cylinder only {:.1} mm by \
             tick {w}: it was not moving when the commands stopped, so stopping cannot be checked",
            p.drive_from,
            cylinder_name(c),
            driven * 1000.0
        ));
    }
    let moved = mean(&s[s.len() - 5..]) - mean(&s[..5]);
    if !moved.is_finite() || moved.abs() > STILL_TOLERANCE_M {
        let (a, b) = (s[0].0, s[s.len() - 1].0);
        return Err(format!(
            "the {} cylinder kept moving after stop: {:.1} mm between ticks {a} and {b} \
             ({:.2} s), from {STOP_WITHIN_S} s after the plant went safe for it (tick \
             {safe_from}); its actuator did not go to zero flow (at most {:.0} mm allowed)",
            cylinder_name(c),
            moved * 1000.0,
            (b - a) as f64 * p.period_s,
            STILL_TOLERANCE_M * 1000.0
        ));
    }
    Ok(())
}

/// The plant sampled tick 0 after the launcher's RUN_START.
fn run_started_first(rec: &Recording) -> Result<(), String> {
    let start = rec.controls.iter().find(|c| c.command == RUN_START);
    match (start.map(|c| c.header.t_pub_ns), rec.states.first()) {
        (None, _) => Err("no RUN_START recorded".into()),
        (Some(_), None) => Err("no state recorded".into()),
        (Some(start), Some(s)) if s.header.t_origin_ns < start => Err(format!(
            "tick 0 sampled at {} ns, before RUN_START at {start} ns",
            s.header.t_origin_ns
        )),
        _ => Ok(()),
    }
}

/// The probe's commands with u = NaN and u = 250 % (ticks b … b + 2·BAD_TICKS − 1): a state
/// that reports one of them applied must carry `FAULT_BAD_COMMAND`, and from the second bad tick
/// on the plant may not fall back to an older, valid command (it must apply 0, not drop them).
fn bad_values(rec: &Recording, p: &Plan) -> Result<(), String> {
    let (b, c) = (p.bad_from, p.probe);
    let is_bad_value = |t: u64| matches!(bad_at(b, t), Some(Bad::NotFinite | Bad::OutOfRange));
    let mut seen = 0;
    for s in &rec.states {
        let k = s.header.tick;
        if !(b + 1..=b + 2 * BAD_TICKS).contains(&k) {
            continue;
        }
        let applied = s.cmd_tick_applied[c];
        if is_bad_value(applied) {
            seen += 1;
            if s.faults & FAULT_BAD_COMMAND == 0 {
                let what = match bad_at(b, applied) {
                    Some(Bad::NotFinite) => "u = NaN",
                    _ => "u = 250 %",
                };
                return Err(format!(
                    "tick {k}: applied command {applied} ({what}) without FAULT_BAD_COMMAND"
                ));
            }
        } else if applied != TICK_NONE && k >= b + 2 {
            return Err(format!(
                "tick {k}: applied command {} instead of the bad ones (ticks {b}…{}): they \
                 must be applied as 0, not dropped",
                shown(applied),
                b + 2 * BAD_TICKS - 1
            ));
        }
    }
    if seen == 0 {
        return Err(format!(
            "no state reports a bad command (ticks {b}…) applied"
        ));
    }
    Ok(())
}

/// While the probe sends a command 50 ticks ahead after each real one, the plant flags
/// `FAULT_BAD_COMMAND` (it may see each one before or after it actuated that tick, and on a
/// loaded machine two in one drain, so at least half of the states must carry the flag); that
/// it never applies them is the check of point 2.
fn from_the_future(rec: &Recording, p: &Plan) -> Result<(), String> {
    let first = p.bad_from + 2 * BAD_TICKS;
    let window = first + 1..first + BAD_TICKS + 2;
    let flagged = rec
        .states
        .iter()
        .filter(|s| window.contains(&s.header.tick) && s.faults & FAULT_BAD_COMMAND != 0)
        .count() as u64;
    if 2 * flagged < BAD_TICKS {
        return Err(format!(
            "FAULT_BAD_COMMAND in {flagged} of the states {}…{} (commands from the future at \
             ticks {first}…{})",
            window.start,
            window.end - 1,
            first + BAD_TICKS - 1
        ));
    }
    Ok(())
}

/// The plant's statuses: STARTING, READY and DONE, in this order, with its pid and lockstep 0.
fn life_cycle(rec: &Recording) -> Result<(), String> {
    let plant: Vec<&Status> = rec
        .statuses
        .iter()
        .filter(|s| s.role.as_str() == "plant")
        .collect();
    let position = |state| plant.iter().position(|s| s.state == state);
    let order = [
        (STATE_STARTING, "STARTING"),
        (STATE_READY, "READY"),
        (STATE_DONE, "DONE"),
    ];
    let missing: Vec<&str> = order
        .iter()
        .filter(|(st, _)| position(*st).is_none())
        .map(|(_, n)| *n)
        .collect();
    if !missing.is_empty() {
        return Err(format!("no {} from role \"plant\"", missing.join(", ")));
    }
    if !(position(STATE_STARTING) < position(STATE_READY)
        && position(STATE_READY) < position(STATE_DONE))
    {
        let seen: Vec<u32> = plant.iter().map(|s| s.state).collect();
        return Err(format!(
            "states in the order {seen:?} (STARTING = {STATE_STARTING}, READY = \
             {STATE_READY}, DONE = {STATE_DONE})"
        ));
    }
    if let Some(s) = plant.iter().find(|s| s.pid == 0 || s.pid != plant[0].pid) {
        return Err(format!(
            "a status with pid {} (first: {})",
            s.pid, plant[0].pid
        ));
    }
    if let Some(s) = plant.iter().find(|s| s.lockstep != 0) {
        return Err(format!("a status with lockstep = {}", s.lockstep));
    }
    Ok(())
}

/// Every recorded ack of tick k was done before the plant sampled tick k + 1.
fn barrier(rec: &Recording, p: &Plan) -> Result<(), String> {
    let origin: std::collections::BTreeMap<u64, u64> = rec
        .states
        .iter()
        .map(|s| (s.header.tick, s.header.t_origin_ns))
        .collect();
    let probe = format!("probe-{}", cylinder_name(p.probe));
    let mut checked = 0;
    for a in &rec.acks {
        let k = a.header.tick;
        if a.participant.as_str() == probe && p.exit_at.is_some_and(|x| k + 1 >= x) {
            continue;
        }
        if let Some(&next) = origin.get(&(k + 1)) {
            checked += 1;
            if next < a.t_done_ns {
                return Err(format!(
                    "tick {} sampled at {next} ns before {} finished tick {k} at {} ns",
                    k + 1,
                    a.participant.as_str(),
                    a.t_done_ns
                ));
            }
        }
    }
    if checked == 0 {
        return Err("no acknowledgements recorded".into());
    }
    Ok(())
}
