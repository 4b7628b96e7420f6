//! Processes own their signals (iceoryx2's handling is disabled in [`crate::ipc`]): SIGTERM and
//! SIGINT set a flag that every loop polls, so `main` returns normally, destructors run and
//! iceoryx2 removes its files.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A flag raised by SIGTERM or SIGINT (or by [`Shutdown::request`]).
#[derive(Debug, Clone, Default)]
pub struct Shutdown {
    flag: Arc<AtomicBool>,
}

impl Shutdown {
    /// A flag that only [`Shutdown::request`] raises (tests, in-process use).
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag raised by SIGTERM and SIGINT, registered through signal-hook.
    pub fn on_signals() -> std::io::Result<Self> {
        let s = Self::new();
        for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(signal, Arc::clone(&s.flag))?;
        }
        Ok(s)
    }

    /// Whether shutdown was requested.
    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }

    /// Requests shutdown.
    pub fn request(&self) {
        self.flag.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sigterm_raises_the_flag() {
        let s = Shutdown::on_signals().unwrap();
        assert!(!s.requested());
        nix::sys::signal::raise(nix::sys::signal::Signal::SIGTERM).unwrap();
        assert!(s.requested());
    }
}
