//! The training data: episode files read into normalised sequences at the policy period.
//!
//! Input at each step: the slave's angle, angular velocity and reaction torque (9 values).
//! Target, `horizon_s` ahead: model 1 the slave's torque reference (3), model 2 the master's
//! angle, angular velocity and reaction torque (9). The first `drop_first_s` of each
//! demonstration (master/slave synchronisation) are dropped, as in the paper. With
//! `average_over_period` (the default) each sample is the mean over the policy period ending at
//! its tick, an anti-alias filter from 1 kHz to the policy rate. Min-max ranges
//! come from the config: Table II for model 1, Table III for model 2. An episode with a gap, a
//! different schema version, missing topics, losses or a cut-short file is refused.
//!
//! Correction episodes (assisted runs, `ControlMode::Assist`, recorded while an operator
//! corrected a policy through the master) are read the same way, from their first tick (an
//! assisted run has no synchronisation to drop), with each step weighted by whether its target
//! tick lies in a span the controller marked `OPERATOR_INTERVENED`: 1 there, 0 elsewhere, where
//! the master only showed the policy's own doing. The labels are the master's recorded state
//! as in a demonstration; the pull left at `control.assist.authority_floor` while the operator
//! corrects is not taken out of the reaction torque. An assisted run with no marked span is
//! refused: it teaches nothing.

use crate::policy::Signal;
use onnx_policy::InputMap;
use sha2::{Digest, Sha256};
use shared::config::{Config, JointRange};
use shared::frames::ControlState;
use shared::SCHEMA_VERSION;
use std::path::{Path, PathBuf};

/// Which policy a data set is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    /// Slave torque reference.
    TorqueReference = 1,
    /// Master angle, velocity and reaction torque.
    MasterCommand = 2,
}

impl ModelKind {
    /// The kind for its number, 1 or 2.
    pub fn from_number(n: u32) -> Option<Self> {
        match n {
            1 => Some(Self::TorqueReference),
            2 => Some(Self::MasterCommand),
            _ => None,
        }
    }

    /// Outputs per step.
    pub fn output_size(self) -> usize {
        match self {
            Self::TorqueReference => 3,
            Self::MasterCommand => 9,
        }
    }
}

/// Why a data set could not be built.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The directory could not be listed.
    #[error("cannot list episodes in {dir}: {source}")]
    Dir {
        /// The directory.
        dir: String,
        /// The reason.
        source: std::io::Error,
    },
    /// No episode files.
    #[error("no episode files (*.mcap) in {0}")]
    Empty(String),
    /// An episode file is unreadable.
    #[error(transparent)]
    Read(#[from] logger::reader::ReadError),
    /// An episode was cut short.
    #[error("episode {path} is cut short ({reason}): record it again")]
    Truncated {
        /// The file.
        path: String,
        /// Where reading stopped.
        reason: String,
    },
    /// A topic the data set needs is missing.
    #[error("episode {path} has no {topic} frames")]
    MissingTopic {
        /// The file.
        path: String,
        /// The topic.
        topic: String,
    },
    /// Frames of another schema version.
    #[error(
        "episode {path} has frames of schema version {found}, this build reads version {expected}"
    )]
    SchemaVersion {
        /// The file.
        path: String,
        /// Version in the file.
        found: u32,
        /// Version of this build.
        expected: u32,
    },
    /// A gap in the control states or in the device ticks they answer.
    #[error("episode {path} has a gap: {what}")]
    Gap {
        /// The file.
        path: String,
        /// Where.
        what: String,
    },
    /// Too short to give a single training sample.
    #[error("episode {path} is too short: {ticks} ticks, need more than {needed}")]
    TooShort {
        /// The file.
        path: String,
        /// Its control states.
        ticks: usize,
        /// What is needed.
        needed: usize,
    },
    /// The held-out episode is not in the directory.
    #[error("validation episode {0:?} is not among the episodes")]
    NoValidation(String),
    /// A LeRobot dataset that could not be read.
    #[error("LeRobot dataset: {0}")]
    LeRobot(Box<crate::lerobot::LeRobotError>),
    /// Settings that cannot work.
    #[error("{0}")]
    Settings(String),
    /// A correction episode that is not an assisted run.
    #[error(
        "correction episode {path} is not an assisted run (no control state in assist mode): \
         record corrections with `bilateral up --mode assist` or `bilateral assist`"
    )]
    NotAssisted {
        /// The file.
        path: String,
    },
    /// A correction episode without a marked correction span.
    #[error(
        "correction episode {path} has no marked correction span (no control state flagged \
         OPERATOR_INTERVENED in its {ticks} ticks): the operator never took over, so it \
         teaches nothing; leave it out"
    )]
    NoCorrections {
        /// The file.
        path: String,
        /// Its control states.
        ticks: usize,
    },
}

