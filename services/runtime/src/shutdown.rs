//! SIGINT/SIGTERM → a shared flag.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Set once SIGINT or SIGTERM arrived. Every service loop checks it at least every wait timeout
/// and then leaves through its normal, clean exit path (ports dropped, files finalised).
#[derive(Clone, Debug)]
pub struct Shutdown {
    flag: Arc<AtomicBool>,
}

impl Shutdown {
    /// Installs handlers for SIGINT and SIGTERM.
    pub fn install() -> Result<Self, std::io::Error> {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(sig, Arc::clone(&flag))?;
        }
        Ok(Self { flag })
    }

    /// A flag not connected to any signal (tests, embedded use).
    pub fn manual() -> Self {
        Self {
            flag: Arc::new(AtomicBool::new(false)),
        }
    }

    /// True once a termination signal arrived (or [`Shutdown::request`] was called).
    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }

    /// Requests shutdown from inside the process.
    pub fn request(&self) {
        self.flag.store(true, Ordering::Relaxed);
    }
}
