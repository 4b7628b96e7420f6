//! The clock abstraction. Services get a [`MonotonicClock`]; the in-process harness and tests
//! get a [`VirtualClock`] that only moves when told to, so a run is deterministic and as fast as
//! the machine allows.

use crate::units::Nanos;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// A monotonic source of time in nanoseconds, with a way to wait for an absolute deadline.
pub trait Clock: Send + Sync {
    /// Nanoseconds since the clock's epoch (process start for the real clock, 0 for a virtual one).
    fn now(&self) -> Nanos;
    /// Returns when `now() >= deadline`. A virtual clock jumps to the deadline instead of waiting.
    fn sleep_until(&self, deadline: Nanos);
}

/// The real monotonic clock (`CLOCK_MONOTONIC` through [`Instant`]).
#[derive(Debug, Clone)]
pub struct MonotonicClock {
    epoch: Instant,
}

impl MonotonicClock {
    /// A clock whose epoch is now.
    pub fn new() -> Self {
        Self {
            epoch: Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Nanos {
        self.epoch.elapsed().as_nanos() as Nanos
    }

    fn sleep_until(&self, deadline: Nanos) {
        let now = self.now();
        if deadline > now {
            std::thread::sleep(std::time::Duration::from_nanos(deadline - now));
        }
    }
}

/// A clock that only advances when [`VirtualClock::advance`] or `sleep_until` is called.
/// Clones share the same time.
#[derive(Debug, Clone, Default)]
pub struct VirtualClock {
    now: Arc<AtomicU64>,
}

impl VirtualClock {
    /// A virtual clock at time 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves time forward by `nanos`.
    pub fn advance(&self, nanos: Nanos) {
        self.now.fetch_add(nanos, Ordering::SeqCst);
    }
}

impl Clock for VirtualClock {
    fn now(&self) -> Nanos {
        self.now.load(Ordering::SeqCst)
    }

    fn sleep_until(&self, deadline: Nanos) {
        self.now.fetch_max(deadline, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_clock_moves_only_when_told() {
        let clock = VirtualClock::new();
        assert_eq!(clock.now(), 0);
        clock.advance(1_000_000);
        let shared = clock.clone();
        assert_eq!(shared.now(), 1_000_000);
        shared.sleep_until(5_000_000);
        assert_eq!(clock.now(), 5_000_000);
        // A deadline in the past does not move time backwards.
        clock.sleep_until(10);
        assert_eq!(clock.now(), 5_000_000);
    }

    #[test]
    fn monotonic_clock_reaches_its_deadline() {
        let clock = MonotonicClock::new();
        let deadline = clock.now() + 2_000_000;
        clock.sleep_until(deadline);
        assert!(clock.now() >= deadline);
    }
}