/// One demonstration at the policy period, normalised.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// Episode name.
    pub name: String,
    /// Inputs per step, 9 values.
    pub inputs: Vec<Vec<f32>>,
    /// Targets per step (`horizon_s` ahead).
    pub targets: Vec<Vec<f32>>,
    /// The target quantities now (not ahead): the hold-last-value baseline's prediction.
    pub current: Vec<Vec<f32>>,
    /// A correction episode's weight per step (1 where the operator corrected, 0 elsewhere);
    /// none for a demonstration (every step counts).
    pub weights: Option<Vec<f32>>,
}

impl Sequence {
    /// Steps that count in training: all of a demonstration's, the marked ones of a
    /// correction episode's.
    pub fn weighted_steps(&self) -> usize {
        self.weights.as_ref().map_or(self.targets.len(), |w| {
            w.iter().filter(|x| **x > 0.0).count()
        })
    }
}

/// Demonstrations split into training and validation.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Model kind.
    pub kind: ModelKind,
    /// Training demonstrations, then the correction episodes (with weights).
    pub train: Vec<Sequence>,
    /// The held-out demonstration.
    pub validation: Sequence,
    /// Input signals with their ranges.
    pub inputs: Vec<Signal>,
    /// Output signals with their ranges.
    pub outputs: Vec<Signal>,
    /// SHA-256 of the episode files (sorted by name), hex; with corrections, the SHA-256 of
    /// the demonstrations' hash and the corrections' hash.
    pub data_hash: String,
    /// SHA-256 of the correction episodes (as `data_hash` of theirs), if any.
    pub corrections_hash: Option<String>,
    /// Policy period (s).
    pub policy_period_s: f64,
    /// Horizon (s).
    pub horizon_s: f64,
}

fn signals(prefix: &str, quantity: &str, unit: &str, r: &JointRange) -> Vec<Signal> {
    (0..3)
        .map(|i| Signal {
            name: format!("{prefix}.{quantity}[{i}]"),
            unit: unit.into(),
            min: r.min[i],
            max: r.max[i],
        })
        .collect()
}

/// Angle, velocity and reaction torque of one arm: 9 signals.
fn arm_signals(
    arm: &str,
    angle: &JointRange,
    velocity: &JointRange,
    torque: &JointRange,
) -> Vec<Signal> {
    let mut s = signals(arm, "angle", "rad", angle);
    s.extend(signals(arm, "velocity", "rad/s", velocity));
    s.extend(signals(arm, "reaction_torque", "N.m", torque));
    s
}

/// The input and output signals of a model kind under `config`'s ranges; without
/// `training.force_inputs` (the position-only ablation) the inputs lack the reaction torques.
pub fn signals_for(kind: ModelKind, config: &Config) -> (Vec<Signal>, Vec<Signal>) {
    let (mut inputs, outputs) = all_signals_for(kind, config);
    if !config.training.force_inputs {
        inputs.retain(|s| !s.name.contains("reaction_torque"));
    }
    (inputs, outputs)
}

