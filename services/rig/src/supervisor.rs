//! The one lifecycle of a running system: a [`Topology`] started wave by wave with the
//! readiness waits between ([`Supervisor::start`]), watched and restarted as the systemd units
//! restart their services ([`crate::restart`]) or not at all ([`RestartPolicy::Never`]), and
//! stopped in the reverse of the start order (the device first) on [`Supervisor::stop`] or on
//! drop. What `up`, `record`, the fault matrix, chaos, the two-machine rigs and the benchmarks
//! share.

use crate::health::{wait_for_frame, wait_ready};
use crate::process::{self, Running, Service, SuperviseError};
use crate::restart::{Decision, ExitKind, RestartBudget};
use crate::topology::{Node, Ready, Side, Topology};
use nix::sys::signal::Signal;
use shared::clock::{Clock, MonotonicClock};
use shared::shutdown::Shutdown;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// How long to wait for a node's condition (its health, a frame) before its start: a bound on a
/// hung start, generous because a loaded machine can take seconds to open a large model (the
/// fault matrix's 3x2048 LSTM took more than 10 s with both cores busy).
pub const READY_TIMEOUT: Duration = Duration::from_secs(30);
/// How long a service may take to exit after SIGTERM before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(5);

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
    /// Nothing is restarted: any exit makes the supervisor give up (the benchmarks and the
    /// two-machine rigs, which restart by hand what they kill).
    Never,
}

/// What happened to a supervised node, and when (`CLOCK_MONOTONIC` ns, the clock the frames
/// are stamped with).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event {
    /// When the supervisor saw it.
    pub at_ns: u64,
    /// Which service.
    pub service: Service,
    /// Which node of the topology.
    pub node: &'static str,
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

/// Where one side's nodes run: its iceoryx2 prefix and configuration file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SideEnv {
    /// The prefix.
    pub prefix: String,
    /// The configuration file (`None`: the services' defaults).
    pub config: Option<PathBuf>,
}

/// Adds to a node's command before it is spawned: for a rig of two machines on one, it puts
/// the far side's nodes in their network namespace with a clock of their own (the lab crate's
/// network lab).
pub type Place = Box<dyn Fn(&Node, &mut Command) -> std::io::Result<()> + Send + Sync>;

/// Where a topology runs: each side's prefix and configuration, the file the processes' output
/// goes to (`None`: this process's stderr) and how nodes are placed.
pub struct Env {
    /// The lab's side.
    pub lab: SideEnv,
    /// The far side, for a topology with far nodes.
    pub far: Option<SideEnv>,
    /// The processes' output.
    pub log: Option<PathBuf>,
    /// How nodes are placed, if they need it.
    pub place: Option<Place>,
}

impl Env {
    /// One side on this machine under `prefix`.
    pub fn local(prefix: &str, config: Option<&Path>, log: Option<&Path>) -> Self {
        Self {
            lab: SideEnv {
                prefix: prefix.to_owned(),
                config: config.map(Path::to_path_buf),
            },
            far: None,
            log: log.map(Path::to_path_buf),
            place: None,
        }
    }

    /// The side `side`'s environment (the far side's must be given for a far node).
    fn side(&self, side: Side) -> Result<&SideEnv, SuperviseError> {
        match side {
            Side::Lab => Ok(&self.lab),
            Side::Far => self.far.as_ref().ok_or(SuperviseError::NoFarSide),
        }
    }
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env")
            .field("lab", &self.lab)
            .field("far", &self.far)
            .field("log", &self.log)
            .finish()
    }
}

#[derive(Debug, Default)]
struct Slot {
    running: Option<Running>,
    budget: RestartBudget,
    restart_at: Option<Duration>,
    restarts: u32,
}

/// A running [`Topology`]: its nodes' processes, watched and restarted as the systemd units
/// supervise them ([`crate::restart`]): one that fails is started again 0.5 s later (a logger
/// idle, without the episode it was recording), at most 5 starts within 60 s; one that exits
/// cleanly (under [`RestartPolicy::OnFailure`]), with a config error, too often, or that cannot
/// be started again makes it give up. Every exit and restart is kept as an [`Event`]. Dropping
/// it stops every node, the device first.
pub struct Supervisor {
    topology: Topology,
    env: Env,
    slots: Vec<Slot>,
    order: Vec<usize>,
    origin: Instant,
    policy: RestartPolicy,
    clock: MonotonicClock,
    events: Vec<Event>,
}

