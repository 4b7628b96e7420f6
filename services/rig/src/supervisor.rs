//! The services of a running bench under supervision, restarted as the systemd units restart
//! them ([`crate::restart`]): what `up`, `record`, the fault matrix and the chaos run share.

use crate::bench::stop_bench;
use crate::process::{self, Launch, Running, Service};
use crate::restart::{Decision, ExitKind, RestartBudget};
use nix::sys::signal::Signal;
use shared::clock::{Clock, MonotonicClock};
use shared::shutdown::Shutdown;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Which exits a [`Supervisor`] restarts, as the units' `Restart=` says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RestartPolicy {
    /// `Restart=on-failure` (the units', and `up`'s): a failure is restarted; a clean exit
    /// (code 0, SIGTERM) makes the supervisor give up, since nobody asked for it.
    #[default]
    OnFailure,
    /// `Restart=always` but for configuration errors: a clean exit is restarted too (the fault
    /// matrix and the chaos runs, whose SIGTERM is a fault, not a request to stop).
    Always,
}

/// What happened to a supervised service, and when (`CLOCK_MONOTONIC` ns, the clock the
/// frames are stamped with).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event {
    /// When the supervisor saw it.
    pub at_ns: u64,
    /// Which service.
    pub service: Service,
    /// What.
    pub kind: EventKind,
}

/// The kinds of [`Event`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// It exited: its exit code, or the signal that ended it.
    Exited {
        /// Exit code, if it exited.
        code: Option<i32>,
        /// The signal that ended it, if one did.
        signal: Option<i32>,
    },
    /// It was started again, with this pid.
    Restarted {
        /// The new process's id.
        pid: u32,
    },
}

/// The services of a running bench under supervision, as the systemd units supervise them
/// ([`crate::restart`]): one that fails is started again 0.5 s later (a logger idle, without the
/// episode it was recording), at most 5 starts within 60 s; one that exits cleanly (under
/// [`RestartPolicy::OnFailure`]), with a config error, too often, or cannot be started again
/// makes it give up. Every exit and restart is kept as an [`Event`].
pub struct Supervisor {
    slots: Vec<Slot>,
    prefix: String,
    config: Option<PathBuf>,
    log: Option<PathBuf>,
    origin: Instant,
    policy: RestartPolicy,
    clock: MonotonicClock,
    events: Vec<Event>,
}

struct Slot {
    service: Service,
    restart: Launch,
    running: Option<Running>,
    budget: RestartBudget,
    restart_at: Option<Duration>,
    restarts: u32,
}

impl Supervisor {
    /// Supervises `running` (as [`crate::bench::start_bench`] returned them, in start order);
    /// a failed one is started again as the launch of the same service in `restarts` says.
    pub fn new(
        running: Vec<Running>,
        restarts: &[Launch],
        prefix: &str,
        config: Option<&Path>,
        log: Option<&Path>,
    ) -> Self {
        let origin = Instant::now();
        let slots = running
            .into_iter()
            .map(|r| {
                let mut budget = RestartBudget::new();
                budget.started(Duration::ZERO);
                Slot {
                    service: r.service,
                    restart: restarts
                        .iter()
                        .find(|l| l.service == r.service)
                        .cloned()
                        .unwrap_or_else(|| Launch::new(r.service, &[])),
                    running: Some(r),
                    budget,
                    restart_at: None,
                    restarts: 0,
                }
            })
            .collect();
        Self {
            slots,
            prefix: prefix.to_owned(),
            config: config.map(Path::to_path_buf),
            log: log.map(Path::to_path_buf),
            origin,
            policy: RestartPolicy::OnFailure,
            clock: MonotonicClock::new(),
            events: Vec::new(),
        }
    }

    /// The same supervisor with another restart policy.
    pub fn with_policy(mut self, policy: RestartPolicy) -> Self {
        self.policy = policy;
        self
    }

    /// Every exit and restart so far, in order.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// Sends `signal` to `service`'s running process; an error if it is not running (dead and
    /// waiting for its restart, or not supervised here).
    pub fn signal(&self, service: Service, signal: Signal) -> Result<(), String> {
        let r = self
            .slots
            .iter()
            .find(|s| s.service == service)
            .and_then(|s| s.running.as_ref())
            .ok_or_else(|| format!("{} is not running", service.binary()))?;
        r.signal(signal)
            .map_err(|e| format!("cannot signal {}: {e}", service.binary()))
    }

    /// Whether `service`'s process is running (it may be stopped by SIGSTOP).
    pub fn is_running(&self, service: Service) -> bool {
        self.slots
            .iter()
            .any(|s| s.service == service && s.running.is_some())
    }

    /// Supervises for `duration` (restarting what fails), or until it gives up on a service
    /// (the reason is returned).
    pub fn supervise_for(&mut self, duration: Duration) -> Option<String> {
        let until = Instant::now() + duration;
        self.supervise_until(&Shutdown::new(), || Instant::now() >= until)
    }

