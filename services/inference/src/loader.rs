//! Loading and checking models off the policy's path. A [`Loader`] thread opens each requested
//! file in ONNX Runtime and checks it (graph names and shapes, metadata, commands of the kind
//! the control mode applies (model 2 and model 3 both give master commands), the frame schema
//! version, a policy period of whole control periods, a dry run with finite outputs); the
//! inference loop only ever receives a model that passed, and swaps it in at a step boundary.
//! Replaced models are handed back to the thread to be dropped there, so the loop never waits
//! for ONNX Runtime to free a session either.

use onnx_policy::{OrtPolicy, RuntimeError};
use shared::{frames, SCHEMA_VERSION};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, Sender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Why a model was refused.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// ONNX Runtime or the file refused it (each kind of bad file has its own variant).
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Its policy period is not a whole number of control periods.
    #[error(
        "{path}: policy period {found} s is not a whole number of control periods ({control} s)"
    )]
    WrongPeriod {
        /// The file.
        path: PathBuf,
        /// The control period (s).
        control: f64,
        /// The model's (s).
        found: f64,
    },
    /// Its commands are not of the kind the running control mode applies.
    #[error(
        "{path}: model_kind is {found}, expected {} (control runs a mode for {}; kind {found} gives {})",
        kinds_giving(*serves),
        commands_name(Some(*serves)),
        commands_name(frames::model_kind::commands_of(*found))
    )]
    WrongCommands {
        /// The file.
        path: PathBuf,
        /// `frames::model_kind` of the commands the mode applies.
        serves: u32,
        /// The model's kind.
        found: u32,
    },
}

/// The model kinds that give commands of kind `commands`, as refusals name them.
fn kinds_giving(commands: u32) -> &'static str {
    match commands {
        frames::model_kind::TORQUE_REFERENCE => "1",
        frames::model_kind::MASTER_COMMAND => "2 or 3",
        _ => "none this runtime knows",
    }
}

/// What a kind of commands is called in refusals.
fn commands_name(kind: Option<u32>) -> &'static str {
    match kind {
        Some(frames::model_kind::TORQUE_REFERENCE) => "slave torque references (model 1)",
        Some(frames::model_kind::MASTER_COMMAND) => "master commands (models 2 and 3)",
        _ => "no command this runtime knows",
    }
}

/// What the process serves, that every model must match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Requirements {
    /// `frames::model_kind` of the commands the control mode applies: 1 (model 1's torque
    /// references) or 2 (master commands, which model 2 gives one a step and model 3 in chunks).
    pub commands: u32,
    /// The control period (s): a model steps every whole number of them.
    pub control_period_s: f64,
}

/// Opens and checks the model at `path` against `required`.
pub fn open_checked(
    path: &Path,
    library: Option<&Path>,
    required: &Requirements,
) -> Result<OrtPolicy, LoadError> {
    check(OrtPolicy::open(path, library)?, required)
}

/// Checks an opened model against `required`: its commands' kind, schema version, the rest of
/// the policy contract (units, ranges, the kind's outputs, timing), policy period, and a dry
/// run with finite outputs.
pub fn check(mut policy: OrtPolicy, required: &Requirements) -> Result<OrtPolicy, LoadError> {
    let kind = policy.metadata().model_kind;
    if frames::model_kind::commands_of(kind) != Some(required.commands) {
        return Err(LoadError::WrongCommands {
            path: policy.path().to_path_buf(),
            serves: required.commands,
            found: kind,
        });
    }
    policy.check_compatible(kind, SCHEMA_VERSION)?;
    policy.check_contract()?;
    if let Some(e) = wrong_period(
        policy.path(),
        policy.metadata().policy_period_s,
        required.control_period_s,
    ) {
        return Err(e);
    }
    policy.dry_run()?;
    Ok(policy)
}

/// The refusal of a model at `path` whose policy period `found` (s) is not a whole number of
/// control periods `control` (s); `None` when it is.
pub fn wrong_period(path: &Path, found: f64, control: f64) -> Option<LoadError> {
    let periods = found / control;
    let whole = periods.round() >= 1.0 && (periods - periods.round()).abs() * control <= 1e-9;
    (!whole).then(|| LoadError::WrongPeriod {
        path: path.to_path_buf(),
        control,
        found,
    })
}

