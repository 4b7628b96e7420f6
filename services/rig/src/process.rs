//! Starting the service processes as children under one iceoryx2 prefix and stopping them:
//! what `bilateral up` and `bilateral record` do for a lab bench, and what the end-to-end tests
//! do. Binaries are looked up beside the running executable (or one directory up, for test
//! executables in `target/*/deps`).

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Why a service could not be started, or did not come up.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The path of the running executable is unknown.
    #[error("cannot find the running executable: {0}")]
    CurrentExe(std::io::Error),
    /// The service's binary is not beside this executable.
    #[error("cannot find {binary} beside {exe}: build the workspace first (cargo build --release --workspace)")]
    NoBinary {
        /// The binary's file name.
        binary: &'static str,
        /// This executable.
        exe: String,
    },
    /// The log file could not be opened.
    #[error("cannot open log {path}: {source}")]
    Log {
        /// The file.
        path: String,
        /// The reason.
        source: std::io::Error,
    },
    /// The process could not be started.
    #[error("cannot start {path}: {source}")]
    Spawn {
        /// The binary.
        path: String,
        /// The reason.
        source: std::io::Error,
    },
    /// The health topic could not be opened.
    #[error(transparent)]
    Ipc(#[from] shared::ipc::IpcError),
    /// Services started but did not report health in time.
    #[error("no health from {missing} within {seconds:.1} s")]
    NotReady {
        /// The services that did not report, comma-separated.
        missing: String,
        /// How long it waited (s).
        seconds: f64,
    },
    /// Services started but did not report health in time, where it must come through the
    /// bridges from the other side.
    #[error("no health from {missing} within {seconds:.1} s through the bridge: is the far side running and reachable?")]
    NotReadyThrough {
        /// The services that did not report, comma-separated.
        missing: String,
        /// How long it waited (s).
        seconds: f64,
    },
    /// A frame a start waits for did not come.
    #[error("no frame on {topic} within {seconds:.1} s through the bridge: is the master side reachable?")]
    NoFrame {
        /// The topic.
        topic: &'static str,
        /// How long it waited (s).
        seconds: f64,
    },
    /// The topology cannot be started.
    #[error(transparent)]
    Topology(#[from] crate::topology::TopologyError),
    /// A far node, but no far side in the environment.
    #[error("the topology has far-side nodes but the environment no far side")]
    NoFarSide,
    /// A node could not be placed (its network namespace, its clock).
    #[error("cannot place {node}: {source}")]
    Place {
        /// The node.
        node: &'static str,
        /// The reason.
        source: std::io::Error,
    },
    /// The supervisor gave up on a node while waiting for an event (the reason).
    #[error("{0}")]
    GaveUp(String),
    /// The awaited event did not come.
    #[error("nothing happened within {seconds:.1} s")]
    NothingHappened {
        /// How long it waited (s).
        seconds: f64,
    },
    /// No node of that name or service in the topology.
    #[error("no {0} in this run")]
    NoNode(String),
    /// The node is not running (dead and waiting for its restart).
    #[error("{0} is not running")]
    NotRunning(String),
    /// A signal could not be sent.
    #[error("cannot signal {node}: {reason}")]
    Signal {
        /// The node.
        node: String,
        /// The reason.
        reason: String,
    },
}

impl SuperviseError {
    /// Its exit class: a service that started but did not come up ran and failed; the rest
    /// are resources that could not be set up.
    pub fn exit_class(&self) -> shared::exit::ExitClass {
        match self {
            SuperviseError::NotReady { .. }
            | SuperviseError::NotReadyThrough { .. }
            | SuperviseError::NoFrame { .. }
            | SuperviseError::NotRunning(_)
            | SuperviseError::GaveUp(_)
            | SuperviseError::NothingHappened { .. } => shared::exit::ExitClass::Failed,
            SuperviseError::Topology(_) | SuperviseError::NoFarSide | SuperviseError::NoNode(_) => {
                shared::exit::ExitClass::BadInput
            }
            _ => shared::exit::ExitClass::Resource,
        }
    }
}

/// The service binaries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Service {
    /// `bilateral-device`
    Device,
    /// `bilateral-control`
    Control,
    /// `bilateral-logger`
    Logger,
    /// `bilateral-inference`
    Inference,
    /// `bilateral-bridge`
    Bridge,
    /// `bilateral-view`
    View,
}