impl std::fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Supervisor")
            .field("env", &self.env)
            .field("policy", &self.policy)
            .field("slots", &self.slots)
            .finish()
    }
}

impl Supervisor {
    /// Starts `topology` in `env`, wave by wave: each wave's conditions are waited for (at
    /// most [`READY_TIMEOUT`] each), then its nodes are started in their declared order; last,
    /// every node of the last wave must report its health on its side. On failure everything
    /// started is stopped again. Supervised under [`RestartPolicy::OnFailure`] until
    /// [`Supervisor::with_policy`] says otherwise.
    pub fn start(topology: Topology, env: Env) -> Result<Self, SuperviseError> {
        let waves = topology.waves()?;
        let n = topology.nodes.len();
        let mut sup = Self {
            order: waves.iter().flatten().copied().collect(),
            slots: (0..n).map(|_| Slot::default()).collect(),
            topology,
            env,
            origin: Instant::now(),
            policy: RestartPolicy::OnFailure,
            clock: MonotonicClock::new(),
            events: Vec::new(),
        };
        for wave in &waves {
            let conditions: Vec<Ready> = wave
                .iter()
                .flat_map(|&i| sup.topology.nodes[i].after.iter().copied())
                .collect();
            sup.wait_for(&conditions)?;
            for &i in wave {
                let r = sup.spawn(i, false)?;
                let now = sup.origin.elapsed();
                let slot = &mut sup.slots[i];
                slot.budget.started(now);
                slot.running = Some(r);
            }
        }
        let last: Vec<Ready> = waves
            .last()
            .into_iter()
            .flatten()
            .map(|&i| {
                let node = &sup.topology.nodes[i];
                Ready::health(node.name, node.side)
            })
            .collect();
        sup.wait_for(&last)?;
        Ok(sup)
    }

    /// The same supervisor with another restart policy.
    pub fn with_policy(mut self, policy: RestartPolicy) -> Self {
        self.policy = policy;
        self
    }

    /// The services of its nodes in the order they were started (the reverse of the order
    /// they are stopped in).
    pub fn services(&self) -> Vec<Service> {
        self.order
            .iter()
            .map(|&i| self.topology.nodes[i].service)
            .collect()
    }

    /// Waits until every condition holds: health in one wait per prefix, its own side's
    /// first and what comes through the bridges after; then frames one by one.
    fn wait_for(&self, conditions: &[Ready]) -> Result<(), SuperviseError> {
        let mut by_prefix: Vec<(Side, Vec<u32>, bool)> = Vec::new();
        for r in conditions {
            let (on, id, through) = match *r {
                Ready::Health { node, on } => {
                    let n = self
                        .topology
                        .node(node)
                        .expect("the topology's waves checked every name");
                    (on, n.service.health_id(), n.side != on)
                }
                Ready::Elsewhere { service } => (Side::Lab, service.health_id(), true),
                Ready::Frame { .. } => continue,
            };
            match by_prefix
                .iter_mut()
                .find(|(s, _, t)| *s == on && *t == through)
            {
                Some((_, ids, _)) => {
                    if !ids.contains(&id) {
                        ids.push(id);
                    }
                }
                None => by_prefix.push((on, vec![id], through)),
            }
        }
        by_prefix.sort_by_key(|(_, _, through)| *through);
        for (side, ids, through) in by_prefix {
            let prefix = &self.env.side(side)?.prefix;
            wait_ready(prefix, &ids, READY_TIMEOUT).map_err(|e| match e {
                SuperviseError::NotReady { missing, seconds } if through => {
                    SuperviseError::NotReadyThrough { missing, seconds }
                }
                e => e,
            })?;
        }
        for r in conditions {
            if let Ready::Frame { topic, on, .. } = *r {
                let prefix = &self.env.side(on)?.prefix;
                if !wait_for_frame(prefix, topic.topic(), READY_TIMEOUT)? {
                    return Err(SuperviseError::NoFrame {
                        topic: topic.topic().name,
                        seconds: READY_TIMEOUT.as_secs_f64(),
                    });
                }
            }
        }
        Ok(())
    }

    /// Starts node `i` (its restart launch if `again`), placed as the environment says.
    fn spawn(&self, i: usize, again: bool) -> Result<Running, SuperviseError> {
        let node = &self.topology.nodes[i];
        let side = self.env.side(node.side)?;
        let launch = if again {
            node.restart_launch()
        } else {
            node.launch()
        };
        let mut cmd = process::command(
            &launch,
            &side.prefix,
            side.config.as_deref(),
            self.env.log.as_deref(),
        )?;
        if let Some(place) = &self.env.place {
            place(node, &mut cmd).map_err(|source| SuperviseError::Place {
                node: node.name,
                source,
            })?;
        }
        process::spawn(node.service, cmd)
    }

