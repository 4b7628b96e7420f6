//! The command line's errors and exit codes ([`shared::exit`], the same for every binary): 0
//! success; 1 it ran but did not succeed; 2 bad arguments or configuration (the message names
//! the argument or key); 3 a resource could not be set up or written. Commands return `anyhow`
//! errors; [`exit_class`] finds the class in the error's chain (a [`CliError`], a
//! [`shared::ConfigError`], an iceoryx2 or I/O error, ...).

use shared::exit::ExitClass;

/// An error of the command line that knows its exit class.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct CliError {
    class: ExitClass,
    message: String,
}

impl CliError {
    /// A bad argument (exit code 2); `message` names it.
    pub fn bad_input(message: impl Into<String>) -> Self {
        Self {
            class: ExitClass::BadInput,
            message: message.into(),
        }
    }

    /// It ran and did not succeed (exit code 1); `message` says why.
    pub fn failed(message: impl Into<String>) -> Self {
        Self {
            class: ExitClass::Failed,
            message: message.into(),
        }
    }

    /// A resource that could not be set up or written (exit code 3).
    pub fn resource(message: impl Into<String>) -> Self {
        Self {
            class: ExitClass::Resource,
            message: message.into(),
        }
    }

    /// Its class.
    pub fn class(&self) -> ExitClass {
        self.class
    }
}

/// The exit class of a command's error: the first error in its chain that has one; an error
/// of none of these kinds ran and failed (1).
pub fn exit_class(error: &anyhow::Error) -> ExitClass {
    for cause in error.chain() {
        if let Some(e) = cause.downcast_ref::<rig::process::SuperviseError>() {
            return e.exit_class();
        }
        if let Some(e) = cause.downcast_ref::<CliError>() {
            return e.class();
        }
        if cause.is::<shared::ConfigError>() {
            return ExitClass::BadInput;
        }
        #[cfg(feature = "full")]
        if let Some(e) = cause.downcast_ref::<models::lerobot::LeRobotError>() {
            use models::lerobot::LeRobotError as L;
            match e {
                L::Exists(_) | L::Fps { .. } => return ExitClass::BadInput,
                L::Io { .. } => return ExitClass::Resource,
                _ => {}
            }
        }
        if cause.is::<shared::ipc::IpcError>()
            || cause.is::<std::io::Error>()
            || cause.is::<logger::episode::EpisodeError>()
            || cause.is::<csv::Error>()
        {
            return ExitClass::Resource;
        }
        if let Some(e) = cause.downcast_ref::<rig::process::SuperviseError>() {
            return e.exit_class();
        }
    }
    ExitClass::Failed
}

/// The refusal of a command a build without the feature `full` leaves out (`words`: the
/// command as typed), exit code 2, saying how to build it.
#[cfg(not(feature = "full"))]
pub fn not_in_this_build(words: &[String]) -> CliError {
    CliError::bad_input(format!(
        "`bilateral {}` is not in this build: `cargo build --release` leaves out train, export, view, faults, --remote and the benchmarks of inference, the bridge and the viewer (they need the trainer, the viewer or the lab crate); `cargo build --release --features bilateral-cli/full` builds them, as the test command does",
        words
            .iter()
            .take_while(|w| !w.starts_with('-'))
            .map(String::as_str)
            .collect::<Vec<_>>()
            .join(" ")
    ))
}
