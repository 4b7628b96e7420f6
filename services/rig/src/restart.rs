//! The restart policy `bilateral up` and `bilateral record` apply to their child services, the
//! same as the systemd units' (`deploy/systemd/*.service`: `Restart=on-failure`,
//! `RestartSec=0.5`, `StartLimitIntervalSec=60`, `StartLimitBurst=5`,
//! `RestartPreventExitStatus=2`): a service that fails is
//! started again 0.5 s later, unless that start would be its 6th within 60 s, in which case the
//! supervisor gives up. Pure: times are durations since any fixed origin, so it is tested in
//! virtual time.

use std::collections::VecDeque;
use std::process::ExitStatus;
use std::time::Duration;

/// How long after a failure the service is started again (`RestartSec=0.5`).
pub const RESTART_DELAY: Duration = Duration::from_millis(500);
/// The window starts are counted in (`StartLimitIntervalSec=60`).
pub const START_LIMIT_INTERVAL: Duration = Duration::from_secs(60);
/// At most this many starts within the window, the first one included (`StartLimitBurst=5`).
pub const START_LIMIT_BURST: usize = 5;

/// How a service's exit is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitKind {
    /// Exit code 0, or a signal systemd counts as clean (SIGTERM, SIGINT, SIGHUP, SIGPIPE):
    /// it meant to stop, and is not restarted.
    Clean,
    /// Exit code 2 ([`shared::exit::EXIT_CONFIG`]): its configuration or arguments are wrong, which a
    /// restart cannot fix, so it is not restarted.
    Config,
    /// Any other exit code or signal (SIGKILL, SIGSEGV, an abort, exit code 1 or 3): restarted.
    Failure,
}

impl ExitKind {
    /// The kind of an exit with `code` (if it exited) or `signal` (if a signal ended it).
    pub fn of(code: Option<i32>, signal: Option<i32>) -> Self {
        use nix::sys::signal::Signal::{SIGHUP, SIGINT, SIGPIPE, SIGTERM};
        match (code, signal) {
            (Some(0), _) => ExitKind::Clean,
            (Some(c), _) if c == i32::from(shared::exit::EXIT_CONFIG) => ExitKind::Config,
            (None, Some(s))
                if [SIGTERM, SIGINT, SIGHUP, SIGPIPE]
                    .iter()
                    .any(|&g| g as i32 == s) =>
            {
                ExitKind::Clean
            }
            _ => ExitKind::Failure,
        }
    }

    /// The kind of a child's exit status.
    pub fn of_status(status: ExitStatus) -> Self {
        use std::os::unix::process::ExitStatusExt;
        Self::of(status.code(), status.signal())
    }
}

/// What to do about a failed service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Start it again at this time.
    RestartAt(Duration),
    /// Give up: it has been started `starts` times within the last [`START_LIMIT_INTERVAL`].
    GiveUp {
        /// Starts within the window.
        starts: usize,
    },
}

/// The starts of one service within the last [`START_LIMIT_INTERVAL`], which decide whether
/// it may be started again after a failure.
#[derive(Debug, Clone, Default)]
pub struct RestartBudget {
    starts: VecDeque<Duration>,
}

impl RestartBudget {
    /// A budget with no start yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Notes a start at `at` (the first one too).
    pub fn started(&mut self, at: Duration) {
        self.starts.push_back(at);
    }

    /// Starts within the window that ends at `at`.
    pub fn starts_within(&self, at: Duration) -> usize {
        self.starts
            .iter()
            .filter(|&&s| at.saturating_sub(s) < START_LIMIT_INTERVAL)
            .count()
    }

