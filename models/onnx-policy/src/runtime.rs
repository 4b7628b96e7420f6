//! Running exported policies through ONNX Runtime: finding its shared library, the one
//! environment per process, and [`OrtPolicy`], a loaded model that checks its file on opening
//! and steps with the LSTM state carried between calls.
//!
//! The library (`libonnxruntime.so.1.31.1` from PyPI's `onnxruntime==1.31.1` wheel) is loaded at
//! run time (ort's `load-dynamic`); `bash deploy/fetch-onnxruntime.sh` puts it in
//! `target/onnxruntime/`. ONNX Runtime allows one environment per process, even after the
//! first is dropped, so [`environment`] creates it once and every model shares it.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::environment::Environment;
use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};

use sha2::{Digest, Sha256};

use crate::metadata::{
    contract_problems, names, ContractProblem, InputMap, PolicyMetadata, UnknownInput,
};
use crate::onnx::{self, MetadataError, ReadError};

/// File name of the ONNX Runtime library this project pins.
pub const LIBRARY_FILE: &str = "libonnxruntime.so.1.31.1";
/// Environment variable naming the library's path.
pub const LIBRARY_ENV: &str = "BILATERAL_ONNXRUNTIME";
/// The command that fetches the library into `target/onnxruntime/`.
pub const FETCH_COMMAND: &str = "bash deploy/fetch-onnxruntime.sh";

/// What went wrong finding ONNX Runtime, loading a model or running it.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The library is in none of the places looked.
    #[error("ONNX Runtime library {LIBRARY_FILE} not found; looked at:\n{}\nfetch it with `{FETCH_COMMAND}` (from the repository root), or set {LIBRARY_ENV} to its path", list(looked))]
    LibraryNotFound {
        /// Every path looked at, in order.
        looked: Vec<PathBuf>,
    },
    /// The library exists but could not be loaded or the environment not created.
    #[error("loading ONNX Runtime from {}: {reason}", path.display())]
    Library {
        /// The library.
        path: PathBuf,
        /// The error and its causes.
        reason: String,
    },
    /// The model file does not exist.
    #[error("model file {} does not exist", .0.display())]
    FileNotFound(PathBuf),
    /// The model path is a directory.
    #[error("model path {} is a directory, not an ONNX file", .0.display())]
    IsDirectory(PathBuf),
    /// The model file could not be read.
    #[error("reading model file {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not an ONNX model.
    #[error("{}: {reason}", path.display())]
    NotOnnx {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: ReadError,
    },
    /// The file is an ONNX model cut short.
    #[error("{}: {reason} (an interrupted copy or write?)", path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Where it ends.
        reason: ReadError,
    },
    /// The model has no policy metadata.
    #[error("{}: {source}", path.display())]
    MissingMetadata {
        /// The file.
        path: PathBuf,
        /// Always [`MetadataError::Missing`].
        source: MetadataError,
    },
    /// The policy metadata is not valid.
    #[error("{}: {source}", path.display())]
    InvalidMetadata {
        /// The file.
        path: PathBuf,
        /// Why it did not parse.
        source: MetadataError,
    },
    /// An input's name names no field of a control state.
    #[error("{}: {source}", path.display())]
    UnknownInput {
        /// The file.
        path: PathBuf,
        /// The input.
        source: UnknownInput,
    },
    /// The metadata breaks the policy contract (docs/policies.md) in a way the graph's names
    /// and shapes do not show: a unit, a range, the outputs of its kind, its timing.
    #[error("{}: {source}", path.display())]
    Contract {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: ContractProblem,
    },
    /// ONNX Runtime refused the model.
    #[error("{}: ONNX Runtime could not create a session: {reason}", path.display())]
    Session {
        /// The file.
        path: PathBuf,
        /// The error and its causes.
        reason: String,
    },
    /// The graph's inputs are not `x`, `initial_h`, `initial_c`.
    #[error("{}: graph inputs are {found:?}, expected {expected:?}", path.display())]
    WrongInputNames {
        /// The file.
        path: PathBuf,
        /// Expected names.
        expected: Vec<String>,
        /// The graph's names.
        found: Vec<String>,
    },
    /// The graph's outputs are not `y`, `h_out`, `c_out`.
    #[error("{}: graph outputs are {found:?}, expected {expected:?}", path.display())]
    WrongOutputNames {
        /// The file.
        path: PathBuf,
        /// Expected names.
        expected: Vec<String>,
        /// The graph's names.
        found: Vec<String>,
    },
    /// An input's type or shape differs from what the metadata implies.
    #[error("{}: input '{name}' is {found}, the metadata implies {expected}", path.display())]
    WrongInputShape {
        /// The file.
        path: PathBuf,
        /// The input.
        name: String,
        /// Type and shape the metadata implies.
        expected: String,
        /// Type and shape in the graph.
        found: String,
    },
    /// An output's type or shape differs from what the metadata implies.
    #[error("{}: output '{name}' is {found}, the metadata implies {expected}", path.display())]
    WrongOutputShape {
        /// The file.
        path: PathBuf,
        /// The output.
        name: String,
        /// Type and shape the metadata implies.
        expected: String,
        /// Type and shape in the graph.
        found: String,
    },
    /// The model is of another kind than the caller runs.
    #[error("{}: model_kind is {found}, expected {expected}", path.display())]
    WrongKind {
        /// The file.
        path: PathBuf,
        /// Kind the caller runs.
        expected: u32,
        /// Kind in the metadata.
        found: u32,
    },
    /// The model was trained on another frame schema version.
    #[error("{}: trained on schema_version {found}, this runtime has {expected}", path.display())]
    WrongSchemaVersion {
        /// The file.
        path: PathBuf,
        /// The runtime's version.
        expected: u32,
        /// Version in the metadata.
        found: u32,
    },
    /// A step's input has the wrong length.
    #[error("{}: step input has {found} values, the model takes {expected}", path.display())]
    InputLength {
        /// The file.
        path: PathBuf,
        /// Inputs of the model.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// ONNX Runtime failed running a step.
    #[error("{}: running a step: {reason}", path.display())]
    Run {
        /// The file.
        path: PathBuf,
        /// The error and its causes.
        reason: String,
    },
    /// An output of the model is NaN or infinite.
    #[error("{}: output '{output}'[{index}] is {value} (not finite)", path.display())]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// Which output (`y`, `h_out`, `c_out`).
        output: &'static str,
        /// Index of the first non-finite value in it.
        index: usize,
        /// The value.
        value: f32,
    },
}