fn all_signals_for(kind: ModelKind, config: &Config) -> (Vec<Signal>, Vec<Signal>) {
    match kind {
        ModelKind::TorqueReference => {
            let r = &config.normalization.model1;
            let inputs = arm_signals(
                "slave",
                &r.angle_rad,
                &r.velocity_rad_s,
                &r.reaction_torque_nm,
            );
            (
                inputs,
                signals("slave", "torque_reference", "N.m", &r.torque_reference_nm),
            )
        }
        ModelKind::MasterCommand => {
            let r = &config.normalization.model2;
            let inputs = arm_signals(
                "slave",
                &r.angle_rad,
                &r.velocity_rad_s,
                &r.reaction_torque_nm,
            );
            let outputs = arm_signals(
                "master",
                &r.angle_rad,
                &r.velocity_rad_s,
                &r.reaction_torque_nm,
            );
            (inputs, outputs)
        }
    }
}

fn raw_target(kind: ModelKind, s: &ControlState) -> Vec<f64> {
    match kind {
        ModelKind::TorqueReference => s.slave.torque_reference.to_vec(),
        ModelKind::MasterCommand => {
            let m = &s.master;
            m.angle
                .iter()
                .chain(&m.velocity)
                .chain(&m.reaction_torque)
                .copied()
                .collect()
        }
    }
}

/// Normalises `raw` with `signals`.
pub fn normalise(raw: &[f64], signals: &[Signal]) -> Vec<f32> {
    raw.iter()
        .zip(signals)
        .map(|(x, s)| s.normalise(*x) as f32)
        .collect()
}

/// Checks an episode's control states and returns them.
pub fn checked_states(path: &Path) -> Result<Vec<ControlState>, DatasetError> {
    let label = path.display().to_string();
    let e = logger::reader::read_episode(path)?;
    if let Some(reason) = e.truncated {
        return Err(DatasetError::Truncated {
            path: label,
            reason,
        });
    }
    let topic = logger::channel::CONTROL_STATE.name;
    if e.control_states.is_empty() {
        return Err(DatasetError::MissingTopic {
            path: label,
            topic: topic.into(),
        });
    }
    if let Some(bad) = e
        .control_states
        .iter()
        .find(|s| s.header.schema_version != SCHEMA_VERSION)
    {
        return Err(DatasetError::SchemaVersion {
            path: label,
            found: bad.header.schema_version,
            expected: SCHEMA_VERSION,
        });
    }
    if let Some(version) = e.summary.as_ref().and_then(|s| s.get("schema_version")) {
        if version != &SCHEMA_VERSION.to_string() {
            return Err(DatasetError::SchemaVersion {
                path: label,
                found: version.parse().unwrap_or(0),
                expected: SCHEMA_VERSION,
            });
        }
    }
    for w in e.control_states.windows(2) {
        if w[1].header.seq != w[0].header.seq + 1 {
            return Err(DatasetError::Gap {
                path: label,
                what: format!(
                    "control state {} follows {}",
                    w[1].header.seq, w[0].header.seq
                ),
            });
        }
        if w[1].sample_seq != w[0].sample_seq + 1 {
            return Err(DatasetError::Gap {
                path: label,
                what: format!(
                    "device tick {} follows {} (control missed ticks)",
                    w[1].sample_seq, w[0].sample_seq
                ),
            });
        }
    }
    if let Some(lost) = e.lost_total() {
        if lost != "0" {
            return Err(DatasetError::Gap {
                path: label,
                what: format!("the logger lost {lost} frames"),
            });
        }
    }
    Ok(e.control_states)
}

/// Turns one episode's control states into a normalised sequence at the policy period.
pub fn sequence(
    name: &str,
    states: &[ControlState],
    kind: ModelKind,
    config: &Config,
    path: &Path,
) -> Result<Sequence, DatasetError> {
    let skip = (config.training.drop_first_s / config.control.period_s).round() as usize;
    sequence_from(name, states, kind, config, path, skip, false)
}

