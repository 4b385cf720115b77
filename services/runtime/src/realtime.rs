//! Realtime settings of a process: scheduling policy and priority, CPU affinity, `mlockall`, a
//! pre-faulted stack. A setting the OS refuses (no privilege, no such CPU) is reported once and
//! the process carries on without it; what was granted goes into its `Status`.

use serde::{Deserialize, Serialize};
use shm_types::{
    RT_AFFINITY, RT_MLOCKALL, RT_PREFAULT, RT_SCHED, SCHED_FIFO_POLICY, SCHED_OTHER_POLICY,
    SCHED_RR_POLICY,
};

/// Largest stack pre-fault [KiB]: well inside the 8 MiB main-thread stack.
pub const MAX_PREFAULT_KIB: u32 = 4096;

/// A Linux scheduling policy.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SchedPolicy {
    /// Time sharing (`SCHED_OTHER`), the default.
    #[default]
    Other,
    /// Fixed priority, runs until it blocks (`SCHED_FIFO`).
    Fifo,
    /// Fixed priority with time slices among equals (`SCHED_RR`).
    Rr,
}

impl SchedPolicy {
    fn os(self) -> libc::c_int {
        match self {
            Self::Other => libc::SCHED_OTHER,
            Self::Fifo => libc::SCHED_FIFO,
            Self::Rr => libc::SCHED_RR,
        }
    }

    fn from_os(p: libc::c_int) -> Self {
        match p {
            libc::SCHED_FIFO => Self::Fifo,
            libc::SCHED_RR => Self::Rr,
            _ => Self::Other,
        }
    }

    /// The wire value (`SCHED_*_POLICY`).
    pub fn code(self) -> u32 {
        match self {
            Self::Other => SCHED_OTHER_POLICY,
            Self::Fifo => SCHED_FIFO_POLICY,
            Self::Rr => SCHED_RR_POLICY,
        }
    }

    /// The policy of a wire value (`SCHED_*_POLICY`); unknown values read as `Other`.
    pub fn from_code(code: u32) -> Self {
        match code {
            SCHED_FIFO_POLICY => Self::Fifo,
            SCHED_RR_POLICY => Self::Rr,
            _ => Self::Other,
        }
    }

    /// Lower-case name as in the stack file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Other => "other",
            Self::Fifo => "fifo",
            Self::Rr => "rr",
        }
    }
}

/// `[process.realtime]` of the stack file. The default asks for nothing.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeSettings {
    /// Scheduling policy.
    #[serde(default)]
    pub policy: SchedPolicy,
    /// Priority 1..=99 for `fifo` and `rr` (higher runs first); 0 for `other`.
    #[serde(default)]
    pub priority: u8,
    /// CPUs the process may run on (empty: any).
    #[serde(default)]
    pub cpus: Vec<usize>,
    /// Lock all current and future pages in RAM (`mlockall`), so no page fault stalls a tick.
    #[serde(default)]
    pub mlockall: bool,
    /// Touch this much stack [KiB] up front, so the tick path never faults a stack page in.
    #[serde(default)]
    pub prefault_stack_kib: u32,
}

impl RealtimeSettings {
    /// True when nothing is asked for.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// Checks the values; returns `(field, reason)` for the first bad one.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        match self.policy {
            SchedPolicy::Other if self.priority != 0 => {
                return Err(("priority", "must be 0 with policy \"other\"".into()))
            }
            SchedPolicy::Fifo | SchedPolicy::Rr if !(1..=99).contains(&self.priority) => {
                return Err((
                    "priority",
                    format!("must be in 1..=99 for \"{}\"", self.policy.name()),
                ))
            }
            _ => {}
        }
        if let Some(c) = self.cpus.iter().find(|c| **c >= 64) {
            return Err((
                "cpus",
                format!("CPU {c} is beyond the 64 this runtime supports"),
            ));
        }
        if self.prefault_stack_kib > MAX_PREFAULT_KIB {
            return Err((
                "prefault_stack_kib",
                format!(
                    "must be ≤ {MAX_PREFAULT_KIB}, got {}",
                    self.prefault_stack_kib
                ),
            ));
        }
        Ok(())
    }

    /// Applies the settings to the calling thread (and, for `mlockall`, the process). Never
    /// fails: each refusal is logged once and listed in the result.
    pub fn apply(&self) -> Granted {
        let mut g = Granted::default();
        let mut refuse = |bit: u32, what: String, err: std::io::Error| {
            tracing::warn!("realtime setting refused: {what}: {err}; carrying on without it");
            g.refused |= bit;
            g.notes.push(format!("{what}: {err}"));
        };
        if self.prefault_stack_kib > 0 {
            prefault_stack(self.prefault_stack_kib.min(MAX_PREFAULT_KIB));
        }
        if self.mlockall {
            // SAFETY: plain syscall with constant flags.
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
                refuse(
                    RT_MLOCKALL,
                    "mlockall".into(),
                    std::io::Error::last_os_error(),
                );
            }
        }
        if !self.cpus.is_empty() {
            // SAFETY: cpu_set_t is plain data; CPU_SET indexes below 64 < CPU_SETSIZE.
            let rc = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                for c in &self.cpus {
                    libc::CPU_SET(*c, &mut set);
                }
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            };
            if rc != 0 {
                refuse(
                    RT_AFFINITY,
                    format!("CPU affinity {:?}", self.cpus),
                    std::io::Error::last_os_error(),
                );
            }
        }
        if self.policy != SchedPolicy::Other {
            let param = libc::sched_param {
                sched_priority: libc::c_int::from(self.priority),
            };
            // SAFETY: valid param pointer; pid 0 is the calling thread.
            if unsafe { libc::sched_setscheduler(0, self.policy.os(), &param) } != 0 {
                refuse(
                    RT_SCHED,
                    format!(
                        "SCHED_{} priority {}",
                        self.policy.name().to_uppercase(),
                        self.priority
                    ),
                    std::io::Error::last_os_error(),
                );
            }
        }
        // What the OS actually has now, whatever was asked.
        g.read_back();
        let asked = |on: bool, bit: u32| if on { bit } else { 0 };
        let requested = asked(self.policy != SchedPolicy::Other, RT_SCHED)
            | asked(!self.cpus.is_empty(), RT_AFFINITY)
            | asked(self.mlockall, RT_MLOCKALL)
            | asked(self.prefault_stack_kib > 0, RT_PREFAULT);
        g.granted = requested & !g.refused;
        g
    }
}

