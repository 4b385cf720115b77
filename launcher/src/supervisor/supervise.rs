//! Readiness and supervision: every process reports READY, then the run goes on until the
//! plant finishes, a critical process dies or hangs, or a signal arrives.

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use shm_types::{
    command_service, cylinder_name, Header, PlantState, RunControl, Status, TickDone, N_CYLINDERS,
    PLANT_STATE, RUN_START, STATE_DONE, STATE_READY, TICK_DONE,
};
use xcav_runtime::{Domain, Runtime, ServiceQos};
use xcav_stack::{Clock, Role, Stack};

use super::decide::{decide, Decision, Event, Phase};
use super::process::{check_children, Running};
use super::ready::{ready_match, Candidate};
use crate::process_tree;
use crate::watchdog::{self, Hang, Watchdog};

/// How a supervised run ended.
pub(super) enum Outcome {
    /// The plant finished.
    Finished,
    /// A signal stopped the launcher.
    Interrupted,
}

/// Every cylinder has a process publishing its commands once all are ready, unless the stack
/// names it in `plant.uncommanded`: otherwise the plant would hold it in the safe state all run
/// while the run reported success.
fn check_commanders(stack: &Stack, domain: &Domain) -> Result<()> {
    let topics = xcav_runtime::introspect::topics(domain)?;
    for c in 0..N_CYLINDERS {
        let service = command_service(c);
        let publishers = topics
            .iter()
            .find(|t| t.name == service)
            .and_then(|t| t.publishers)
            .unwrap_or(0);
        let on_purpose = stack
            .plant
            .uncommanded
            .iter()
            .any(|u| u == cylinder_name(c));
        if publishers == 0 && !on_purpose {
            bail!(
                "no process publishes `{service}`: the {} would stay in the safe state for the \
                 whole run (name it in `plant.uncommanded` if that is intended)",
                cylinder_name(c)
            );
        }
    }
    Ok(())
}