fn list(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| format!("  {}", p.display()))
        .collect::<Vec<_>>()
        .join("\n")
}

/// An error's message followed by its `source()` chain (ort puts the real cause there).
fn chain(e: &dyn StdError) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !s.contains(&text) {
            s.push_str(": ");
            s.push_str(&text);
        }
        cause = c.source();
    }
    s
}

/// The places the fetched copy may be: `<dir>/target/onnxruntime/LIBRARY_FILE` for every
/// ancestor of the running executable's directory, then of the current directory.
pub fn fetched_library_candidates() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(
            exe.parent()
                .into_iter()
                .flat_map(Path::ancestors)
                .map(Path::to_path_buf),
        );
    }
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_path_buf));
    }
    let mut out: Vec<PathBuf> = Vec::new();
    for r in roots {
        let p = r.join("target").join("onnxruntime").join(LIBRARY_FILE);
        if !out.contains(&p) {
            out.push(p);
        }
    }
    out
}

/// The ONNX Runtime library to load: `explicit` if given (from the configuration or command
/// line), else `$BILATERAL_ONNXRUNTIME` if set, else the first fetched copy found (see
/// [`fetched_library_candidates`]). An explicit path or the variable is used as given: if it
/// does not exist, that is an error, not a reason to look elsewhere.
pub fn find_library(explicit: Option<&Path>) -> Result<PathBuf, RuntimeError> {
    let env = std::env::var_os(LIBRARY_ENV)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from);
    let looked = match explicit.map(Path::to_path_buf).or(env) {
        Some(p) => vec![p],
        None => fetched_library_candidates(),
    };
    match looked.iter().find(|p| p.is_file()) {
        Some(p) => Ok(p.clone()),
        None => Err(RuntimeError::LibraryNotFound { looked }),
    }
}

struct Loaded {
    env: Environment,
    path: PathBuf,
}

static LOADED: OnceLock<Loaded> = OnceLock::new();
static LOADING: Mutex<()> = Mutex::new(());

