//! The one skeleton every service process runs: the arguments they all take, logging, the
//! configuration, signal-owned shutdown, the health-log thread, the real-time set-up of the
//! loops that need it, the service's own work, and the exit code that says how it ended. A
//! service's `main` describes itself in a [`Spec`] and hands its work to [`run`]; the work
//! gets a [`Context`] and reads as its loop only.

use crate::exit::{EXIT_CONFIG, EXIT_OK, EXIT_RESOURCE};
use crate::frames::service_id;
use crate::ipc::{Ipc, IpcError};
use crate::loop_report::LoopReport;
use crate::realtime::Setup;
use crate::shutdown::Shutdown;
use crate::units::{nanos_from_seconds, Nanos};
use crate::{health_log, Config};
use std::path::PathBuf;
use std::process::ExitCode;

/// The arguments every service takes (flatten them into the service's own).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// Configuration file (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// iceoryx2 prefix; overrides `runtime.prefix`.
    #[arg(long)]
    pub prefix: Option<String>,
}

impl CommonArgs {
    /// The configuration these arguments name: the file (or the defaults) with the prefix
    /// override, validated.
    pub fn load(&self) -> Result<Config, crate::ConfigError> {
        crate::process::load_config(self.config.as_deref(), self.prefix.as_deref())
    }
}

/// What a service is.
#[derive(Debug, Clone, Copy)]
pub struct Spec {
    /// Its short name in logs (`device`).
    pub name: &'static str,
    /// Its [`service_id`].
    pub id: u32,
    /// Words for its health state.
    pub describe: fn(u32) -> String,
    /// For a real-time loop (device, control): the CPU its config pins it to. `None` for the
    /// others, which get no real-time set-up.
    pub realtime_cpu: Option<fn(&Config) -> Option<usize>>,
}

impl Spec {
    /// The device process.
    pub const fn device(describe: fn(u32) -> String) -> Self {
        Self {
            name: "device",
            id: service_id::DEVICE,
            describe,
            realtime_cpu: Some(|c| c.runtime.device_cpu),
        }
    }

    /// The control process.
    pub const fn control(describe: fn(u32) -> String) -> Self {
        Self {
            name: "control",
            id: service_id::CONTROL,
            describe,
            realtime_cpu: Some(|c| c.runtime.control_cpu),
        }
    }
}

/// How a service's work failed, and so its exit code.
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    /// Bad arguments or configuration (exit code 2; systemd does not restart on it).
    #[error("{0:#}")]
    Config(anyhow::Error),
    /// A resource could not be set up or written (exit code 3).
    #[error("{0:#}")]
    Resource(anyhow::Error),
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Self::Resource(e)
    }
}

impl From<IpcError> for Failure {
    fn from(e: IpcError) -> Self {
        Self::Resource(e.into())
    }
}

impl Failure {
    /// The exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) => EXIT_CONFIG,
            Self::Resource(_) => EXIT_RESOURCE,
        }
    }
}

/// What the service's work gets.
pub struct Context {
    /// The validated configuration.
    pub config: Config,
    /// Raised by SIGTERM and SIGINT.
    pub shutdown: Shutdown,
    /// The real-time set-up the loop got (nothing asked for outside device and control).
    pub setup: Setup,
    spec: Spec,
    log: Option<health_log::Sender>,
}

impl std::fmt::Debug for Context {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Context")
            .field("service", &self.spec.name)
            .finish()
    }
}

impl Context {
    /// The iceoryx2 prefix.
    pub fn prefix(&self) -> &str {
        &self.config.runtime.prefix
    }

    /// The service's health period (ns), at least `floor`.
    pub fn health_every(&self, floor: Nanos) -> Nanos {
        nanos_from_seconds(self.config.runtime.health_period_s).max(floor)
    }

    /// The loop's report, publishing through `ipc` every `every` ns from `now` and feeding the
    /// health-log thread. Call it once: the thread's end of the ring goes with it.
    pub fn report(&mut self, ipc: &Ipc, every: Nanos, now: Nanos) -> Result<LoopReport, IpcError> {
        LoopReport::new(ipc, self.spec.id, every, now, self.log.take())
    }

    /// The loop's end of the health-log ring, for a service that builds its own health
    /// frames instead of a [`LoopReport`] (the bridge). Call it once.
    pub fn health_log(&mut self) -> Option<health_log::Sender> {
        self.log.take()
    }

    /// A context without a process around it, for tests and in-process use.
    pub fn detached(config: Config, spec: Spec) -> Self {
        Self {
            config,
            shutdown: Shutdown::new(),
            setup: crate::realtime::prepare(0, None),
            spec,
            log: None,
        }
    }
}

/// Runs a service: logging (keep nothing else on stderr), the configuration `config` (its
/// error is the exit code 2), signals, the health-log thread, the real-time set-up for device
/// and control (after the log thread exists, so that only the loop runs at real-time
/// priority), then `work`, whose `Ok` is a summary line for the log. Returns the exit code.
pub fn run(
    spec: Spec,
    config: Result<Config, impl Into<anyhow::Error>>,
    work: impl FnOnce(&mut Context) -> Result<String, Failure>,
) -> ExitCode {
    let _log = crate::process::init_logging();
    let name = spec.name;
    let code = match start(spec, config.map_err(Into::into), work) {
        Ok(summary) => {
            tracing::info!("{name}: stopped; {summary}");
            EXIT_OK
        }
        Err(e) => {
            tracing::error!("{name}: {e}");
            e.exit_code()
        }
    };
    ExitCode::from(code)
}

fn start(
    spec: Spec,
    config: anyhow::Result<Config>,
    work: impl FnOnce(&mut Context) -> Result<String, Failure>,
) -> Result<String, Failure> {
    let config = config.map_err(Failure::Config)?;
    let shutdown = Shutdown::on_signals()
        .map_err(|e| Failure::Resource(anyhow::anyhow!("cannot install signal handlers: {e}")))?;
    let (tx, rx) = health_log::channel();
    let thread = health_log::spawn(rx, spec.name, spec.describe, shutdown.clone())
        .map_err(|e| Failure::Resource(anyhow::anyhow!("cannot start the health log: {e}")))?;
    let setup = match spec.realtime_cpu {
        Some(cpu) => {
            let setup = crate::realtime::prepare(config.runtime.realtime_priority, cpu(&config));
            crate::realtime::report(spec.name, &setup);
            setup
        }
        None => crate::realtime::prepare(0, None),
    };
    let mut ctx = Context {
        config,
        shutdown: shutdown.clone(),
        setup,
        spec,
        log: Some(tx),
    };
    let result = work(&mut ctx);
    shutdown.request();
    let _ = thread.join();
    result
}