/// A correction episode's control states as a weighted sequence (see the module doc): from
/// its first tick, each step weighted 1 if its target tick is flagged `OPERATOR_INTERVENED`.
/// Refused if the episode is not an assisted run or has no marked span.
pub fn correction_sequence(
    name: &str,
    states: &[ControlState],
    config: &Config,
    path: &Path,
) -> Result<Sequence, DatasetError> {
    let label = path.display().to_string();
    if !states
        .iter()
        .any(|s| s.mode == shared::frames::ControlMode::Assist as u32)
    {
        return Err(DatasetError::NotAssisted { path: label });
    }
    if !states.iter().any(intervened) {
        return Err(DatasetError::NoCorrections {
            path: label,
            ticks: states.len(),
        });
    }
    let seq = sequence_from(
        name,
        states,
        ModelKind::MasterCommand,
        config,
        path,
        0,
        true,
    )?;
    if seq.weighted_steps() == 0 {
        // Marked ticks only where no step's target falls (before the first horizon).
        return Err(DatasetError::NoCorrections {
            path: label,
            ticks: states.len(),
        });
    }
    Ok(seq)
}

/// Whether the operator was correcting at this tick.
fn intervened(s: &ControlState) -> bool {
    s.flags & shared::frames::control_flags::OPERATOR_INTERVENED != 0
}

fn sequence_from(
    name: &str,
    states: &[ControlState],
    kind: ModelKind,
    config: &Config,
    path: &Path,
    skip: usize,
    weighted: bool,
) -> Result<Sequence, DatasetError> {
    let t = &config.training;
    let period = config.control.period_s;
    let step = (t.policy_period_s / period).round() as usize;
    let horizon = (t.horizon_s / period).round() as usize;
    if states.len() <= skip + horizon {
        return Err(DatasetError::TooShort {
            path: path.display().to_string(),
            ticks: states.len(),
            needed: skip + horizon,
        });
    }
    let (inputs_s, outputs_s) = signals_for(kind, config);
    let mut seq = Sequence {
        name: name.to_owned(),
        inputs: Vec::new(),
        targets: Vec::new(),
        current: Vec::new(),
        weights: weighted.then(Vec::new),
    };
    // A sample "at tick k" is the value at k, or the mean over the period ending at k.
    let span = if t.average_over_period {
        step.max(1)
    } else {
        1
    };
    let mean = |values: &dyn Fn(&ControlState) -> Vec<f64>, k: usize| -> Vec<f64> {
        let mut acc = values(&states[k + 1 - span]);
        for s in &states[k + 2 - span..=k] {
            for (a, v) in acc.iter_mut().zip(values(s)) {
                *a += v;
            }
        }
        acc.iter().map(|a| a / span as f64).collect()
    };
    let map = InputMap::new(&inputs_s).expect("the data set's own input names");
    let input = |s: &ControlState| {
        let mut v = vec![0.0; map.len()];
        map.read(s, &mut v);
        v
    };
    let target = |s: &ControlState| raw_target(kind, s);
    let mut k = skip.max(span - 1);
    while k + horizon < states.len() {
        seq.inputs.push(normalise(&mean(&input, k), &inputs_s));
        seq.targets
            .push(normalise(&mean(&target, k + horizon), &outputs_s));
        seq.current.push(normalise(&mean(&target, k), &outputs_s));
        if let Some(w) = seq.weights.as_mut() {
            w.push(if intervened(&states[k + horizon]) {
                1.0
            } else {
                0.0
            });
        }
        k += step;
    }
    Ok(seq)
}

/// The episode files in `dir`, sorted by name.
pub fn episode_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|source| DatasetError::Dir {
            dir: dir.display().to_string(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(DatasetError::Empty(dir.display().to_string()));
    }
    Ok(files)
}

