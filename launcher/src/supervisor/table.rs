//! The run summary's process table: what each process was granted and the CPU it used.

use std::time::Duration;

use super::process::Running;

/// What each process was granted and the CPU it used, for the run summary.
pub(super) struct ProcessTable {
    rows: Vec<ProcessRow>,
    /// Sum of the processes' CPU time over the longest process lifetime [% of one core].
    total_percent: f64,
}

struct ProcessRow {
    name: String,
    wait: &'static str,
    granted: String,
    refused: String,
    cpu_percent: Option<f64>,
}

/// The settings named by `bits`, with their values: policy, priority and CPUs as in `st`.
fn rt_bits(bits: u32, policy: u32, priority: u32, cpus: &[usize]) -> String {
    let mut parts = Vec::new();
    if bits & shm_types::RT_SCHED != 0 {
        let policy = xcav_stack::SchedPolicy::from_code(policy).name();
        parts.push(format!("{policy} {priority}"));
    }
    if bits & shm_types::RT_AFFINITY != 0 {
        let cpus: Vec<String> = cpus.iter().map(|c| c.to_string()).collect();
        parts.push(format!("cpus {}", cpus.join(",")));
    }
    if bits & shm_types::RT_MLOCKALL != 0 {
        parts.push("mlockall".into());
    }
    if bits & shm_types::RT_PREFAULT != 0 {
        parts.push("prefault".into());
    }
    if parts.is_empty() {
        "-".into()
    } else {
        parts.join(", ")
    }
}

impl ProcessTable {
    pub(super) fn of(procs: &[Running]) -> Self {
        let mut cpu_total = Duration::ZERO;
        let mut wall = Duration::ZERO;
        let rows = procs
            .iter()
            .map(|p| {
                if let Some((cpu, w)) = p.usage {
                    cpu_total += cpu;
                    wall = wall.max(w);
                }
                // Granted: what the OS reports now; refused: what the stack asked for.
                let asked = &p.spec.realtime;
                let (wait, granted, refused) = match &p.ready {
                    Some(st) => {
                        let cpus: Vec<usize> =
                            (0..64).filter(|c| st.cpu_mask & (1u64 << c) != 0).collect();
                        (
                            xcav_stack::WaitStrategy::name_of_code(st.wait),
                            rt_bits(st.rt_granted, st.sched_policy, st.sched_priority, &cpus),
                            rt_bits(
                                st.rt_refused,
                                asked.policy.code(),
                                u32::from(asked.priority),
                                &asked.cpus,
                            ),
                        )
                    }
                    None => ("?", "?".into(), "?".into()),
                };
                ProcessRow {
                    name: p.spec.name.clone(),
                    wait,
                    granted,
                    refused,
                    cpu_percent: p
                        .usage
                        .map(|(cpu, w)| 100.0 * cpu.as_secs_f64() / w.as_secs_f64().max(1e-9)),
                }
            })
            .collect();
        Self {
            rows,
            total_percent: 100.0 * cpu_total.as_secs_f64() / wall.as_secs_f64().max(1e-9),
        }
    }
}

impl std::fmt::Display for ProcessTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "processes (CPU = user + system time from the OS over the process's lifetime, % of one core):"
        )?;
        writeln!(
            f,
            "  {:<12} {:<10} {:>6}  {:<40} refused",
            "process", "wait", "CPU %", "realtime granted"
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "  {:<12} {:<10} {:>6}  {:<40} {}",
                r.name,
                r.wait,
                r.cpu_percent.map_or("?".into(), |c| format!("{c:.1}")),
                r.granted,
                r.refused
            )?;
        }
        write!(f, "  whole stack: {:.1} % of one core", self.total_percent)
    }
}