/// The process's ONNX Runtime environment, created on first call from the library
/// [`find_library`]`(lib)` finds. Later calls return the same environment whatever `lib` is.
pub fn environment(lib: Option<&Path>) -> Result<&'static Environment, RuntimeError> {
    if let Some(l) = LOADED.get() {
        return Ok(&l.env);
    }
    let _guard = LOADING.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(l) = LOADED.get() {
        return Ok(&l.env);
    }
    let path = find_library(lib)?;
    let fail = |e: &dyn StdError| RuntimeError::Library {
        path: path.clone(),
        reason: chain(e),
    };
    let builder = ort::init_from(&path).map_err(|e| match &e {
        // ort's error keeps dlopen's message (e.g. "invalid ELF header") out of its chain.
        ort::LoadDynamicError::Dlopen { error, .. } => RuntimeError::Library {
            path: path.clone(),
            reason: chain(error),
        },
        _ => fail(&e),
    })?;
    let env = builder
        .with_name("bilateral")
        .build()
        .map_err(|e| fail(&e))?;
    tracing::info!(library = %path.display(), "ONNX Runtime environment created");
    Ok(&LOADED.get_or_init(|| Loaded { env, path }).env)
}

/// The library the process's environment was created from, once it exists.
pub fn library_path() -> Option<&'static Path> {
    LOADED.get().map(|l| l.path.as_path())
}

/// Shape text such as `float32 [1, 1, 9]`.
fn describe(ty: &ValueType) -> String {
    match ty {
        ValueType::Tensor { ty, shape, .. } => {
            let elem = if *ty == TensorElementType::Float32 {
                "float32".to_owned()
            } else {
                format!("{ty:?}")
            };
            format!("{elem} {:?}", &shape[..])
        }
        other => format!("{other:?}"),
    }
}