pub(super) fn supervise(
    stack: &Stack,
    rt: &Runtime,
    statuses: &mut xcav_runtime::Subscriber<Status>,
    control: &mut xcav_runtime::Publisher<RunControl>,
    procs: &mut [Running],
) -> Result<Outcome> {
    // 1. Readiness: every process reports STATE_READY (matched by pid or process group, so any
    //    executable and any wrapper works; see `ready_match`).
    let deadline = Instant::now() + Duration::from_secs_f64(stack.run.ready_timeout_s);
    let mut unmatched: Vec<String> = Vec::new();
    while procs.iter().any(|p| p.ready.is_none()) {
        if rt.shutdown().requested() {
            return Ok(Outcome::Interrupted);
        }
        check_children(procs, Phase::Starting)?;
        if Instant::now() > deadline {
            let waiting: Vec<&str> = procs
                .iter()
                .filter(|p| p.ready.is_none())
                .map(|p| p.spec.name.as_str())
                .collect();
            let event = Event::ReadyTimeout {
                timeout_s: stack.run.ready_timeout_s,
                waiting: &waiting,
                strays: &unmatched,
            };
            if let Decision::Fail(why) = decide(Phase::Starting, &event) {
                bail!("{why}");
            }
        }
        while let Some(st) = statuses.recv_timeout(Duration::from_millis(20))? {
            if st.state == STATE_READY {
                let candidates: Vec<Candidate> = procs
                    .iter()
                    .map(|p| Candidate {
                        pid: p.child.id(),
                        ready: p.ready.is_some(),
                        role: p.spec.role,
                    })
                    .collect();
                let group = process_tree::group_of(st.pid);
                match ready_match(&candidates, st.pid, group, st.role.as_str()) {
                    Some(i) => procs[i].ready = Some(st),
                    None => {
                        let stray = format!(
                            "pid {} (role `{}`, process group {})",
                            st.pid,
                            st.role.as_str(),
                            group.map_or("unknown".to_string(), |g| g.to_string())
                        );
                        if !unmatched.contains(&stray) {
                            tracing::warn!("a READY matched no process of the stack: {stray}");
                            unmatched.push(stray);
                        }
                    }
                }
            }
        }
    }
    check_commanders(stack, rt.domain())?;
    control.publish(RunControl {
        header: Header::default(),
        command: RUN_START,
        participants: stack.lockstep_participants() as u32,
    })?;
    tracing::info!(
        processes = procs.len(),
        domain = rt.domain().name(),
        "stack running"
    );
    // 2. Supervision until the plant finishes, a critical process dies or hangs, or a signal
    //    arrives.
    let mut states = rt.polled_subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 64)?;
    let mut acks = rt.polled_subscriber::<TickDone>(TICK_DONE, ServiceQos::SHARED, 256)?;
    // In lockstep the plant drops a silent participant after the barrier timeout and runs on
    // (the contract); the watchdog looks only after that.
    let lockstep_grace = if stack.run.clock == Clock::Lockstep {
        stack.run.barrier_timeout_s
    } else {
        0.0
    };
    let mut watchdog = Watchdog::new(Duration::from_secs_f64(
        stack.run.hang_timeout_s + lockstep_grace,
    ));
    // Participants are named by their role (`TickDone::participant`, `Status::role`).
    let role_of = |p: &Running| p.ready.map(|r| r.role.as_str().to_string());
    let mut reported: Vec<String> = Vec::new();
    loop {
        if rt.shutdown().requested() {
            return Ok(Outcome::Interrupted);
        }
        if check_children(procs, Phase::Running)? {
            return Ok(Outcome::Finished);
        }
        for p in procs.iter().filter(|p| p.exit.is_some()) {
            if let Some(role) = role_of(p) {
                watchdog.forget(&role);
            }
        }
        let now = Instant::now();
        while let Some(st) = statuses.try_recv()? {
            let is_plant = procs
                .iter()
                .any(|p| p.spec.role == Role::Plant && p.ready.is_some_and(|r| r.pid == st.pid));
            if is_plant && st.state == STATE_DONE {
                watchdog.finish();
            }
        }
        while let Some(st) = states.try_recv()? {
            watchdog.state(st.header.tick, now);
        }
        while let Some(a) = acks.try_recv()? {
            watchdog.ack(a.participant.as_str(), a.header.tick, now);
        }
        for hang in watchdog.check(now) {
            let (name, what) = match &hang {
                Hang::Participant {
                    name,
                    last_tick,
                    plant_tick,
                    silent,
                } => (
                    name.clone(),
                    format!(
                        "no tick acknowledged for {:.1} s (last: tick {last_tick}; the plant is at \
                         tick {plant_tick})",
                        silent.as_secs_f64()
                    ),
                ),
                Hang::Plant { last_tick, silent } => {
                    let name = procs
                        .iter()
                        .find(|p| p.spec.role == Role::Plant)
                        .map_or("plant".to_string(), |p| p.spec.name.clone());
                    (
                        name,
                        format!(
                            "no state published for {:.1} s (last: tick {last_tick}) although \
                             every participant acknowledged it",
                            silent.as_secs_f64()
                        ),
                    )
                }
            };
            if reported.contains(&name) {
                continue;
            }
            reported.push(name.clone());
            let p = procs
                .iter()
                .find(|p| p.spec.name == name || role_of(p).as_deref() == Some(name.as_str()));
            let os = p
                .and_then(|p| watchdog::os_state(p.child.id()))
                .map_or(String::new(), |s| format!("; {s}"));
            let pid = p.map_or(String::new(), |p| format!(" (pid {})", p.child.id()));
            // The process's name in the stack file (its role may differ).
            let name = p.map_or(name, |p| p.spec.name.clone());
            let what = format!("process `{name}`{pid} stopped responding: {what}{os}");
            let event = Event::Hang {
                who: p.map(Running::member),
                what: &what,
            };
            match decide(Phase::Running, &event) {
                Decision::Fail(why) => bail!("{why}"),
                Decision::Warn(why) => tracing::warn!("{why}"),
                _ => {}
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