    /// After a failure at `failed_at`: restart [`RESTART_DELAY`] later, or give up if that
    /// start would be more than [`START_LIMIT_BURST`] within [`START_LIMIT_INTERVAL`].
    pub fn on_failure(&mut self, failed_at: Duration) -> Decision {
        let at = failed_at + RESTART_DELAY;
        while self
            .starts
            .front()
            .is_some_and(|&s| at.saturating_sub(s) >= START_LIMIT_INTERVAL)
        {
            self.starts.pop_front();
        }
        let starts = self.starts_within(at);
        if starts >= START_LIMIT_BURST {
            Decision::GiveUp { starts }
        } else {
            Decision::RestartAt(at)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(seconds: f64) -> Duration {
        Duration::from_secs_f64(seconds)
    }

    #[test]
    fn a_failure_is_restarted_half_a_second_later() {
        let mut b = RestartBudget::new();
        b.started(s(0.0));
        assert_eq!(b.on_failure(s(10.0)), Decision::RestartAt(s(10.5)));
    }

    #[test]
    fn the_fifth_failure_within_a_minute_gives_up_as_systemds_start_limit_does() {
        let mut b = RestartBudget::new();
        b.started(s(0.0));
        // Four failures, each restarted: five starts in all.
        for i in 1..=4 {
            let failed = s(i as f64);
            match b.on_failure(failed) {
                Decision::RestartAt(at) => b.started(at),
                d => panic!("failure {i}: {d:?}"),
            }
        }
        assert_eq!(b.starts_within(s(5.0)), 5);
        // A sixth start is refused.
        assert_eq!(b.on_failure(s(5.0)), Decision::GiveUp { starts: 5 });
    }

    #[test]
    fn starts_older_than_the_window_no_longer_count() {
        let mut b = RestartBudget::new();
        b.started(s(0.0));
        for i in 1..=4 {
            let Decision::RestartAt(at) = b.on_failure(s(i as f64)) else {
                panic!("failure {i} gave up");
            };
            b.started(at);
        }
        // The first start (at 0 s) is out of the window of a restart at 60.5 s: four left.
        assert_eq!(b.on_failure(s(60.0)), Decision::RestartAt(s(60.5)));
        // Just inside it, it still counts.
        let mut c = RestartBudget::new();
        for t in [0.0, 1.5, 2.5, 3.5, 4.5] {
            c.started(s(t));
        }
        assert_eq!(c.on_failure(s(59.0)), Decision::GiveUp { starts: 5 });
    }

    #[test]
    fn clean_exits_and_config_errors_are_not_failures() {
        use nix::sys::signal::Signal;
        assert_eq!(ExitKind::of(Some(0), None), ExitKind::Clean);
        assert_eq!(
            ExitKind::of(None, Some(Signal::SIGTERM as i32)),
            ExitKind::Clean
        );
        assert_eq!(
            ExitKind::of(None, Some(Signal::SIGINT as i32)),
            ExitKind::Clean
        );
        assert_eq!(ExitKind::of(Some(2), None), ExitKind::Config);
        assert_eq!(ExitKind::of(Some(1), None), ExitKind::Failure);
        assert_eq!(ExitKind::of(Some(3), None), ExitKind::Failure);
        assert_eq!(
            ExitKind::of(None, Some(Signal::SIGKILL as i32)),
            ExitKind::Failure
        );
        assert_eq!(
            ExitKind::of(None, Some(Signal::SIGSEGV as i32)),
            ExitKind::Failure
        );
        assert_eq!(
            ExitKind::of(None, Some(Signal::SIGABRT as i32)),
            ExitKind::Failure
        );
    }

    #[test]
    fn every_unit_restarts_as_this_policy_does() {
        let units = [
            include_str!("../../../deploy/systemd/bilateral-device.service"),
            include_str!("../../../deploy/systemd/bilateral-control.service"),
            include_str!("../../../deploy/systemd/bilateral-inference.service"),
            include_str!("../../../deploy/systemd/bilateral-logger.service"),
            include_str!("../../../deploy/systemd/bilateral-bridge.service"),
            include_str!("../../../deploy/systemd/bilateral-view.service"),
        ];
        let expected = [
            "Restart=on-failure".to_owned(),
            format!("RestartSec={}", RESTART_DELAY.as_secs_f64()),
            format!("StartLimitIntervalSec={}", START_LIMIT_INTERVAL.as_secs()),
            format!("StartLimitBurst={START_LIMIT_BURST}"),
            format!("RestartPreventExitStatus={}", shared::exit::EXIT_CONFIG),
        ];
        for unit in units {
            let name = unit
                .lines()
                .find(|l| l.starts_with("Description="))
                .unwrap_or("?");
            for line in &expected {
                assert!(
                    unit.lines().any(|l| l.trim() == line),
                    "{name}: no `{line}`"
                );
            }
        }
    }
}