impl Service {
    /// The id it publishes its health under.
    pub fn health_id(self) -> u32 {
        match self {
            Service::Device => shared::frames::service_id::DEVICE,
            Service::Control => shared::frames::service_id::CONTROL,
            Service::Logger => shared::frames::service_id::LOGGER,
            Service::Inference => shared::frames::service_id::INFERENCE,
            Service::Bridge => shared::frames::service_id::BRIDGE,
            Service::View => shared::frames::service_id::VIEW,
        }
    }

    /// The binary's file name.
    pub fn binary(self) -> &'static str {
        match self {
            Service::Device => "bilateral-device",
            Service::Control => "bilateral-control",
            Service::Logger => "bilateral-logger",
            Service::Inference => "bilateral-inference",
            Service::Bridge => "bilateral-bridge",
            Service::View => "bilateral-view",
        }
    }
}

/// Where the binary of `service` is: beside the current executable, or one directory up.
pub fn binary_path(service: Service) -> Result<PathBuf, SuperviseError> {
    let exe = std::env::current_exe().map_err(SuperviseError::CurrentExe)?;
    let mut dir = exe.parent().map(Path::to_path_buf);
    for _ in 0..2 {
        if let Some(d) = dir {
            let candidate = d.join(service.binary());
            if candidate.is_file() {
                return Ok(candidate);
            }
            dir = d.parent().map(Path::to_path_buf);
        }
    }
    Err(SuperviseError::NoBinary {
        binary: service.binary(),
        exe: exe.display().to_string(),
    })
}

/// A running service process.
#[derive(Debug)]
pub struct Running {
    /// Which service.
    pub service: Service,
    /// The child process.
    pub child: Child,
}

impl Running {
    /// Its process id.
    pub fn pid(&self) -> Pid {
        Pid::from_raw(self.child.id() as i32)
    }

    /// Sends `signal` to it.
    pub fn signal(&self, signal: Signal) -> nix::Result<()> {
        kill(self.pid(), signal)
    }

    /// Waits up to `timeout` for it to exit.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let start = Instant::now();
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return Some(status),
                Ok(None) if start.elapsed() < timeout => {
                    std::thread::sleep(Duration::from_millis(10))
                }
                _ => return None,
            }
        }
    }

    /// SIGTERM, then SIGKILL if it has not exited within `grace`. Returns its exit status.
    pub fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if let Ok(Some(status)) = self.child.try_wait() {
            return Some(status);
        }
        let _ = self.signal(Signal::SIGTERM);
        self.wait_timeout(grace).or_else(|| {
            let _ = self.child.kill();
            self.child.wait().ok()
        })
    }
}

/// How a service is started.
#[derive(Debug, Clone)]
pub struct Launch {
    /// Which service.
    pub service: Service,
    /// Arguments after `--prefix P` (and `--config F` if given).
    pub args: Vec<String>,
    /// Extra environment variables.
    pub env: Vec<(String, String)>,
}

impl Launch {
    /// A launch of `service` with extra `args`.
    pub fn new(service: Service, args: &[&str]) -> Self {
        Self {
            service,
            args: args.iter().map(|s| s.to_string()).collect(),
            env: Vec::new(),
        }
    }
}

/// Starts `launch` under `prefix`, with `config` if given; its output goes to `log` if given,
/// else to this process's stderr.
pub fn start(
    launch: &Launch,
    prefix: &str,
    config: Option<&Path>,
    log: Option<&Path>,
) -> Result<Running, SuperviseError> {
    spawn(launch.service, command(launch, prefix, config, log)?)
}

