//! Side B as a child process: spawned from the current executable, killed and reaped on every
//! exit path, and never outliving side A (`PR_SET_PDEATHSIG`).

use std::io::{BufRead, BufReader};
use std::os::fd::RawFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use xcav_runtime::Shutdown;

use crate::{BenchError, PeerArgs};

/// The line B prints on stdout once its endpoints exist.
pub const READY_LINE: &str = "xcav-bench-peer-ready";

/// How long B may take to start and open its endpoints.
pub const READY_TIMEOUT: Duration = Duration::from_secs(10);

/// How long B may take to leave after the last echo.
pub const EXIT_TIMEOUT: Duration = Duration::from_secs(5);

/// A directory removed (with its contents) on drop.
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl TempDir {
    /// Creates `$TMPDIR/<name>`, replacing a leftover of the same name.
    pub fn create(name: &str) -> Result<Self, BenchError> {
        let p = std::env::temp_dir().join(name);
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).map_err(BenchError::io(format!("creating {}", p.display())))?;
        Ok(Self(p))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Kills the peer when the cell overruns its time budget or shutdown is requested, so that a
/// side A blocked in a read sees EOF instead of hanging.
struct Watchdog {
    stop: Sender<()>,
    thread: JoinHandle<()>,
}

/// A running side B. Dropping it kills and reaps the process.
pub struct Peer {
    command: String,
    child: Arc<Mutex<Child>>,
    lines: Receiver<String>,
    watchdog: Option<Watchdog>,
    killed: Arc<AtomicBool>,
    shutdown: Shutdown,
}

fn lock(child: &Mutex<Child>) -> MutexGuard<'_, Child> {
    // A panic elsewhere must not stop us from reaping the child.
    child.lock().unwrap_or_else(|e| e.into_inner())
}

impl Peer {
    /// Spawns `current_exe bench ipc-peer <args>`. `inherit` are file descriptors the child
    /// keeps across exec (pipe ends); `budget` bounds the whole cell.
    pub fn spawn(
        args: &PeerArgs,
        inherit: &[RawFd],
        budget: Duration,
        shutdown: &Shutdown,
    ) -> Result<Self, BenchError> {
        let exe =
            std::env::current_exe().map_err(BenchError::io("locating the current executable"))?;
        let argv = args.to_args();
        let command = format!("{} bench ipc-peer {}", exe.display(), argv.join(" "));
        let mut cmd = Command::new(&exe);
        cmd.arg("bench")
            .arg("ipc-peer")
            .args(&argv)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        // B never outlives A, even when A is SIGKILLed.
        xcav_runtime::die_with_parent(&mut cmd);
        let keep: Vec<RawFd> = inherit.to_vec();
        // SAFETY: only async-signal-safe calls (fcntl) run between fork and exec, and `keep`
        // is only read.
        unsafe {
            cmd.pre_exec(move || {
                for &fd in &keep {
                    if libc::fcntl(fd, libc::F_SETFD, 0) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .map_err(BenchError::io(format!("starting `{command}`")))?;
        let stdout = child.stdout.take();
        let child = Arc::new(Mutex::new(child));
        let (tx, lines) = mpsc::channel();
        if let Some(out) = stdout {
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        let killed = Arc::new(AtomicBool::new(false));
        let watchdog = Self::watchdog(
            Arc::clone(&child),
            Arc::clone(&killed),
            budget,
            shutdown.clone(),
        );
        Ok(Self {
            command,
            child,
            lines,
            watchdog: Some(watchdog),
            killed,
            shutdown: shutdown.clone(),
        })
    }

    fn watchdog(
        child: Arc<Mutex<Child>>,
        killed: Arc<AtomicBool>,
        budget: Duration,
        shutdown: Shutdown,
    ) -> Watchdog {
        let (stop, stopped) = mpsc::channel::<()>();
        let thread = std::thread::spawn(move || {
            let start = Instant::now();
            while let Err(RecvTimeoutError::Timeout) =
                stopped.recv_timeout(Duration::from_millis(50))
            {
                if shutdown.requested() || start.elapsed() > budget {
                    killed.store(true, Ordering::SeqCst);
                    // The child is reaped only after this thread is joined, so the pid is ours.
                    let _ = lock(&child).kill();
                    return;
                }
            }
        });
        Watchdog { stop, thread }
    }

    /// An error about this peer.
    pub fn error(&self, reason: impl Into<String>) -> BenchError {
        BenchError::Peer {
            command: self.command.clone(),
            reason: reason.into(),
        }
    }

    fn exited(&self) -> Result<Option<ExitStatus>, BenchError> {
        lock(&self.child)
            .try_wait()
            .map_err(|e| self.error(format!("cannot query its state: {e}")))
    }

    fn killed_by_watchdog(&self) -> bool {
        self.killed.load(Ordering::SeqCst)
    }

    /// Fails when B already exited (e.g. while A waits for a connection).
    pub fn check_alive(&self) -> Result<(), BenchError> {
        if self.shutdown.requested() {
            return Err(BenchError::Interrupted);
        }
        match self.exited()? {
            None => Ok(()),
            Some(st) => Err(self.error(format!("exited early with {st}"))),
        }
    }

    /// Waits until B printed [`READY_LINE`].
    pub fn wait_ready(&mut self) -> Result<(), BenchError> {
        let until = Instant::now() + READY_TIMEOUT;
        loop {
            match self.lines.recv_timeout(Duration::from_millis(20)) {
                Ok(line) if line == READY_LINE => return Ok(()),
                Ok(line) => eprintln!("[bench peer] {line}"),
                Err(RecvTimeoutError::Timeout) => {}
                // stdout closed: B is exiting; its status says why.
                Err(RecvTimeoutError::Disconnected) => {
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
            self.check_alive()?;
            if Instant::now() > until {
                return Err(self.error(format!("not ready within {READY_TIMEOUT:?}")));
            }
        }
    }

    /// Turns an error of A's exchange into the peer's story when B died or was killed (the
    /// exchange error, e.g. EOF, is a consequence).
    pub fn explain(&self, e: BenchError) -> BenchError {
        if self.killed_by_watchdog() {
            if self.shutdown.requested() {
                return BenchError::Interrupted;
            }
            return self.error(format!("killed: the cell overran its time budget ({e})"));
        }
        match self.exited() {
            Ok(Some(st)) if !st.success() => self.error(format!("exited with {st} ({e})")),
            _ => e,
        }
    }

    /// Waits for B to exit after A told it to stop; fails unless it exited successfully.
    pub fn finish(mut self) -> Result<(), BenchError> {
        self.stop_watchdog();
        if self.killed_by_watchdog() {
            return Err(self.explain(self.error("killed by the watchdog")));
        }
        let until = Instant::now() + EXIT_TIMEOUT;
        loop {
            if let Some(st) = self.exited()? {
                return if st.success() {
                    Ok(())
                } else {
                    Err(self.error(format!("exited with {st}")))
                };
            }
            if Instant::now() > until {
                return Err(self.error(format!("did not exit within {EXIT_TIMEOUT:?}")));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn stop_watchdog(&mut self) {
        if let Some(w) = self.watchdog.take() {
            drop(w.stop);
            let _ = w.thread.join();
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        // Joined first: after this nobody else signals the pid we are about to reap.
        self.stop_watchdog();
        let mut child = lock(&self.child);
        if let Ok(None) = child.try_wait() {
            let _ = child.kill();
        }
        let _ = child.wait();
    }
}