/// The sequences of every episode file in `dir`, and the hash of the files.
fn episodes(
    dir: &Path,
    kind: ModelKind,
    config: &Config,
) -> Result<(Vec<Sequence>, String), DatasetError> {
    read_dir_with(dir, |name, states, path| {
        sequence(name, states, kind, config, path)
    })
}

/// The correction episodes in `dir` as weighted sequences, and the hash of the files.
fn corrections(dir: &Path, config: &Config) -> Result<(Vec<Sequence>, String), DatasetError> {
    read_dir_with(dir, |name, states, path| {
        correction_sequence(name, states, config, path)
    })
}

/// Every episode file in `dir` read and checked, turned into a sequence by `make`, and the hash
/// of the files (names and bytes, sorted by name).
fn read_dir_with(
    dir: &Path,
    mut make: impl FnMut(&str, &[ControlState], &Path) -> Result<Sequence, DatasetError>,
) -> Result<(Vec<Sequence>, String), DatasetError> {
    let files = episode_files(dir)?;
    let mut hash = Sha256::new();
    let mut sequences = Vec::new();
    for path in &files {
        let bytes = std::fs::read(path).map_err(|source| DatasetError::Dir {
            dir: path.display().to_string(),
            source,
        })?;
        hash.update(path.file_name().unwrap().to_string_lossy().as_bytes());
        hash.update(&bytes);
        let states = checked_states(path)?;
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        sequences.push(make(&name, &states, path)?);
    }
    Ok((
        sequences,
        hash.finalize().iter().map(|b| format!("{b:02x}")).collect(),
    ))
}

/// Loads every episode in `dir` for `kind`, or a LeRobot dataset `bilateral export lerobot`
/// wrote there (`crate::lerobot`).
pub fn load(dir: &Path, kind: ModelKind, config: &Config) -> Result<Dataset, DatasetError> {
    load_with_corrections(dir, None, kind, config)
}

/// [`load`], with the correction episodes in `corrections_dir` (assisted runs; model 2's
/// commands only) added to the training sequences, weighted by their marked spans (DAgger's
/// aggregation: the demonstrations and every correction so far).
pub fn load_with_corrections(
    dir: &Path,
    corrections_dir: Option<&Path>,
    kind: ModelKind,
    config: &Config,
) -> Result<Dataset, DatasetError> {
    config
        .validate()
        .map_err(|e| DatasetError::Settings(e.to_string()))?;
    let (mut sequences, data_hash) = if crate::lerobot::is_dataset(dir) {
        crate::lerobot::load(dir, kind, config).map_err(|e| DatasetError::LeRobot(Box::new(e)))?
    } else {
        episodes(dir, kind, config)?
    };
    if sequences.len() < 2 {
        return Err(DatasetError::Settings(format!(
            "need at least 2 episodes (one held out), found {}",
            sequences.len()
        )));
    }
    let wanted = &config.training.validation_episode;
    let index = if wanted.is_empty() {
        sequences.len() - 1
    } else {
        sequences
            .iter()
            .position(|s| &s.name == wanted)
            .ok_or_else(|| DatasetError::NoValidation(wanted.clone()))?
    };
    let validation = sequences.remove(index);
    let (inputs, outputs) = signals_for(kind, config);
    let (mut data_hash, mut corrections_hash) = (data_hash, None);
    if let Some(dir) = corrections_dir {
        if kind != ModelKind::MasterCommand {
            return Err(DatasetError::Settings(format!(
                "corrections train model 2 (the master's commands), not model {}",
                kind as u32
            )));
        }
        let (corrected, hash) = corrections(dir, config)?;
        sequences.extend(corrected);
        let mut h = Sha256::new();
        h.update(data_hash.as_bytes());
        h.update(hash.as_bytes());
        data_hash = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        corrections_hash = Some(hash);
    }
    Ok(Dataset {
        kind,
        train: sequences,
        validation,
        inputs,
        outputs,
        data_hash,
        corrections_hash,
        policy_period_s: config.training.policy_period_s,
        horizon_s: config.training.horizon_s,
    })
}
