//! The services of a running bench under supervision, restarted as the systemd units restart
//! them ([`crate::restart`]): what `up`, `record`, the fault matrix and the chaos run share.

use crate::bench::stop_bench;
use crate::process::{self, Launch, Running, Service};
use crate::restart::{Decision, ExitKind, RestartBudget};
use shared::shutdown::Shutdown;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The services of a running bench under supervision, as the systemd units supervise them
/// ([`crate::restart`]): one that fails is started again 0.5 s later (a logger idle, without the
/// episode it was recording), at most 5 starts within 60 s; one that exits cleanly, with a
/// config error, too often, or cannot be started again makes it give up.
pub struct Supervisor {
    slots: Vec<Slot>,
    prefix: String,
    config: Option<PathBuf>,
    log: Option<PathBuf>,
    origin: Instant,
}

struct Slot {
    service: Service,
    restart: Launch,
    running: Option<Running>,
    budget: RestartBudget,
    restart_at: Option<Duration>,
    restarts: u32,
}

/// One restart a [`Supervisor`] made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Restart {
    /// Which service.
    pub service: Service,
    /// How it had exited.
    pub exit: String,
}

impl Supervisor {
    /// Supervises `running` (as [`start_bench`] returned them, in start order); a failed one
    /// is started again as the launch of the same service in `restarts` says.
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
        }
    }

    /// Watches the services until `shutdown` is raised or `done` says so (`None`), restarting
    /// those that fail, or until it gives up on one (the reason is returned; the others are
    /// still running: [`Supervisor::stop`] stops them).
    pub fn supervise_until(
        &mut self,
        shutdown: &Shutdown,
        mut done: impl FnMut() -> bool,
    ) -> Option<String> {
        while !shutdown.requested() && !done() {
            if let Some(reason) = self.step() {
                return Some(reason);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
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
                match ExitKind::of_status(status) {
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
                                "up: {name} failed ({status}); starting it again in {:.1} s",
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