/// Errors unless `session`'s inputs and outputs have the names, element type and shapes
/// `m` implies (the first mismatch; [`graph_problems`] lists them all).
fn check_graph(session: &Session, m: &PolicyMetadata, path: &Path) -> Result<(), RuntimeError> {
    match graph_problems(session, m, path).into_iter().next() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Every way `session`'s inputs and outputs differ from the names, element type and shapes
/// `m` implies: the names of each side, then each named tensor's type and shape.
fn graph_problems(session: &Session, m: &PolicyMetadata, path: &Path) -> Vec<RuntimeError> {
    let state = [m.num_layers as i64, 1, m.hidden_size as i64];
    let (inputs, outputs) = match m.chunk {
        // Model 3: stateless, the window in and the chunk out.
        Some(c) => (
            vec![(
                names::X,
                vec![1, c.window_steps as i64, m.inputs.len() as i64],
            )],
            vec![(
                names::Y,
                vec![1, c.chunk_steps as i64, m.outputs.len() as i64],
            )],
        ),
        None => (
            vec![
                (names::X, vec![1, 1, m.inputs.len() as i64]),
                (names::H0, state.to_vec()),
                (names::C0, state.to_vec()),
            ],
            vec![
                (names::Y, vec![1, m.outputs.len() as i64]),
                (names::H1, state.to_vec()),
                (names::C1, state.to_vec()),
            ],
        ),
    };
    let sets = [
        (&inputs, session.inputs(), true),
        (&outputs, session.outputs(), false),
    ];
    let mut problems = Vec::new();
    for (expected, outlets, is_input) in sets {
        let mut want: Vec<String> = expected.iter().map(|(n, _)| n.to_string()).collect();
        let mut found: Vec<String> = outlets.iter().map(|o| o.name().to_owned()).collect();
        want.sort();
        found.sort();
        if want != found {
            let (path, expected) = (
                path.to_path_buf(),
                expected.iter().map(|(n, _)| n.to_string()).collect(),
            );
            let found = outlets.iter().map(|o| o.name().to_owned()).collect();
            problems.push(if is_input {
                RuntimeError::WrongInputNames {
                    path,
                    expected,
                    found,
                }
            } else {
                RuntimeError::WrongOutputNames {
                    path,
                    expected,
                    found,
                }
            });
        }
        for (name, shape) in expected.iter() {
            let Some(outlet) = outlets.iter().find(|o| o.name() == *name) else {
                continue; // reported with the names
            };
            let ok = matches!(outlet.dtype(), ValueType::Tensor { ty: TensorElementType::Float32, shape: s, .. } if s[..] == shape[..]);
            if !ok {
                let (path, name) = (path.to_path_buf(), name.to_string());
                let (expected, found) = (format!("float32 {shape:?}"), describe(outlet.dtype()));
                problems.push(if is_input {
                    RuntimeError::WrongInputShape {
                        path,
                        name,
                        expected,
                        found,
                    }
                } else {
                    RuntimeError::WrongOutputShape {
                        path,
                        name,
                        expected,
                        found,
                    }
                });
            }
        }
    }
    problems
}

/// A graph's inputs or outputs: each name with its element type and shape, in words.
pub type Outlets = Vec<(String, String)>;

/// What `bilateral model check` found in a file: its contract fields, as far as they could be
/// read, and every way it breaks the contract (empty: it conforms).
#[derive(Debug)]
pub struct FileCheck {
    /// The metadata record, if the file is ONNX and carries a readable one.
    pub metadata: Option<PolicyMetadata>,
    /// The graph's inputs and outputs with their element type and shape, if ONNX Runtime
    /// could open it.
    pub graph: Option<(Outlets, Outlets)>,
    /// SHA-256 of the file, hex, if it could be read.
    pub sha256: Option<String>,
    /// What is wrong, each with its fix ([`RuntimeError::fix`]).
    pub problems: Vec<RuntimeError>,
}

impl FileCheck {
    /// Whether the file conforms.
    pub fn passed(&self) -> bool {
        self.problems.is_empty()
    }
}

/// Checks the file at `path` against the whole policy contract, as the inference process's
/// loader does but reporting every problem rather than the first: the file, its ONNX, its
/// metadata (every input name, unit, range, the kind's outputs, timing, the frame schema
/// version `schema_version`), the graph's names and shapes, and a dry run with finite outputs.
/// Problems that stop the rest (not ONNX, no metadata, ONNX Runtime refusing the graph) end
/// it there. `Err` only when ONNX Runtime itself cannot be found or loaded.
pub fn check_file(
    path: &Path,
    lib: Option<&Path>,
    schema_version: u32,
) -> Result<FileCheck, RuntimeError> {
    let mut check = FileCheck {
        metadata: None,
        graph: None,
        sha256: None,
        problems: Vec::new(),
    };
    let (bytes, meta) = match read_checked(path) {
        Ok(v) => v,
        Err(e) => {
            check.problems.push(e);
            return Ok(check);
        }
    };
    check.sha256 = Some(
        Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect(),
    );
    for s in &meta.inputs {
        if let Err(source) = InputMap::new(std::slice::from_ref(s)) {
            check.problems.push(RuntimeError::UnknownInput {
                path: path.to_path_buf(),
                source,
            });
        }
    }
    check
        .problems
        .extend(
            contract_problems(&meta)
                .into_iter()
                .map(|source| RuntimeError::Contract {
                    path: path.to_path_buf(),
                    source,
                }),
        );
    if meta.schema_version != schema_version {
        check.problems.push(RuntimeError::WrongSchemaVersion {
            path: path.to_path_buf(),
            expected: schema_version,
            found: meta.schema_version,
        });
    }
    check.metadata = Some(meta.clone());
    let session = match session_for(&bytes, path, lib) {
        Ok(s) => s,
        Err(e @ (RuntimeError::LibraryNotFound { .. } | RuntimeError::Library { .. })) => {
            return Err(e)
        }
        Err(e) => {
            check.problems.push(e);
            return Ok(check);
        }
    };
    let outlets = |o: &[ort::value::Outlet]| -> Outlets {
        o.iter()
            .map(|o| (o.name().to_owned(), describe(o.dtype())))
            .collect()
    };
    check.graph = Some((outlets(session.inputs()), outlets(session.outputs())));
    let graph = graph_problems(&session, &meta, path);
    let graph_ok = graph.is_empty();
    check.problems.extend(graph);
    if graph_ok && meta.num_layers > 0 && meta.hidden_size > 0 {
        if let Ok(inputs) = InputMap::new(&meta.inputs) {
            let mut policy = OrtPolicy::assemble(session, meta, inputs, path, &bytes);
            if let Err(e) = policy.dry_run() {
                check.problems.push(e);
            }
        }
    }
    Ok(check)
}

/// The file's bytes and metadata: it exists, is a file, is ONNX and complete, and carries a
/// readable metadata record.
fn read_checked(path: &Path) -> Result<(Vec<u8>, PolicyMetadata), RuntimeError> {
    let path = path.to_path_buf();
    match std::fs::metadata(&path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(RuntimeError::FileNotFound(path))
        }
        Err(source) => return Err(RuntimeError::Read { path, source }),
        Ok(m) if m.is_dir() => return Err(RuntimeError::IsDirectory(path)),
        Ok(_) => {}
    }
    let bytes = std::fs::read(&path).map_err(|source| RuntimeError::Read {
        path: path.clone(),
        source,
    })?;
    let model = onnx::read_model(&bytes).map_err(|reason| match reason {
        ReadError::Truncated(_) => RuntimeError::Truncated {
            path: path.clone(),
            reason,
        },
        ReadError::NotOnnx(_) => RuntimeError::NotOnnx {
            path: path.clone(),
            reason,
        },
    })?;
    let meta = onnx::policy_metadata(&model).map_err(|source| match source {
        MetadataError::Missing => RuntimeError::MissingMetadata {
            path: path.clone(),
            source,
        },
        MetadataError::Invalid(_) => RuntimeError::InvalidMetadata {
            path: path.clone(),
            source,
        },
    })?;
    Ok((bytes, meta))
}