/// The command [`start`] runs, for a caller that adds to it before [`spawn`] (e.g. to start
/// it inside a network namespace, `lab::netlab::place`).
pub fn command(
    launch: &Launch,
    prefix: &str,
    config: Option<&Path>,
    log: Option<&Path>,
) -> Result<Command, SuperviseError> {
    let path = binary_path(launch.service)?;
    let mut cmd = Command::new(&path);
    cmd.arg("--prefix").arg(prefix);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    cmd.args(&launch.args)
        .envs(launch.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null());
    die_with_parent(&mut cmd);
    match log {
        Some(file) => {
            let f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(file)
                .and_then(|f| Ok((f.try_clone()?, f)))
                .map_err(|source| SuperviseError::Log {
                    path: file.display().to_string(),
                    source,
                })?;
            let (g, f) = f;
            cmd.stdout(f).stderr(g);
        }
        None => {
            cmd.stdout(Stdio::inherit()).stderr(Stdio::inherit());
        }
    }
    Ok(cmd)
}

/// Starts `cmd` (from [`command`]) as `service`.
pub fn spawn(service: Service, mut cmd: Command) -> Result<Running, SuperviseError> {
    let child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
        path: cmd.get_program().to_string_lossy().into_owned(),
        source,
    })?;
    Ok(Running { service, child })
}

/// Makes the child receive SIGTERM if this process dies (even by SIGKILL), so a killed
/// supervisor leaves no services behind. The signal follows the thread that spawned the child,
/// so services are spawned from the thread that supervises them for its whole life. A parent
/// that died between the fork and the `prctl` call is noticed (the parent process id changed)
/// and the child does not start. One that dies after it, before the `exec`, sends the SIGTERM
/// to a child that still has this process's handlers (a supervisor catches SIGTERM to stop its
/// services): the handler's copy in the child would swallow it and the service would run on
/// with no parent (seen once in `tests/up.rs`, a device still running 20 s after `up` was
/// killed). So the child takes SIGTERM's default action back first: until the service
/// installs its own handler, a SIGTERM ends it.
#[allow(unsafe_code)]
fn die_with_parent(cmd: &mut Command) {
    use nix::sys::signal::{signal, SigHandler};
    use std::os::unix::process::CommandExt;
    let parent = nix::unistd::getpid();
    // SAFETY: the closure runs in the forked child before exec and only calls sigaction,
    // prctl and getppid, which are async-signal-safe; it touches no memory shared with the
    // parent. Setting the default action installs no handler.
    unsafe {
        cmd.pre_exec(move || {
            signal(Signal::SIGTERM, SigHandler::SigDfl).map_err(std::io::Error::from)?;
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from)?;
            if nix::unistd::getppid() != parent {
                return Err(std::io::Error::other(
                    "the supervisor died while starting it",
                ));
            }
            Ok(())
        });
    }
}

/// Stops services in the given order (each SIGTERM, then SIGKILL after `grace`).
pub fn stop_all(services: &mut [Running], grace: Duration) -> Vec<(Service, Option<ExitStatus>)> {
    services
        .iter_mut()
        .map(|r| (r.service, r.stop(grace)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nix::sys::signal::{signal, SigHandler};
    use std::os::unix::process::{CommandExt, ExitStatusExt};

    extern "C" fn caught(_: nix::libc::c_int) {}

    /// The supervisor's death signal arriving after `prctl` but before `exec`, while the child
    /// still has the supervisor's SIGTERM handler, ends the child instead of being swallowed
    /// by that handler's copy (the child would otherwise run on, orphaned).
    #[test]
    #[allow(unsafe_code)]
    fn a_sigterm_between_fork_and_exec_ends_the_child() {
        // This test process catches SIGTERM, as a supervisor does.
        // SAFETY: the handler does nothing, so it is async-signal-safe.
        unsafe { signal(Signal::SIGTERM, SigHandler::Handler(caught)) }.unwrap();
        let mut cmd = Command::new("sleep");
        cmd.arg("30");
        die_with_parent(&mut cmd);
        // The parent's death, as the child sees it, right after die_with_parent's checks.
        // SAFETY: raise is async-signal-safe.
        unsafe {
            cmd.pre_exec(|| {
                nix::sys::signal::raise(Signal::SIGTERM).map_err(std::io::Error::from)?;
                Ok(())
            });
        }
        let mut child = cmd.spawn().expect("forks");
        let start = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break Some(s);
            }
            if start.elapsed() > Duration::from_secs(10) {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let status = status.expect("the child took the SIGTERM and did not run on for 10 s");
        assert_eq!(status.signal(), Some(Signal::SIGTERM as i32), "{status:?}");
    }
}