/// What the OS granted a process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Granted {
    /// The scheduling policy in effect.
    pub policy: SchedPolicy,
    /// The priority in effect.
    pub priority: u8,
    /// CPUs the process may run on (bit i = CPU i).
    pub cpu_mask: u64,
    /// `RT_*` bits asked for and granted.
    pub granted: u32,
    /// `RT_*` bits asked for and refused.
    pub refused: u32,
    /// One line per refusal: what, and the OS's reason.
    pub notes: Vec<String>,
}

impl Default for Granted {
    fn default() -> Self {
        Self {
            policy: SchedPolicy::Other,
            priority: 0,
            cpu_mask: u64::MAX,
            granted: 0,
            refused: 0,
            notes: Vec::new(),
        }
    }
}

impl Granted {
    /// Reads the calling thread's policy, priority and affinity.
    pub fn current() -> Self {
        let mut g = Self::default();
        g.read_back();
        g
    }

    fn read_back(&mut self) {
        // SAFETY: plain queries of the calling thread into valid out-pointers.
        unsafe {
            let p = libc::sched_getscheduler(0);
            if p >= 0 {
                self.policy = SchedPolicy::from_os(p);
            }
            let mut param = libc::sched_param { sched_priority: 0 };
            if libc::sched_getparam(0, &mut param) == 0 {
                self.priority = param.sched_priority.clamp(0, 99) as u8;
            }
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0 {
                let mut mask = 0u64;
                for c in 0..64 {
                    if libc::CPU_ISSET(c, &set) {
                        mask |= 1 << c;
                    }
                }
                self.cpu_mask = mask;
            }
        }
    }
}

/// Touches `kib` KiB of stack below the caller so those pages are resident before the loop.
fn prefault_stack(kib: u32) {
    #[inline(never)]
    fn touch(chunks: u32) {
        let mut buf = [0u8; 16 * 1024];
        std::hint::black_box(&mut buf);
        if chunks > 1 {
            touch(chunks - 1);
        }
    }
    touch(kib.div_ceil(16));
}

/// Removes the timer slack of the calling thread (default 50 µs for time-shared threads), so a
/// deadline sleep wakes when asked, not up to 50 µs later.
pub fn remove_timer_slack() {
    // SAFETY: plain prctl with a constant argument.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_validated() {
        let ok = RealtimeSettings {
            policy: SchedPolicy::Fifo,
            priority: 80,
            cpus: vec![0],
            ..Default::default()
        };
        assert!(ok.validate().is_ok());
        let bad = RealtimeSettings {
            priority: 0,
            ..ok.clone()
        };
        assert_eq!(bad.validate().map_err(|e| e.0), Err("priority"));
        let bad = RealtimeSettings {
            policy: SchedPolicy::Other,
            ..ok.clone()
        };
        assert_eq!(bad.validate().map_err(|e| e.0), Err("priority"));
        let bad = RealtimeSettings {
            cpus: vec![64],
            ..ok.clone()
        };
        assert_eq!(bad.validate().map_err(|e| e.0), Err("cpus"));
        let bad = RealtimeSettings {
            prefault_stack_kib: MAX_PREFAULT_KIB + 1,
            ..ok
        };
        assert_eq!(bad.validate().map_err(|e| e.0), Err("prefault_stack_kib"));
    }

    #[test]
    fn a_refused_setting_is_reported_and_the_rest_applies() {
        // Runs on its own thread: scheduling and affinity are per thread on Linux.
        let g = std::thread::spawn(|| {
            RealtimeSettings {
                // CPU 63 does not exist on the machines this runs on: the OS refuses it.
                cpus: vec![63],
                prefault_stack_kib: 64,
                ..Default::default()
            }
            .apply()
        })
        .join()
        .expect("thread");
        assert_eq!(g.refused, RT_AFFINITY, "{g:?}");
        assert_eq!(g.granted, RT_PREFAULT, "{g:?}");
        assert!(g.notes[0].contains("CPU affinity [63]"), "{g:?}");
        assert_ne!(g.cpu_mask, 0);
    }

    #[test]
    fn nothing_asked_nothing_granted() {
        let g = std::thread::spawn(|| RealtimeSettings::default().apply())
            .join()
            .expect("thread");
        assert_eq!((g.granted, g.refused), (0, 0));
        assert_eq!(g.policy, SchedPolicy::Other);
    }
}
