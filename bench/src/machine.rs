//! Facts about the machine a result was measured on.

use std::ffi::CStr;

use serde::Serialize;

/// CPUs and kernel.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// CPUs this process may run on.
    pub cpus: usize,
    /// CPUs online (`sysconf(_SC_NPROCESSORS_ONLN)`).
    pub cpus_online: i64,
    /// `model name` of the first CPU in /proc/cpuinfo, if readable.
    pub cpu_model: Option<String>,
    /// `uname`.
    pub kernel: Kernel,
}

/// The fields of `uname(2)`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Kernel {
    /// e.g. `Linux`.
    pub sysname: String,
    /// e.g. `6.8.0-45-generic`.
    pub release: String,
    /// Build string.
    pub version: String,
    /// e.g. `x86_64`.
    pub machine: String,
    /// Host name.
    pub nodename: String,
}

fn uname() -> Kernel {
    // SAFETY: utsname is plain C data; all zeros is a valid value.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid out-pointer.
    if unsafe { libc::uname(&mut u) } != 0 {
        return Kernel::default();
    }
    let field = |f: &[libc::c_char]| {
        // SAFETY: uname NUL-terminates every field within its array.
        unsafe { CStr::from_ptr(f.as_ptr()) }
            .to_string_lossy()
            .into_owned()
    };
    Kernel {
        sysname: field(&u.sysname),
        release: field(&u.release),
        version: field(&u.version),
        machine: field(&u.machine),
        nodename: field(&u.nodename),
    }
}

/// Looks the facts up.
pub fn facts() -> Machine {
    let cpu_model = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|s| {
        s.lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    });
    Machine {
        cpus: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        // SAFETY: sysconf has no preconditions.
        cpus_online: unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) } as i64,
        cpu_model,
        kernel: uname(),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn facts_are_found_on_linux() {
        let m = super::facts();
        assert!(m.cpus >= 1 && m.cpus_online >= 1);
        assert_eq!(m.kernel.sysname, "Linux");
        assert!(!m.kernel.release.is_empty());
    }
}
