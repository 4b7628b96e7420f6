//! Talking to systemd (`Type=notify` units, see `deploy/systemd/`): `READY=1` once the service's
//! loop publishes its first health frame, and `WATCHDOG=1` for every later frame that shows the
//! loop on time. The messages are sent from the health-log thread, never from a loop: a loop
//! that hangs stops publishing health and so stops feeding the watchdog, and a loop that runs
//! late publishes frames that do not feed it, so systemd restarts the service after
//! `WatchdogSec`. Without `$NOTIFY_SOCKET` (not under systemd) every call does nothing.

use crate::frames::Health;
use sd_notify::NotifyState;

/// A frame whose worst lateness exceeds this does not feed the watchdog (ns): five 1 ms ticks.
pub const WATCHDOG_LATENESS_NS: u64 = 5_000_000;

/// Whether `frame` shows its loop on time: nothing in its window was later than `bound_ns`.
/// A window without ticks (a loop idling because its input is absent) counts as on time: the
/// frame itself proves the loop runs.
pub fn feeds_watchdog(frame: &Health, bound_ns: u64) -> bool {
    frame.lateness.max_ns <= bound_ns
}

/// What the health-log thread tells systemd about one frame of its service.
#[derive(Debug, Default)]
pub struct Notifier {
    ready: bool,
}

impl Notifier {
    /// Sends `READY=1` on the first frame and `WATCHDOG=1` on every frame that
    /// [`feeds_watchdog`]; returns what it sent (for tests and logs).
    pub fn frame(&mut self, frame: &Health) -> Sent {
        let mut sent = Sent::default();
        if !self.ready {
            self.ready = true;
            sent.ready = sd_notify::notify(false, &[NotifyState::Ready]).is_ok();
        }
        if feeds_watchdog(frame, WATCHDOG_LATENESS_NS) {
            sent.watchdog = sd_notify::notify(false, &[NotifyState::Watchdog]).is_ok();
        }
        sent
    }

    /// Sends `STOPPING=1` (the service is shutting down on request).
    pub fn stopping(&self) {
        let _ = sd_notify::notify(false, &[NotifyState::Stopping]);
    }
}

/// Which messages a frame caused.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Sent {
    /// `READY=1`.
    pub ready: bool,
    /// `WATCHDOG=1`.
    pub watchdog: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::TimingStats;

    #[test]
    fn only_frames_on_time_feed_the_watchdog() {
        let mut h = Health::default();
        assert!(feeds_watchdog(&h, WATCHDOG_LATENESS_NS), "an idle window");
        h.lateness = TimingStats {
            median_ns: 50_000,
            p99_ns: 200_000,
            p999_ns: 900_000,
            max_ns: 1_200_000,
        };
        assert!(feeds_watchdog(&h, WATCHDOG_LATENESS_NS));
        // Control after a 1 s stall answers its backlog a second late.
        h.lateness.max_ns = 1_000_000_000;
        assert!(!feeds_watchdog(&h, WATCHDOG_LATENESS_NS));
    }
}