/// An ONNX Runtime session of `bytes` (one intra-op thread).
fn session_for(bytes: &[u8], path: &Path, lib: Option<&Path>) -> Result<Session, RuntimeError> {
    let env = environment(lib)?;
    let session_err = |e: &dyn StdError| RuntimeError::Session {
        path: path.to_path_buf(),
        reason: chain(e),
    };
    Session::builder(env)
        .map_err(|e| session_err(&e))?
        .with_intra_threads(1)
        .map_err(|e| session_err(&e))?
        .commit_from_memory(bytes)
        .map_err(|e| session_err(&e))
}

impl RuntimeError {
    /// What to do about it, for `bilateral model check` and the docs (docs/policies.md).
    pub fn fix(&self) -> String {
        match self {
            Self::LibraryNotFound { .. } | Self::Library { .. } => {
                format!("fetch ONNX Runtime with `{FETCH_COMMAND}`, or set {LIBRARY_ENV}")
            }
            Self::FileNotFound(_) | Self::IsDirectory(_) | Self::Read { .. } => {
                "give the path of an ONNX file".into()
            }
            Self::NotOnnx { .. } => "export the policy to ONNX (python/bilateral_policy converts torch.onnx.export's file)".into(),
            Self::Truncated { .. } => "copy or write the file again, whole".into(),
            Self::MissingMetadata { .. } | Self::InvalidMetadata { .. } => format!(
                "add metadata_props '{}' with the JSON record of models/onnx-policy/schema/bilateral.policy.v1.json (bilateral_policy.conform writes it)",
                crate::metadata::METADATA_KEY
            ),
            Self::UnknownInput { .. } => "name each input after the control-state field it is: ARM.QUANTITY[J], e.g. slave.angle[0]".into(),
            Self::Contract { source, .. } => source.fix(),
            Self::Session { .. } => "make a graph ONNX Runtime 1.31 runs (opset 17 or lower is known to work)".into(),
            Self::WrongInputNames { .. } => format!(
                "name the graph's inputs {}, {} and {} (bilateral_policy.conform renames them); model 3's only input is {}",
                names::X, names::H0, names::C0, names::X
            ),
            Self::WrongOutputNames { .. } => format!(
                "name the graph's outputs {}, {} and {} (bilateral_policy.conform renames them); model 3's only output is {}",
                names::Y, names::H1, names::C1, names::Y
            ),
            Self::WrongInputShape { .. } | Self::WrongOutputShape { .. } => "give x [1, 1, inputs], y [1, outputs] and the states [num_layers, 1, hidden_size] (model 3: x [1, window_steps, inputs] and y [1, chunk_steps, outputs]), float32, static, as the metadata lists them".into(),
            Self::WrongKind { .. } => "load a model of the kind the running mode serves (model 1 for --mode autonomous-torque, 2 for --mode autonomous)".into(),
            Self::WrongSchemaVersion { expected, .. } => format!("train it on episodes of frame schema {expected}, and write that schema_version"),
            Self::InputLength { .. } | Self::Run { .. } => "check the graph computes on the shapes it declares".into(),
            Self::NonFinite { .. } => "the network gives NaN or infinity from a zero state on a zero input: check its weights".into(),
        }
    }
}

