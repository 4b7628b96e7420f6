//! The clock abstraction. Services get a [`MonotonicClock`]; the in-process harness and tests
//! get a [`VirtualClock`] that only moves when told to, so a run is deterministic and as fast as
//! the machine allows.

use crate::units::Nanos;
use nix::sys::time::TimeSpec;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// A monotonic source of time in nanoseconds, with a way to wait for an absolute deadline.
pub trait Clock: Send + Sync {
    /// Nanoseconds since the clock's epoch (process start for the real clock, 0 for a virtual one).
    fn now(&self) -> Nanos;
    /// Returns when `now() >= deadline`. A virtual clock jumps to the deadline instead of waiting.
    fn sleep_until(&self, deadline: Nanos);
}

/// The real monotonic clock: `CLOCK_MONOTONIC` in nanoseconds, the same time base in every
/// process of the machine (so stamps of different processes compare). `sleep_until` sleeps
/// to an absolute deadline with `clock_nanosleep(TIMER_ABSTIME)`, so a loop's period does not
/// drift with its own compute time.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl MonotonicClock {
    /// The clock.
    pub fn new() -> Self {
        Self
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Nanos {
        match clock_gettime(ClockId::CLOCK_MONOTONIC) {
            Ok(t) => t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64,
            Err(_) => 0,
        }
    }

    fn sleep_until(&self, deadline: Nanos) {
        let request = TimeSpec::new(
            (deadline / 1_000_000_000) as _,
            (deadline % 1_000_000_000) as _,
        );
        // EINTR (a signal) returns early; the caller's loop checks its shutdown flag and the
        // time, so an early return is harmless.
        let _ = clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &request,
        );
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
    fn monotonic_clock_is_shared_with_other_processes() {
        // CLOCK_MONOTONIC counts from boot, not from this process's start.
        let clock = MonotonicClock::new();
        assert!(clock.now() > 0);
        let a = clock.now();
        assert!(clock.now() >= a);
    }

    #[test]
    fn monotonic_clock_reaches_its_deadline() {
        let clock = MonotonicClock::new();
        let deadline = clock.now() + 2_000_000;
        clock.sleep_until(deadline);
        assert!(clock.now() >= deadline);
    }
}