    /// Supervises until an event that `wanted` accepts is kept (`Ok` with it), it gives up
    /// on a service, or `timeout` passes (`Err` saying which).
    pub fn wait_for_event(
        &mut self,
        timeout: Duration,
        wanted: impl Fn(&Event) -> bool,
    ) -> Result<Event, String> {
        let seen = self.events.len();
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            if let Some(reason) = self.step() {
                return Err(reason);
            }
            if let Some(e) = self.events[seen..].iter().find(|e| wanted(e)) {
                return Ok(*e);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Err(format!(
            "nothing happened within {:.1} s",
            timeout.as_secs_f64()
        ))
    }

    /// Watches the services until `shutdown` is raised or `done` says so (`None`), restarting
    /// those that fail, or until it gives up on one (the reason is returned; the others are
    /// still running: [`Supervisor::stop`] stops them).
    pub fn supervise_until(
        &mut self,
        shutdown: &Shutdown,
        done: impl FnMut() -> bool,
    ) -> Option<String> {
        self.supervise_until_each(shutdown, done, |_| {})
    }

    /// [`Supervisor::supervise_until`], calling `each` with the supervisor after every look at
    /// the services (every 20 ms): for a caller that shows them as they run (`up`'s console).
    pub fn supervise_until_each(
        &mut self,
        shutdown: &Shutdown,
        mut done: impl FnMut() -> bool,
        mut each: impl FnMut(&Supervisor),
    ) -> Option<String> {
        while !shutdown.requested() && !done() {
            if let Some(reason) = self.step() {
                return Some(reason);
            }
            each(self);
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// One look at every service: notes exits, starts those whose restart is due.
    fn step(&mut self) -> Option<String> {
        let now = self.origin.elapsed();
        for slot in &mut self.slots {
            if let Some(r) = slot.running.as_mut() {
                let Ok(Some(status)) = r.child.try_wait() else {
                    continue;
                };
                slot.running = None;
                let name = slot.service.binary();
                {
                    use std::os::unix::process::ExitStatusExt;
                    self.events.push(Event {
                        at_ns: self.clock.now(),
                        service: slot.service,
                        kind: EventKind::Exited {
                            code: status.code(),
                            signal: status.signal(),
                        },
                    });
                }
                let kind = match (ExitKind::of_status(status), self.policy) {
                    (ExitKind::Clean, RestartPolicy::Always) => ExitKind::Failure,
                    (k, _) => k,
                };
                match kind {
                    ExitKind::Clean => {
                        return Some(format!("{name} exited on its own ({status}), not restarted"))
                    }
                    ExitKind::Config => {
                        return Some(format!(
                            "{name} exited with a configuration error ({status}), not restarted"
                        ))
                    }
                    ExitKind::Failure => match slot.budget.on_failure(now) {
                        Decision::RestartAt(at) => {
                            tracing::warn!(
                                "up: {name} exited ({status}); starting it again in {:.1} s",
                                (at - now).as_secs_f64()
                            );
                            slot.restart_at = Some(at);
                        }
                        Decision::GiveUp { starts } => {
                            return Some(format!(
                                "{name} failed ({status}) after {starts} starts within {} s; gave up restarting it",
                                crate::restart::START_LIMIT_INTERVAL.as_secs()
                            ))
                        }
                    },
                }
            } else if slot.restart_at.is_some_and(|at| now >= at) {
                slot.restart_at = None;
                let name = slot.service.binary();
                match process::start(
                    &slot.restart,
                    &self.prefix,
                    self.config.as_deref(),
                    self.log.as_deref(),
                ) {
                    Ok(r) => {
                        slot.budget.started(now);
                        slot.restarts += 1;
                        self.events.push(Event {
                            at_ns: self.clock.now(),
                            service: slot.service,
                            kind: EventKind::Restarted { pid: r.child.id() },
                        });
                        tracing::warn!(
                            "up: {name} started again (restart {}, pid {})",
                            slot.restarts,
                            r.child.id()
                        );
                        slot.running = Some(r);
                    }
                    Err(e) => return Some(format!("{name} could not be started again: {e}")),
                }
            }
        }
        None
    }

    /// How many times each service was started again, of those that were.
    pub fn restarts(&self) -> Vec<(Service, u32)> {
        self.slots
            .iter()
            .filter(|s| s.restarts > 0)
            .map(|s| (s.service, s.restarts))
            .collect()
    }

    /// The restarts in words (`bilateral-inference restarted 1 time(s)`), empty if none.
    pub fn restarts_text(&self) -> String {
        self.restarts()
            .iter()
            .map(|(s, n)| format!("{} restarted {n} time(s)", s.binary()))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Stops the services still running: device first, logger last.
    pub fn stop(&mut self) {
        let mut running: Vec<Running> = self
            .slots
            .iter_mut()
            .filter_map(|s| {
                s.restart_at = None;
                s.running.take()
            })
            .collect();
        stop_bench(&mut running);
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop();
    }
}