/// A policy loaded into ONNX Runtime, with its carried LSTM state.
pub struct OrtPolicy {
    session: Session,
    meta: PolicyMetadata,
    inputs: InputMap,
    path: PathBuf,
    sha256: [u8; 32],
    h: Vec<f32>,
    c: Vec<f32>,
    y: Vec<f32>,
}

impl std::fmt::Debug for OrtPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtPolicy")
            .field("path", &self.path)
            .field("meta", &self.meta)
            .finish_non_exhaustive()
    }
}

impl OrtPolicy {
    /// Opens the ONNX file at `path` (ONNX Runtime from [`environment`]`(lib)`, one intra-op
    /// thread) and checks it: it exists and is a file, is ONNX and complete, carries valid
    /// policy metadata whose inputs name fields of a control state, and its inputs and outputs have the names and shapes the metadata implies.
    pub fn open(path: impl AsRef<Path>, lib: Option<&Path>) -> Result<Self, RuntimeError> {
        let path = path.as_ref();
        let (bytes, meta) = read_checked(path)?;
        let inputs = InputMap::new(&meta.inputs).map_err(|source| RuntimeError::UnknownInput {
            path: path.to_path_buf(),
            source,
        })?;
        let session = session_for(&bytes, path, lib)?;
        check_graph(&session, &meta, path)?;
        Ok(Self::assemble(session, meta, inputs, path, &bytes))
    }

    fn assemble(
        session: Session,
        meta: PolicyMetadata,
        inputs: InputMap,
        path: &Path,
        bytes: &[u8],
    ) -> Self {
        let sha256 = Sha256::digest(bytes).into();
        // Model 3 carries no state; its output is a whole chunk.
        let (state_len, y_len) = match meta.chunk {
            Some(c) => (0, c.chunk_steps * meta.outputs.len()),
            None => (meta.num_layers * meta.hidden_size, meta.outputs.len()),
        };
        Self {
            session,
            h: vec![0.0; state_len],
            c: vec![0.0; state_len],
            y: vec![0.0; y_len],
            inputs,
            meta,
            path: path.to_path_buf(),
            sha256,
        }
    }

    /// Errors with the first way the metadata breaks the policy contract beyond what
    /// [`OrtPolicy::open`] checks: units, ranges, the kind's outputs in order, timing
    /// ([`contract_problems`]). The inference process refuses such a model.
    pub fn check_contract(&self) -> Result<(), RuntimeError> {
        match contract_problems(&self.meta).into_iter().next() {
            Some(source) => Err(RuntimeError::Contract {
                path: self.path.clone(),
                source,
            }),
            None => Ok(()),
        }
    }

    /// SHA-256 of the model file.
    pub fn sha256(&self) -> &[u8; 32] {
        &self.sha256
    }

    /// The model's identity in policy commands: the first 8 bytes of its file's SHA-256, as a
    /// little-endian integer (`PolicyCommand::model_hash`).
    pub fn identity(&self) -> u64 {
        let mut first = [0u8; 8];
        first.copy_from_slice(&self.sha256[..8]);
        u64::from_le_bytes(first)
    }
    /// The metadata stored in the file.
    pub fn metadata(&self) -> &PolicyMetadata {
        &self.meta
    }

    /// How its inputs are read out of a control state.
    pub fn input_map(&self) -> &InputMap {
        &self.inputs
    }

    /// The file the model was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Errors unless the model is of `model_kind` and was trained on `schema_version`.
    pub fn check_compatible(
        &self,
        model_kind: u32,
        schema_version: u32,
    ) -> Result<(), RuntimeError> {
        let path = self.path.clone();
        if self.meta.model_kind != model_kind {
            return Err(RuntimeError::WrongKind {
                path,
                expected: model_kind,
                found: self.meta.model_kind,
            });
        }
        if self.meta.schema_version != schema_version {
            return Err(RuntimeError::WrongSchemaVersion {
                path,
                expected: schema_version,
                found: self.meta.schema_version,
            });
        }
        Ok(())
    }

    /// Sets the LSTM state to zero (the start of an episode).
    pub fn reset(&mut self) {
        self.h.fill(0.0);
        self.c.fill(0.0);
    }

    /// The carried state, h then c, each [layers * hidden] (layer-major).
    pub fn state(&self) -> (&[f32], &[f32]) {
        (&self.h, &self.c)
    }

