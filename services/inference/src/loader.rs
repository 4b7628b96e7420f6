//! Loading and checking models off the policy's path. A [`Loader`] thread opens each requested
//! file in ONNX Runtime and checks it (graph names and shapes, metadata, the kind the process
//! serves, the frame schema version, the policy period, a dry run with finite outputs); the
//! inference loop only ever receives a model that passed, and swaps it in at a step boundary.
//! Replaced models are handed back to the thread to be dropped there, so the loop never waits
//! for ONNX Runtime to free a session either.

use onnx_policy::{OrtPolicy, RuntimeError};
use shared::SCHEMA_VERSION;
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
    /// Its policy period is not the one the process runs at.
    #[error("{path}: policy period {found} s, but this process steps every {expected} s")]
    WrongPeriod {
        /// The file.
        path: PathBuf,
        /// The running period (s).
        expected: f64,
        /// The model's (s).
        found: f64,
    },
}

/// What the process serves, that every model must match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Requirements {
    /// `frames::model_kind` of the commands the control mode expects.
    pub model_kind: u32,
    /// The period the loop steps at (s).
    pub policy_period_s: f64,
}

/// Opens and checks the model at `path` against `required`.
pub fn open_checked(
    path: &Path,
    library: Option<&Path>,
    required: &Requirements,
) -> Result<OrtPolicy, LoadError> {
    check(OrtPolicy::open(path, library)?, required)
}

/// Checks an opened model against `required`: kind, schema version, the rest of the policy
/// contract (units, ranges, the kind's outputs, timing), policy period, and a dry run with
/// finite outputs.
pub fn check(mut policy: OrtPolicy, required: &Requirements) -> Result<OrtPolicy, LoadError> {
    policy.check_compatible(required.model_kind, SCHEMA_VERSION)?;
    policy.check_contract()?;
    if let Some(e) = wrong_period(
        policy.path(),
        policy.metadata().policy_period_s,
        required.policy_period_s,
    ) {
        return Err(e);
    }
    policy.dry_run()?;
    Ok(policy)
}

/// The refusal of a model at `path` whose policy period `found` (s) is not the period
/// `expected` (s) the process steps at; `None` when they agree.
pub fn wrong_period(path: &Path, found: f64, expected: f64) -> Option<LoadError> {
    ((found - expected).abs() > 1e-9).then(|| LoadError::WrongPeriod {
        path: path.to_path_buf(),
        expected,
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