    /// A node's name in messages: its binary, with the side if it is the far one.
    fn label(&self, i: usize) -> String {
        let node = &self.topology.nodes[i];
        match node.side {
            Side::Lab => node.service.binary().to_owned(),
            Side::Far => format!("{} (far side)", node.service.binary()),
        }
    }

    /// Every exit and restart so far, in order.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    fn index(&self, node: &str) -> Result<usize, SuperviseError> {
        self.topology
            .nodes
            .iter()
            .position(|n| n.name == node)
            .ok_or_else(|| SuperviseError::NoNode(node.to_owned()))
    }

    /// The lab-side node of `service`.
    fn lab_index(&self, service: Service) -> Result<usize, SuperviseError> {
        self.topology
            .nodes
            .iter()
            .position(|n| n.service == service && n.side == Side::Lab)
            .ok_or_else(|| SuperviseError::NoNode(service.binary().to_owned()))
    }

    /// Sends `signal` to `service`'s running process (its lab-side node); an error if it is not
    /// running (dead and waiting for its restart, or not in the topology).
    pub fn signal(&self, service: Service, signal: Signal) -> Result<(), SuperviseError> {
        self.signal_node(self.topology.nodes[self.lab_index(service)?].name, signal)
    }

    /// Sends `signal` to the node named `node`.
    pub fn signal_node(&self, node: &str, signal: Signal) -> Result<(), SuperviseError> {
        let i = self.index(node)?;
        let r = self.slots[i]
            .running
            .as_ref()
            .ok_or_else(|| SuperviseError::NotRunning(self.label(i)))?;
        r.signal(signal).map_err(|e| SuperviseError::Signal {
            node: self.label(i),
            reason: e.to_string(),
        })
    }

    /// The running process of the node named `node`.
    pub fn running(&mut self, node: &str) -> Option<&mut Running> {
        let i = self.index(node).ok()?;
        self.slots[i].running.as_mut()
    }

    /// SIGKILLs the node named `node` and waits until it is gone (at most [`STOP_GRACE`]);
    /// under [`RestartPolicy::Never`] it stays down until [`Supervisor::restart_node`].
    pub fn kill_node(&mut self, node: &str) -> Result<(), SuperviseError> {
        self.signal_node(node, Signal::SIGKILL)?;
        if let Some(r) = self.running(node) {
            let _ = r.wait_timeout(STOP_GRACE);
        }
        Ok(())
    }

    /// Starts the node named `node` again by hand (stopping it first if it still runs), with
    /// its first launch's arguments.
    pub fn restart_node(&mut self, node: &str) -> Result<(), SuperviseError> {
        let i = self.index(node)?;
        if let Some(mut r) = self.slots[i].running.take() {
            r.stop(STOP_GRACE);
        }
        let r = self.spawn(i, false)?;
        let now = self.origin.elapsed();
        let slot = &mut self.slots[i];
        slot.budget.started(now);
        slot.restarts += 1;
        slot.running = Some(r);
        Ok(())
    }

    /// Whether `service`'s process (its lab-side node) is running (it may be stopped by
    /// SIGSTOP).
    pub fn is_running(&self, service: Service) -> bool {
        self.lab_index(service)
            .is_ok_and(|i| self.slots[i].running.is_some())
    }

    /// Supervises for `duration` (restarting what fails), or until it gives up on a node
    /// (the reason is returned).
    pub fn supervise_for(&mut self, duration: Duration) -> Option<String> {
        let until = Instant::now() + duration;
        self.supervise_until(&Shutdown::new(), || Instant::now() >= until)
    }

    /// Supervises until an event that `wanted` accepts is kept (`Ok` with it), it gives up
    /// on a node, or `timeout` passes (`Err` saying which).
    pub fn wait_for_event(
        &mut self,
        timeout: Duration,
        wanted: impl Fn(&Event) -> bool,
    ) -> Result<Event, SuperviseError> {
        let seen = self.events.len();
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            if let Some(reason) = self.step() {
                return Err(SuperviseError::GaveUp(reason));
            }
            if let Some(e) = self.events[seen..].iter().find(|e| wanted(e)) {
                return Ok(*e);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Err(SuperviseError::NothingHappened {
            seconds: timeout.as_secs_f64(),
        })
    }

    /// Watches the nodes until `shutdown` is raised or `done` says so (`None`), restarting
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
    /// the nodes (every 20 ms): for a caller that shows them as they run (`up`'s console).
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

    /// One look at every node: notes exits, starts those whose restart is due.
    fn step(&mut self) -> Option<String> {
        let now = self.origin.elapsed();
        for i in 0..self.slots.len() {
            let node = &self.topology.nodes[i];
            let (service, name) = (node.service, node.name);
            if let Some(r) = self.slots[i].running.as_mut() {
                let Ok(Some(status)) = r.child.try_wait() else {
                    continue;
                };
                self.slots[i].running = None;
                let label = self.label(i);
                {
                    use std::os::unix::process::ExitStatusExt;
                    self.events.push(Event {
                        at_ns: self.clock.now(),
                        service,
                        node: name,
                        kind: EventKind::Exited {
                            code: status.code(),
                            signal: status.signal(),
                        },
                    });
                }
                let kind = match (ExitKind::of_status(status), self.policy) {
                    (_, RestartPolicy::Never) => {
                        return Some(format!("{label} exited on its own ({status})"))
                    }
                    (ExitKind::Clean, RestartPolicy::Always) => ExitKind::Failure,
                    (k, _) => k,
                };
                match kind {
                    ExitKind::Clean => {
                        return Some(format!(
                            "{label} exited on its own ({status}), not restarted"
                        ))
                    }
                    ExitKind::Config => {
                        return Some(format!(
                            "{label} exited with a configuration error ({status}), not restarted"
                        ))
                    }
                    ExitKind::Failure => match self.slots[i].budget.on_failure(now) {
                        Decision::RestartAt(at) => {
                            tracing::warn!(
                                "up: {label} exited ({status}); starting it again in {:.1} s",
                                (at - now).as_secs_f64()
                            );
                            self.slots[i].restart_at = Some(at);
                        }
                        Decision::GiveUp { starts } => {
                            return Some(format!(
                                "{label} failed ({status}) after {starts} starts within {} s; gave up restarting it",
                                crate::restart::START_LIMIT_INTERVAL.as_secs()
                            ))
                        }
                    },
                }
            } else if self.slots[i].restart_at.is_some_and(|at| now >= at) {
                self.slots[i].restart_at = None;
                let label = self.label(i);
                match self.spawn(i, true) {
                    Ok(r) => {
                        let pid = r.child.id();
                        let slot = &mut self.slots[i];
                        slot.budget.started(now);
                        slot.restarts += 1;
                        slot.running = Some(r);
                        self.events.push(Event {
                            at_ns: self.clock.now(),
                            service,
                            node: name,
                            kind: EventKind::Restarted { pid },
                        });
                        tracing::warn!(
                            "up: {label} started again (restart {}, pid {pid})",
                            self.slots[i].restarts
                        );
                    }
                    Err(e) => return Some(format!("{label} could not be started again: {e}")),
                }
            }
        }
        None
    }

    /// How many times each service was started again, of those that were (lab-side nodes).
    pub fn restarts(&self) -> Vec<(Service, u32)> {
        self.topology
            .nodes
            .iter()
            .zip(&self.slots)
            .filter(|(n, s)| n.side == Side::Lab && s.restarts > 0)
            .map(|(n, s)| (n.service, s.restarts))
            .collect()
    }

    /// The restarts in words (`bilateral-inference restarted 1 time(s)`), empty if none.
    pub fn restarts_text(&self) -> String {
        (0..self.slots.len())
            .filter(|&i| self.slots[i].restarts > 0)
            .map(|i| {
                format!(
                    "{} restarted {} time(s)",
                    self.label(i),
                    self.slots[i].restarts
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Stops the nodes still running in the reverse of the start order (the device first,
    /// the logger last): SIGTERM, then SIGKILL after [`STOP_GRACE`].
    pub fn stop(&mut self) {
        for &i in self.order.iter().rev() {
            self.slots[i].restart_at = None;
            let Some(mut r) = self.slots[i].running.take() else {
                continue;
            };
            match r.stop(STOP_GRACE) {
                Some(s) if s.success() => {}
                Some(s) => tracing::warn!("{} exited with {s}", self.label(i)),
                None => tracing::warn!("{} did not report its exit", self.label(i)),
            }
        }
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop();
    }
}