    /// Values of one step's input: the inputs, or for model 3 the window of them (oldest step
    /// first, step-major).
    pub fn input_len(&self) -> usize {
        self.meta.inputs.len() * self.meta.chunk.map_or(1, |c| c.window_steps)
    }

    /// One step on normalised input `x` (length [`OrtPolicy::input_len`]): returns the
    /// normalised output and carries the LSTM state to the next call. Model 3 takes its window
    /// and returns its chunk ([`crate::metadata::ChunkShape`]; step-major), carrying nothing.
    pub fn step(&mut self, x: &[f32]) -> Result<&[f32], RuntimeError> {
        let n_in = self.input_len();
        if x.len() != n_in {
            return Err(RuntimeError::InputLength {
                path: self.path.clone(),
                expected: n_in,
                found: x.len(),
            });
        }
        let path = &self.path;
        let run_err = |e: &dyn StdError| RuntimeError::Run {
            path: path.clone(),
            reason: chain(e),
        };
        if let Some(c) = self.meta.chunk {
            let shape = [1usize, c.window_steps, self.meta.inputs.len()];
            let inputs = ort::inputs![
                names::X => TensorRef::from_array_view((shape, x)).map_err(|e| run_err(&e))?,
            ];
            let outputs = self.session.run(inputs).map_err(|e| run_err(&e))?;
            let value = outputs.get(names::Y).ok_or_else(|| RuntimeError::Run {
                path: path.clone(),
                reason: format!("no output '{}'", names::Y),
            })?;
            let (_, data) = value.try_extract_tensor::<f32>().map_err(|e| run_err(&e))?;
            if data.len() != self.y.len() {
                return Err(RuntimeError::Run {
                    path: path.clone(),
                    reason: format!(
                        "output '{}' has {} values, expected {}",
                        names::Y,
                        data.len(),
                        self.y.len()
                    ),
                });
            }
            self.y.copy_from_slice(data);
            return Ok(&self.y);
        }
        let n_in = self.meta.inputs.len();
        let state = [self.meta.num_layers, 1, self.meta.hidden_size];
        let inputs = ort::inputs![
            names::X => TensorRef::from_array_view(([1usize, 1, n_in], x)).map_err(|e| run_err(&e))?,
            names::H0 => TensorRef::from_array_view((state, &self.h[..])).map_err(|e| run_err(&e))?,
            names::C0 => TensorRef::from_array_view((state, &self.c[..])).map_err(|e| run_err(&e))?,
        ];
        let outputs = self.session.run(inputs).map_err(|e| run_err(&e))?;
        let fetch = |name: &str, dst: &mut Vec<f32>| -> Result<(), RuntimeError> {
            let value = outputs.get(name).ok_or_else(|| RuntimeError::Run {
                path: path.clone(),
                reason: format!("no output '{name}'"),
            })?;
            let (_, data) = value.try_extract_tensor::<f32>().map_err(|e| run_err(&e))?;
            if data.len() != dst.len() {
                let reason = format!(
                    "output '{name}' has {} values, expected {}",
                    data.len(),
                    dst.len()
                );
                return Err(RuntimeError::Run {
                    path: path.clone(),
                    reason,
                });
            }
            dst.copy_from_slice(data);
            Ok(())
        };
        fetch(names::Y, &mut self.y)?;
        fetch(names::H1, &mut self.h)?;
        fetch(names::C1, &mut self.c)?;
        Ok(&self.y)
    }

    /// Steps zeros once from a zero state and errors if any output or state value is NaN or
    /// infinite; the state is zero again afterwards.
    pub fn dry_run(&mut self) -> Result<(), RuntimeError> {
        self.reset();
        let zeros = vec![0.0f32; self.input_len()];
        let result = self.step(&zeros).map(|_| ());
        let bad = [
            (names::Y, &self.y),
            (names::H1, &self.h),
            (names::C1, &self.c),
        ]
        .into_iter()
        .find_map(|(output, v)| {
            v.iter()
                .position(|x| !x.is_finite())
                .map(|index| (output, index, v[index]))
        });
        self.reset();
        result?;
        match bad {
            Some((output, index, value)) => Err(RuntimeError::NonFinite {
                path: self.path.clone(),
                output,
                index,
                value,
            }),
            None => Ok(()),
        }
    }
}
