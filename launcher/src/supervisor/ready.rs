//! Which process a READY belongs to: matched by pid, then process group, then the plant role
//! (so that any executable and any wrapper works).

use xcav_stack::Role;

/// A process as the READY matching sees it: its pid, whether it reported READY, its role.
#[derive(Debug, Clone, Copy)]
pub(super) struct Candidate {
    /// The launcher's child's pid (a process group's leader).
    pub(super) pid: u32,
    /// Already READY.
    pub(super) ready: bool,
    /// Its role in the stack.
    pub(super) role: Role,
}

/// The process (not yet ready) a READY from `pid` (in process group `group`, reporting role
/// `role`) belongs to: the launcher's child itself, else the one whose process group the
/// reporter is in (a wrapper that forked), else — for a reporter the launcher cannot see (a
/// container, `sudo` with a terminal, a remote shell) — the only unready plant, when the
/// status says role `plant` (a domain has one plant).
pub(super) fn ready_match(
    procs: &[Candidate],
    pid: u32,
    group: Option<u32>,
    role: &str,
) -> Option<usize> {
    let unready = || procs.iter().enumerate().filter(|(_, p)| !p.ready);
    if let Some((i, _)) = unready().find(|(_, p)| p.pid == pid) {
        return Some(i);
    }
    if let Some((i, _)) = group.and_then(|g| unready().find(|(_, p)| p.pid == g)) {
        return Some(i);
    }
    let plants: Vec<usize> = unready()
        .filter(|(_, p)| p.role == Role::Plant)
        .map(|(i, _)| i)
        .collect();
    match plants.as_slice() {
        [only] if role == "plant" => Some(*only),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidates() -> [Candidate; 3] {
        [
            Candidate {
                pid: 100,
                ready: false,
                role: Role::Plant,
            },
            Candidate {
                pid: 200,
                ready: false,
                role: Role::ControllerBoom,
            },
            Candidate {
                pid: 300,
                ready: true,
                role: Role::Recorder,
            },
        ]
    }

    #[test]
    fn ready_is_matched_by_pid_then_process_group_then_the_plant_role() {
        let c = candidates();
        assert_eq!(ready_match(&c, 200, Some(200), "ctrl-boom"), Some(1));
        // A wrapper's child, in the wrapper's group.
        assert_eq!(ready_match(&c, 201, Some(200), "ctrl-boom"), Some(1));
        // A plant the launcher cannot see (another pid namespace): the only unready plant.
        assert_eq!(ready_match(&c, 5, None, "plant"), Some(0));
        assert_eq!(ready_match(&c, 5, None, "ctrl-arm"), None);
        // An already ready process is not matched twice.
        assert_eq!(ready_match(&c, 300, Some(300), "recorder"), None);
    }
}
