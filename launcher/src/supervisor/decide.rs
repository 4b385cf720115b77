//! The supervise loop's decisions, as a pure function of what happened: what the launcher does
//! when a process exits, hangs or is late to report READY, when the plant dies or ends the
//! run. [`super::supervise`] gathers the events from the OS and the domain and acts
//! on the decision; the tests below pin each rule.

use xcav_stack::Role;

/// The phase of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Phase {
    /// Waiting for every process to report READY.
    Starting,
    /// The run was started (`RUN_START` sent).
    Running,
}

/// A process as the decisions see it: its stack entry's name, role and criticality.
#[derive(Debug, Clone, Copy)]
pub(super) struct Member<'a> {
    /// Its `[[process]]` name.
    pub(super) name: &'a str,
    /// Its role in the stack.
    pub(super) role: Role,
    /// Whether its failure stops the stack.
    pub(super) critical: bool,
}

/// What happened.
#[derive(Debug)]
pub(super) enum Event<'a> {
    /// A process exited with `status` (its text, e.g. `exit status: 1`).
    Exited {
        /// Who.
        who: Member<'a>,
        /// Exit status 0.
        success: bool,
        /// The status as the OS reported it.
        status: &'a str,
    },
    /// The watchdog found a process silent (`who`: the stack's entry it belongs to, if any).
    Hang {
        /// Who.
        who: Option<Member<'a>>,
        /// What the launcher says of it: "process `x` (pid 1) stopped responding: …".
        what: &'a str,
    },
    /// The ready timeout passed with `waiting` not ready; `strays`: READY reports that matched
    /// no process.
    ReadyTimeout {
        /// `run.ready_timeout_s`.
        timeout_s: f64,
        /// The processes not ready.
        waiting: &'a [&'a str],
        /// READY reports from outside the stack.
        strays: &'a [String],
    },
}

/// What the launcher does.
#[derive(Debug, PartialEq)]
pub(super) enum Decision {
    /// Go on, logging a warning.
    Warn(String),
    /// The run is over: the plant finished it.
    Finished,
    /// The run failed: stop the stack with this error.
    Fail(String),
}

/// The decision on `event` in `phase`.
pub(super) fn decide(phase: Phase, event: &Event) -> Decision {
    match event {
        Event::Exited {
            who,
            success,
            status,
        } => {
            if who.role == Role::Plant && *success && phase == Phase::Running {
                // The plant ends the run when its plan is done.
                Decision::Finished
            } else if who.critical {
                Decision::Fail(format!(
                    "critical process `{}` exited ({status}){}",
                    who.name,
                    if phase == Phase::Starting {
                        " during start-up"
                    } else {
                        ""
                    }
                ))
            } else {
                Decision::Warn(format!(
                    "non-critical process `{}` exited ({status}); the stack continues",
                    who.name
                ))
            }
        }
        Event::Hang { who, what } => match who {
            Some(m) if !m.critical => {
                Decision::Warn(format!("non-critical {what}; the stack continues"))
            }
            // A silent critical process, or one the launcher cannot place (a participant
            // role no process reported), stops the stack.
            _ => Decision::Fail(what.to_string()),
        },
        Event::ReadyTimeout {
            timeout_s,
            waiting,
            strays,
        } => {
            let strays = if strays.is_empty() {
                String::new()
            } else {
                format!(
                    "; READY came from {}, which is none of the stack's processes nor in their \
                     process groups (a plant started through a wrapper that starts a new \
                     session or runs elsewhere must report role `plant`)",
                    strays.join(", ")
                )
            };
            Decision::Fail(format!(
                "processes not ready after {timeout_s} s (`run.ready_timeout_s`): {}{strays}",
                waiting.join(", ")
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLANT: Member = Member {
        name: "plant",
        role: Role::Plant,
        critical: true,
    };
    const CTRL: Member = Member {
        name: "ctrl-boom",
        role: Role::ControllerBoom,
        critical: true,
    };
    const LEARNER: Member = Member {
        name: "learner",
        role: Role::Participant,
        critical: false,
    };

    fn exited(who: Member<'static>, success: bool) -> Event<'static> {
        Event::Exited {
            who,
            success,
            status: if success {
                "exit status: 0"
            } else {
                "exit status: 1"
            },
        }
    }

    #[test]
    fn the_plant_exiting_cleanly_ends_the_run_once_it_runs() {
        assert_eq!(
            decide(Phase::Running, &exited(PLANT, true)),
            Decision::Finished
        );
        // Before RUN_START a plant that exits, even with 0, has not run the plan.
        assert_eq!(
            decide(Phase::Starting, &exited(PLANT, true)),
            Decision::Fail(
                "critical process `plant` exited (exit status: 0) during start-up".into()
            )
        );
    }

    #[test]
    fn a_plant_that_dies_fails_the_run_naming_it() {
        assert_eq!(
            decide(Phase::Running, &exited(PLANT, false)),
            Decision::Fail("critical process `plant` exited (exit status: 1)".into())
        );
    }

    #[test]
    fn a_critical_process_that_exits_fails_the_run_even_with_status_0() {
        for success in [true, false] {
            let d = decide(Phase::Running, &exited(CTRL, success));
            assert!(
                matches!(&d, Decision::Fail(m) if m.starts_with("critical process `ctrl-boom` exited")),
                "{d:?}"
            );
        }
    }

    #[test]
    fn a_non_critical_process_that_exits_is_a_warning() {
        assert_eq!(
            decide(Phase::Running, &exited(LEARNER, false)),
            Decision::Warn(
                "non-critical process `learner` exited (exit status: 1); the stack continues"
                    .into()
            )
        );
        assert!(matches!(
            decide(Phase::Starting, &exited(LEARNER, true)),
            Decision::Warn(_)
        ));
    }

    #[test]
    fn a_hang_fails_the_run_unless_the_process_is_not_critical() {
        let what = "process `ctrl-boom` (pid 7) stopped responding: no tick acknowledged";
        assert_eq!(
            decide(
                Phase::Running,
                &Event::Hang {
                    who: Some(CTRL),
                    what
                }
            ),
            Decision::Fail(what.into())
        );
        // A silent participant no process of the stack reported as.
        assert_eq!(
            decide(Phase::Running, &Event::Hang { who: None, what }),
            Decision::Fail(what.into())
        );
        let what = "process `learner` (pid 8) stopped responding: no tick acknowledged";
        assert_eq!(
            decide(
                Phase::Running,
                &Event::Hang {
                    who: Some(LEARNER),
                    what
                }
            ),
            Decision::Warn(format!("non-critical {what}; the stack continues"))
        );
    }

    #[test]
    fn a_late_ready_fails_naming_the_waiting_and_the_strays() {
        let d = decide(
            Phase::Starting,
            &Event::ReadyTimeout {
                timeout_s: 4.0,
                waiting: &["plant", "ctrl-arm"],
                strays: &[],
            },
        );
        assert_eq!(
            d,
            Decision::Fail(
                "processes not ready after 4 s (`run.ready_timeout_s`): plant, ctrl-arm".into()
            )
        );
        let strays = ["pid 9 (role `plant`, process group 9)".to_string()];
        let Decision::Fail(m) = decide(
            Phase::Starting,
            &Event::ReadyTimeout {
                timeout_s: 4.0,
                waiting: &["plant"],
                strays: &strays,
            },
        ) else {
            panic!("not a failure");
        };
        assert!(m.contains("READY came from pid 9 (role `plant`"), "{m}");
    }
}
