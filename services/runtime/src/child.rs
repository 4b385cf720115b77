//! Child processes that never outlive the process that started them.

use std::os::unix::process::CommandExt;

/// Arranges that the child `cmd` starts gets SIGTERM when this process dies, even when it is
/// killed with SIGKILL (`PR_SET_PDEATHSIG`). A child whose parent already died between fork
/// and the `prctl` exits at once, since that signal would never come.
pub fn die_with_parent(cmd: &mut std::process::Command) {
    // SAFETY: getpid has no preconditions.
    let parent = unsafe { libc::getpid() };
    // SAFETY: only async-signal-safe calls (prctl, getppid, _exit) run between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}