/// The outcome of one request.
#[derive(Debug)]
pub struct Loaded {
    /// The request it answers.
    pub request_id: u64,
    /// The requested file.
    pub path: PathBuf,
    /// The checked model, or why it was refused.
    pub result: Result<OrtPolicy, LoadError>,
    /// Time spent opening and checking (wall clock).
    pub took: Duration,
}

enum Job {
    Load(u64, PathBuf),
    Drop(Box<OrtPolicy>),
}

/// The loading thread.
#[derive(Debug)]
pub struct Loader {
    jobs: Option<Sender<Job>>,
    done: Receiver<Loaded>,
    thread: Option<JoinHandle<()>>,
}

impl Loader {
    /// Starts the thread; every model it loads must meet `required`.
    pub fn spawn(library: Option<PathBuf>, required: Requirements) -> std::io::Result<Self> {
        let (jobs, inbox) = mpsc::channel::<Job>();
        let (outbox, done) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("inference-loader".into())
            .spawn(move || {
                for job in inbox {
                    match job {
                        Job::Load(request_id, path) => {
                            let start = Instant::now();
                            let result = open_checked(&path, library.as_deref(), &required);
                            let loaded = Loaded {
                                request_id,
                                path,
                                result,
                                took: start.elapsed(),
                            };
                            if outbox.send(loaded).is_err() {
                                return;
                            }
                        }
                        Job::Drop(policy) => drop(policy),
                    }
                }
            })?;
        Ok(Self {
            jobs: Some(jobs),
            done,
            thread: Some(thread),
        })
    }

    /// Queues a load of `path` (never blocks).
    pub fn request(&self, request_id: u64, path: PathBuf) {
        if let Some(jobs) = &self.jobs {
            let _ = jobs.send(Job::Load(request_id, path));
        }
    }

    /// Hands a replaced model to the thread to be dropped there (never blocks).
    pub fn dispose(&self, policy: OrtPolicy) {
        if let Some(jobs) = &self.jobs {
            let _ = jobs.send(Job::Drop(Box::new(policy)));
        }
    }

    /// A finished load, if one is ready (never blocks).
    pub fn finished(&self) -> Option<Loaded> {
        self.done.try_recv().ok()
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        self.jobs.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn committed(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../models")
            .join(name)
    }

    fn serving(commands: u32) -> Requirements {
        Requirements {
            commands,
            control_period_s: 0.001,
        }
    }

    #[test]
    fn model_2s_mode_takes_model_2_and_model_3_and_refuses_model_1() {
        let master = serving(frames::model_kind::MASTER_COMMAND);
        for name in ["model2.onnx", "model3.onnx"] {
            let p = open_checked(&committed(name), None, &master)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(p.metadata().policy_period_s > 0.0);
        }
        let e = open_checked(&committed("model1.onnx"), None, &master).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::WrongCommands {
                    serves: 2,
                    found: 1,
                    ..
                }
            ),
            "{e}"
        );
        let text = e.to_string();
        assert!(text.contains("model_kind is 1, expected 2 or 3"), "{text}");
        assert!(text.contains("slave torque references (model 1)"), "{text}");
        assert!(text.contains("master commands (models 2 and 3)"), "{text}");
        // And model 1's mode refuses model 3.
        let torque = serving(frames::model_kind::TORQUE_REFERENCE);
        let e = open_checked(&committed("model3.onnx"), None, &torque).unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::WrongCommands {
                    serves: 1,
                    found: 3,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn a_policy_period_must_be_whole_control_periods() {
        let p = Path::new("m.onnx");
        assert!(wrong_period(p, 0.02, 0.001).is_none());
        assert!(wrong_period(p, 0.01, 0.001).is_none());
        assert!(wrong_period(p, 0.001, 0.001).is_none());
        assert!(wrong_period(p, 0.004, 0.001).is_none());
        let e = wrong_period(p, 0.0125, 0.001).expect("12.5 periods");
        assert!(
            e.to_string()
                .contains("not a whole number of control periods"),
            "{e}"
        );
        assert!(
            wrong_period(p, 0.0004, 0.001).is_some(),
            "less than one period"
        );
        assert!(wrong_period(p, 0.0, 0.001).is_some());
    }
}
