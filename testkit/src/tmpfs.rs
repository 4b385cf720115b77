//! A small tmpfs for tests of a full disk: mounted on creation, unmounted on drop (also when
//! the test fails). Needs root (CI runs as root); a refused mount fails the test, naming why.

use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

/// A mounted tmpfs of a given size.
pub struct Tmpfs {
    dir: PathBuf,
}

impl Tmpfs {
    /// Mounts a tmpfs of `bytes` on a new directory under the temp dir. Panics with the reason
    /// when the mount is refused (not root, no CAP_SYS_ADMIN): a full-disk test must not skip.
    pub fn mount(tag: &str, bytes: u64) -> Tmpfs {
        let dir = std::env::temp_dir().join(format!("xcav-tmpfs-{}-{tag}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a mount point");
        let c = |s: &[u8]| CString::new(s).expect("no NUL");
        let target = c(dir.as_os_str().as_bytes());
        let options = c(format!("size={bytes}").as_bytes());
        // SAFETY: NUL-terminated strings that outlive the call.
        let r = unsafe {
            libc::mount(
                c(b"tmpfs").as_ptr(),
                target.as_ptr(),
                c(b"tmpfs").as_ptr(),
                0,
                options.as_ptr().cast(),
            )
        };
        if r != 0 {
            let e = std::io::Error::last_os_error();
            let _ = std::fs::remove_dir(&dir);
            panic!(
                "mounting a {bytes}-byte tmpfs on {} was refused ({e}): this full-disk test needs \
                 root (CI runs as root)",
                dir.display()
            );
        }
        Tmpfs { dir }
    }

    /// The mount point.
    pub fn path(&self) -> &Path {
        &self.dir
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        if let Ok(target) = CString::new(self.dir.as_os_str().as_bytes()) {
            // SAFETY: a NUL-terminated path; MNT_DETACH also unmounts while a file is open.
            unsafe { libc::umount2(target.as_ptr(), libc::MNT_DETACH) };
        }
        let _ = std::fs::remove_dir(&self.dir);
    }
}
