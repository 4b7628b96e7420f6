//! Demonstrations as a LeRobot dataset (format v3.0), and back: [`export`] writes the episodes of
//! a directory as the Parquet data and metadata files LeRobot's `LeRobotDataset` loads, at a
//! chosen frame rate, each frame the mean of the 1 kHz control states over its period (the
//! trainer's own anti-alias mean, on the trainer's grid) with the true time of the state it
//! ends at; [`load`] reads a dataset this exporter wrote (or one edited in Python that keeps
//! its layout) into the trainer's sequences, so `bilateral train --data DATASET` trains on it.
//!
//! Features, all float32 in SI units, named by control-state field (docs/lerobot.md):
//! `observation.state` (the slave's angle, velocity and reaction torque: model 2's and model
//! 1's input), `action` (the master's angle, velocity and reaction torque: model 2's target),
//! `observation.slave_torque_reference` (model 1's target), `episode_tick` (the index in the
//! episode's control-state record of the state the frame ends at), and LeRobot's own
//! `timestamp`, `frame_index`, `episode_index`, `index`, `task_index`.

use crate::dataset::{self, DatasetError, ModelKind, Sequence};
use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{
    Array, ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray,
    RecordBatch, StringArray,
};
use arrow_schema::{ArrowError, DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::errors::ParquetError;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use shared::frames::ControlState;
use shared::Config;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The LeRobot dataset format this module writes and reads.
pub const CODEBASE_VERSION: &str = "v3.0";
/// The one data file and episodes file (everything fits one file at these sizes).
const DATA_FILE: &str = "data/chunk-000/file-000.parquet";
const EPISODES_FILE: &str = "meta/episodes/chunk-000/file-000.parquet";
const TASKS_FILE: &str = "meta/tasks.parquet";
const INFO_FILE: &str = "meta/info.json";
const STATS_FILE: &str = "meta/stats.json";
/// LeRobot's quantiles in its stats.
const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// The vector features: key, the control-state fields (names) in order.
fn vector_features() -> [(&'static str, Vec<String>); 3] {
    let arm = |arm: &str| -> Vec<String> {
        ["angle", "velocity", "reaction_torque"]
            .iter()
            .flat_map(|q| (0..3).map(move |j| format!("{arm}.{q}[{j}]")))
            .collect()
    };
    [
        ("observation.state", arm("slave")),
        ("action", arm("master")),
        (
            "observation.slave_torque_reference",
            (0..3)
                .map(|j| format!("slave.torque_reference[{j}]"))
                .collect(),
        ),
    ]
}

/// What the export is asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSettings {
    /// Frames per second; 1/fps must be a whole number of control periods.
    pub fps: u32,
    /// The task every episode performs (LeRobot's `task`).
    pub task: String,
    /// LeRobot's `robot_type`.
    pub robot_type: String,
}

impl Default for ExportSettings {
    fn default() -> Self {
        Self {
            fps: 50,
            task: "draw a line along the ruler".into(),
            robot_type: "bilateral_touch_pair".into(),
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportReport {
    /// The dataset's directory.
    pub out: PathBuf,
    /// Episodes.
    pub episodes: usize,
    /// Frames over all episodes.
    pub frames: usize,
    /// Frames per second.
    pub fps: u32,
    /// Bytes of the dataset's files.
    pub bytes: u64,
    /// Bytes of the episode files it came from.
    pub source_bytes: u64,
    /// The largest distance of a frame's true timestamp from its nominal one (frame index / fps
    /// after the first frame), in s.
    pub worst_timestamp_offset_s: f64,
}

/// Why a dataset could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum LeRobotError {
    /// An episode could not be read as the trainer reads it.
    #[error(transparent)]
    Episodes(#[from] DatasetError),
    /// The frame rate does not divide the control rate.
    #[error("{fps} frames per second is not a whole number of {period_ms} ms control periods: choose a divisor of {rate} (50, 100, 250, ...)")]
    Fps {
        /// Asked for.
        fps: u32,
        /// The control period (ms).
        period_ms: f64,
        /// The control rate (Hz).
        rate: f64,
    },
    /// The output exists.
    #[error("{0} exists: give a new directory for the dataset")]
    Exists(PathBuf),
    /// Reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// Parquet.
    #[error("{path}: {source}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: ParquetError,
    },
    /// Arrow.
    #[error("{path}: {source}")]
    Arrow {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: ArrowError,
    },
    /// A file is not what this layout needs (a dataset from elsewhere, or edited out of shape).
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The dataset does not fit the training settings.
    #[error("{0}")]
    Settings(String),
}

/// One frame: the means over its period, and when it ends.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Index of the control state it ends at, in the episode's record.
    pub tick: usize,
    /// That state's stamp (ns).
    pub stamp_ns: u64,
    /// The means of each vector feature's fields, in [`vector_features`] order.
    pub values: [Vec<f64>; 3],
}

/// Control periods per frame at `fps`, or why none.
pub fn ticks_per_frame(fps: u32, control_period_s: f64) -> Result<usize, LeRobotError> {
    let step = 1.0 / (f64::from(fps.max(1)) * control_period_s);
    let whole = step.round();
    if fps == 0 || whole < 1.0 || (step - whole).abs() > 1e-6 {
        return Err(LeRobotError::Fps {
            fps,
            period_ms: control_period_s * 1e3,
            rate: 1.0 / control_period_s,
        });
    }
    Ok(whole as usize)
}

/// The first frame's tick: the trainer's grid (its samples at `skip` plus whole steps, each the
/// mean over the `step` states ending there), from the first full period.
fn first_tick(step: usize, skip: usize) -> usize {
    let class = skip.max(step - 1) % step;
    let mut k = class;
    while k < step - 1 {
        k += step;
    }
    k
}

/// The frames of one episode's control states, `step` ticks each, on the grid of a trainer
/// that drops `skip` ticks.
pub fn frames(states: &[ControlState], step: usize, skip: usize) -> Vec<Frame> {
    let features = vector_features();
    let maps: Vec<onnx_policy::InputMap> = features
        .iter()
        .map(|(_, names)| {
            let signals: Vec<_> = names
                .iter()
                .map(|n| crate::policy::Signal {
                    name: n.clone(),
                    unit: String::new(),
                    min: 0.0,
                    max: 1.0,
                })
                .collect();
            onnx_policy::InputMap::new(&signals).expect("the features name control-state fields")
        })
        .collect();
    let mut out = Vec::new();
    let mut k = first_tick(step, skip);
    let mut scratch = [0.0; 9];
    while k < states.len() {
        let mut values: [Vec<f64>; 3] = Default::default();
        for (v, map) in values.iter_mut().zip(&maps) {
            *v = vec![0.0; map.len()];
            for s in &states[k + 1 - step..=k] {
                map.read(s, &mut scratch);
                for (a, x) in v.iter_mut().zip(&scratch) {
                    *a += x;
                }
            }
            for a in v.iter_mut() {
                *a /= step as f64;
            }
        }
        out.push(Frame {
            tick: k,
            stamp_ns: states[k].header.stamp_ns,
            values,
        });
        k += step;
    }
    out
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LeRobotError + '_ {
    move |source| LeRobotError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn arrow(path: &Path) -> impl FnOnce(ArrowError) -> LeRobotError + '_ {
    move |source| LeRobotError::Arrow {
        path: path.to_path_buf(),
        source,
    }
}

fn pq(path: &Path) -> impl FnOnce(ParquetError) -> LeRobotError + '_ {
    move |source| LeRobotError::Parquet {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes the episodes in `data` as a LeRobot dataset in `out` (a new directory), each episode
/// checked as the trainer checks it.
pub fn export(
    data: &Path,
    out: &Path,
    settings: &ExportSettings,
    config: &Config,
) -> Result<ExportReport, LeRobotError> {
    if out.exists() {
        return Err(LeRobotError::Exists(out.to_path_buf()));
    }
    let period = config.control.period_s;
    let step = ticks_per_frame(settings.fps, period)?;
    let skip = (config.training.drop_first_s / period).round() as usize;
    let files = dataset::episode_files(data)?;
    let mut episodes = Vec::new();
    let mut source_bytes = 0;
    for path in &files {
        source_bytes += std::fs::metadata(path).map_err(io(path))?.len();
        let states = dataset::checked_states(path)?;
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let f = frames(&states, step, skip);
        if f.is_empty() {
            return Err(LeRobotError::Settings(format!(
                "{}: {} control states, fewer than one frame of {step}",
                path.display(),
                states.len()
            )));
        }
        episodes.push((name, states[0].header.stamp_ns, f));
    }
    // Write into a temporary sibling and rename, so that a failed export leaves nothing.
    let partial = out.with_extension("partial");
    let _ = std::fs::remove_dir_all(&partial);
    let written = write_dataset(&partial, &episodes, settings, step, period);
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&partial);
        return Err(e);
    }
    std::fs::rename(&partial, out).map_err(io(out))?;
    let mut bytes = 0;
    for rel in [DATA_FILE, EPISODES_FILE, TASKS_FILE, INFO_FILE, STATS_FILE] {
        let p = out.join(rel);
        bytes += std::fs::metadata(&p).map_err(io(&p))?.len();
    }
    let frame_s = 1.0 / f64::from(settings.fps);
    let worst_timestamp_offset_s = episodes
        .iter()
        .flat_map(|(_, origin, f)| {
            let first = f[0].stamp_ns;
            let origin = *origin;
            f.iter().enumerate().map(move |(i, fr)| {
                let truth = (fr.stamp_ns - origin) as f64 / 1e9;
                let nominal = (first - origin) as f64 / 1e9 + i as f64 * frame_s;
                (truth - nominal).abs()
            })
        })
        .fold(0.0, f64::max);
    Ok(ExportReport {
        out: out.to_path_buf(),
        episodes: episodes.len(),
        frames: episodes.iter().map(|(_, _, f)| f.len()).sum(),
        fps: settings.fps,
        bytes,
        source_bytes,
        worst_timestamp_offset_s,
    })
}

/// One frame's row: its episode, its index in the episode and in the dataset, the frame, and
/// its true timestamp (s).
#[derive(Debug, Clone, Copy)]
struct Row<'a>(usize, usize, usize, &'a Frame, f64);

/// Each statistic's values, one per dimension.
type Stats = BTreeMap<&'static str, Vec<f64>>;

/// A data file's row as read back: frame index, episode tick, each vector feature's values.
type DataRow = (i64, i64, BTreeMap<String, Vec<f64>>);

/// Population statistics of `columns` (each a dimension's values) in LeRobot's layout.
fn stats(columns: &[Vec<f64>]) -> Stats {
    let mut out: Stats = BTreeMap::new();
    for col in columns {
        let n = col.len() as f64;
        let mean = col.iter().sum::<f64>() / n;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let mut sorted = col.clone();
        sorted.sort_by(f64::total_cmp);
        out.entry("min").or_default().push(sorted[0]);
        out.entry("max").or_default().push(sorted[sorted.len() - 1]);
        out.entry("mean").or_default().push(mean);
        out.entry("std").or_default().push(var.sqrt());
        for (name, q) in QUANTILES {
            // Linear interpolation between the closest ranks (numpy's default).
            let pos = q * (sorted.len() - 1) as f64;
            let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
            let v = sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64);
            out.entry(name).or_default().push(v);
        }
    }
    out
}

/// The stats of every feature (vector features per dimension, the scalar ones as one) over
/// `frames` of episodes numbered from `first_episode` and rows from `first_index`.
fn feature_stats(rows: &[Row<'_>]) -> Vec<(String, Stats, usize)> {
    let mut out = Vec::new();
    for (f, (key, names)) in vector_features().iter().enumerate() {
        let columns: Vec<Vec<f64>> = (0..names.len())
            .map(|d| {
                rows.iter()
                    .map(|r| f64::from(r.3.values[f][d] as f32))
                    .collect()
            })
            .collect();
        out.push((key.to_string(), stats(&columns), rows.len()));
    }
    let scalar = |key: &str, get: &dyn Fn(&Row<'_>) -> f64| {
        let column: Vec<f64> = rows.iter().map(get).collect();
        (key.to_string(), stats(&[column]), rows.len())
    };
    out.push(scalar("episode_tick", &|r| r.3.tick as f64));
    out.push(scalar("timestamp", &|r| f64::from(r.4 as f32)));
    out.push(scalar("frame_index", &|r| r.1 as f64));
    out.push(scalar("episode_index", &|r| r.0 as f64));
    out.push(scalar("index", &|r| r.2 as f64));
    out.push(scalar("task_index", &|_| 0.0));
    out
}

fn vector_field(key: &str, n: usize) -> Field {
    Field::new(
        key,
        DataType::FixedSizeList(
            Arc::new(Field::new("element", DataType::Float32, true)),
            n as i32,
        ),
        true,
    )
}

fn props(metadata: Option<Vec<KeyValue>>) -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).expect("level 3")))
        .set_key_value_metadata(metadata)
        .build()
}

fn write_parquet(
    path: &Path,
    batch: &RecordBatch,
    props: WriterProperties,
) -> Result<(), LeRobotError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let file = std::fs::File::create(path).map_err(io(path))?;
    let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(pq(path))?;
    w.write(batch).map_err(pq(path))?;
    w.close().map_err(pq(path))?;
    Ok(())
}

fn write_json(path: &Path, value: &Value) -> Result<(), LeRobotError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let text = serde_json::to_string_pretty(value).expect("JSON serialises");
    std::fs::write(path, text + "\n").map_err(io(path))
}

type Episode = (String, u64, Vec<Frame>);

fn write_dataset(
    out: &Path,
    episodes: &[Episode],
    settings: &ExportSettings,
    step: usize,
    period: f64,
) -> Result<(), LeRobotError> {
    // One row per frame: (episode, frame index, global index, frame, true timestamp in s).
    let mut rows = Vec::new();
    for (e, (_, origin, frames)) in episodes.iter().enumerate() {
        for (i, f) in frames.iter().enumerate() {
            let index = rows.len();
            rows.push(Row(e, i, index, f, (f.stamp_ns - origin) as f64 / 1e9));
        }
    }
    let features = vector_features();

    // data/chunk-000/file-000.parquet
    let path = out.join(DATA_FILE);
    let mut fields = Vec::new();
    let mut columns: Vec<ArrayRef> = Vec::new();
    for (f, (key, names)) in features.iter().enumerate() {
        let values: Vec<f32> = rows
            .iter()
            .flat_map(|r| r.3.values[f].iter().map(|v| *v as f32))
            .collect();
        let field = vector_field(key, names.len());
        let DataType::FixedSizeList(child, n) = field.data_type().clone() else {
            unreachable!("a vector feature")
        };
        columns.push(Arc::new(
            FixedSizeListArray::try_new(child, n, Arc::new(Float32Array::from(values)), None)
                .map_err(arrow(&path))?,
        ));
        fields.push(field);
    }
    let ints = |get: &dyn Fn(&Row<'_>) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from(rows.iter().map(get).collect::<Vec<_>>()))
    };
    fields.push(Field::new("episode_tick", DataType::Int64, true));
    columns.push(ints(&|r| r.3.tick as i64));
    fields.push(Field::new("timestamp", DataType::Float32, true));
    columns.push(Arc::new(Float32Array::from(
        rows.iter().map(|r| r.4 as f32).collect::<Vec<_>>(),
    )));
    let defaults: [(&str, Vec<i64>); 4] = [
        ("frame_index", rows.iter().map(|r| r.1 as i64).collect()),
        ("episode_index", rows.iter().map(|r| r.0 as i64).collect()),
        ("index", rows.iter().map(|r| r.2 as i64).collect()),
        ("task_index", vec![0; rows.len()]),
    ];
    for (name, values) in defaults {
        fields.push(Field::new(name, DataType::Int64, true));
        columns.push(Arc::new(Int64Array::from(values)));
    }
    let batch =
        RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).map_err(arrow(&path))?;
    write_parquet(&path, &batch, props(None))?;

    // meta/episodes/chunk-000/file-000.parquet: one row per episode, with its stats.
    let path = out.join(EPISODES_FILE);
    let mut fields = vec![Field::new("episode_index", DataType::Int64, true)];
    let mut columns: Vec<ArrayRef> = vec![Arc::new(Int64Array::from(
        (0..episodes.len() as i64).collect::<Vec<_>>(),
    ))];
    let mut tasks = ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new(
        "element",
        DataType::Utf8,
        true,
    )));
    for _ in episodes {
        tasks.values().append_value(&settings.task);
        tasks.append(true);
    }
    fields.push(Field::new(
        "tasks",
        DataType::List(Arc::new(Field::new("element", DataType::Utf8, true))),
        true,
    ));
    columns.push(Arc::new(tasks.finish()));
    let mut from = 0i64;
    let (mut lengths, mut froms, mut tos) = (Vec::new(), Vec::new(), Vec::new());
    for (_, _, f) in episodes {
        lengths.push(f.len() as i64);
        froms.push(from);
        from += f.len() as i64;
        tos.push(from);
    }
    let zeros = vec![0i64; episodes.len()];
    for (name, v) in [
        ("length", &lengths),
        ("data/chunk_index", &zeros),
        ("data/file_index", &zeros),
        ("dataset_from_index", &froms),
        ("dataset_to_index", &tos),
    ] {
        fields.push(Field::new(name, DataType::Int64, true));
        columns.push(Arc::new(Int64Array::from(v.clone())));
    }
    fields.push(Field::new("source_episode", DataType::Utf8, true));
    columns.push(Arc::new(StringArray::from(
        episodes
            .iter()
            .map(|(n, _, _)| n.as_str())
            .collect::<Vec<_>>(),
    )));
    let per_episode: Vec<_> = (0..episodes.len())
        .map(|e| {
            let mine: Vec<_> = rows.iter().filter(|r| r.0 == e).cloned().collect();
            feature_stats(&mine)
        })
        .collect();
    for (i, (key, s, _)) in per_episode[0].iter().enumerate() {
        for stat in s.keys() {
            let mut list = ListBuilder::new(arrow_array::builder::Float64Builder::new())
                .with_field(Arc::new(Field::new("element", DataType::Float64, true)));
            for ep in &per_episode {
                list.values().append_slice(&ep[i].1[stat]);
                list.append(true);
            }
            fields.push(Field::new(
                format!("stats/{key}/{stat}"),
                DataType::List(Arc::new(Field::new("element", DataType::Float64, true))),
                true,
            ));
            columns.push(Arc::new(list.finish()));
        }
        let mut count = ListBuilder::new(arrow_array::builder::Int64Builder::new())
            .with_field(Arc::new(Field::new("element", DataType::Int64, true)));
        for ep in &per_episode {
            count.values().append_value(ep[i].2 as i64);
            count.append(true);
        }
        fields.push(Field::new(
            format!("stats/{key}/count"),
            DataType::List(Arc::new(Field::new("element", DataType::Int64, true))),
            true,
        ));
        columns.push(Arc::new(count.finish()));
    }
    for name in ["meta/episodes/chunk_index", "meta/episodes/file_index"] {
        fields.push(Field::new(name, DataType::Int64, true));
        columns.push(Arc::new(Int64Array::from(zeros.clone())));
    }
    let batch =
        RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).map_err(arrow(&path))?;
    write_parquet(&path, &batch, props(None))?;

    // meta/tasks.parquet: pandas' layout, the task strings as the unnamed index.
    let path = out.join(TASKS_FILE);
    let pandas = json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "pandas_version": "2.2.3"
    })
    .to_string();
    let schema = Schema::new(vec![
        Field::new("task_index", DataType::Int64, true),
        Field::new("__index_level_0__", DataType::Utf8, true),
    ])
    .with_metadata([("pandas".to_string(), pandas.clone())].into());
    let batch = RecordBatch::try_new(
        Arc::new(schema),
        vec![
            Arc::new(Int64Array::from(vec![0i64])),
            Arc::new(StringArray::from(vec![settings.task.as_str()])),
        ],
    )
    .map_err(arrow(&path))?;
    write_parquet(
        &path,
        &batch,
        props(Some(vec![KeyValue::new("pandas".into(), pandas)])),
    )?;

    // meta/stats.json: over the whole dataset.
    let all = feature_stats(&rows);
    let mut stats_json = serde_json::Map::new();
    for (key, s, n) in &all {
        let mut m: serde_json::Map<String, Value> =
            s.iter().map(|(k, v)| (k.to_string(), json!(v))).collect();
        m.insert("count".into(), json!([n]));
        stats_json.insert(key.clone(), Value::Object(m));
    }
    write_json(&out.join(STATS_FILE), &Value::Object(stats_json))?;

    // meta/info.json
    let mut feature_json = serde_json::Map::new();
    for (key, names) in &features {
        let units: Vec<&str> = names
            .iter()
            .map(|n| onnx_policy::metadata::unit_of(n).expect("a control-state field"))
            .collect();
        feature_json.insert(
            key.to_string(),
            json!({"dtype": "float32", "shape": [names.len()], "names": names, "units": units}),
        );
    }
    feature_json.insert(
        "episode_tick".into(),
        json!({"dtype": "int64", "shape": [1], "names": null}),
    );
    feature_json.insert(
        "timestamp".into(),
        json!({"dtype": "float32", "shape": [1], "names": null, "units": ["s"]}),
    );
    for name in ["frame_index", "episode_index", "index", "task_index"] {
        feature_json.insert(
            name.into(),
            json!({"dtype": "int64", "shape": [1], "names": null}),
        );
    }
    let frames = rows.len();
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": settings.robot_type,
        "total_episodes": episodes.len(),
        "total_frames": frames,
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": settings.fps,
        "splits": {"train": format!("0:{}", episodes.len())},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": null,
        "features": feature_json,
        "bilateral": {
            "exported_by": "bilateral export lerobot",
            "control_period_s": period,
            "ticks_per_frame": step,
            "frame": format!("each value is the mean of the {step} control states ending at episode_tick (the trainer's period mean)"),
            "timestamp": "true: the stamp of the control state at episode_tick, from the episode's first control state (s)",
            "schema_version": shared::SCHEMA_VERSION,
        },
    });
    write_json(&out.join(INFO_FILE), &info)
}

/// Whether `dir` holds a LeRobot dataset (its `meta/info.json`).
pub fn is_dataset(dir: &Path) -> bool {
    dir.join(INFO_FILE).is_file()
}

fn read_batches(path: &Path) -> Result<Vec<RecordBatch>, LeRobotError> {
    let file = std::fs::File::open(path).map_err(io(path))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(pq(path))?
        .build()
        .map_err(pq(path))?;
    reader.collect::<Result<Vec<_>, _>>().map_err(arrow(path))
}

fn format_err(path: &Path, reason: impl Into<String>) -> LeRobotError {
    LeRobotError::Format {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// A column of `batch` by name.
fn column<'a>(
    batch: &'a RecordBatch,
    name: &str,
    path: &Path,
) -> Result<&'a ArrayRef, LeRobotError> {
    batch
        .column_by_name(name)
        .ok_or_else(|| format_err(path, format!("no column '{name}'")))
}

fn int_column(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<i64>, LeRobotError> {
    column(batch, name, path)?
        .as_any()
        .downcast_ref::<Int64Array>()
        .map(|a| a.values().to_vec())
        .ok_or_else(|| format_err(path, format!("column '{name}' is not int64")))
}

/// The values of a vector column, row-major, as f64.
fn vector_column(
    batch: &RecordBatch,
    name: &str,
    width: usize,
    path: &Path,
) -> Result<Vec<f64>, LeRobotError> {
    let col = column(batch, name, path)?;
    let values: ArrayRef = if let Some(a) = col.as_any().downcast_ref::<FixedSizeListArray>() {
        if a.value_length() as usize != width {
            return Err(format_err(
                path,
                format!(
                    "column '{name}' holds {} values per row, info.json says {width}",
                    a.value_length()
                ),
            ));
        }
        a.values().clone()
    } else if let Some(a) = col.as_any().downcast_ref::<ListArray>() {
        a.values().clone()
    } else {
        return Err(format_err(
            path,
            format!("column '{name}' is not a list of float32"),
        ));
    };
    let v: Vec<f64> = if let Some(f) = values.as_any().downcast_ref::<Float32Array>() {
        f.values().iter().map(|x| f64::from(*x)).collect()
    } else if let Some(f) = values.as_any().downcast_ref::<Float64Array>() {
        f.values().to_vec()
    } else {
        return Err(format_err(
            path,
            format!("column '{name}' is not float32 or float64"),
        ));
    };
    if v.len() != batch.num_rows() * width {
        return Err(format_err(
            path,
            format!(
                "column '{name}' has {} values for {} rows of {width}",
                v.len(),
                batch.num_rows()
            ),
        ));
    }
    Ok(v)
}

/// The trainer's sequences of `kind` from the dataset in `dir`, and the dataset's hash (SHA-256
/// of its files, by relative path): inputs, targets and current targets normalised with the
/// config's ranges, the first `training.drop_first_s` dropped, as `dataset::load` makes them
/// from the episodes themselves. The dataset's frame rate must be the policy rate, and its
/// frames the period means.
pub fn load(
    dir: &Path,
    kind: ModelKind,
    config: &Config,
) -> Result<(Vec<Sequence>, String), LeRobotError> {
    let info_path = dir.join(INFO_FILE);
    let text = std::fs::read_to_string(&info_path).map_err(io(&info_path))?;
    let info: Value = serde_json::from_str(&text)
        .map_err(|e| format_err(&info_path, format!("not JSON: {e}")))?;
    if info["codebase_version"] != CODEBASE_VERSION {
        return Err(format_err(
            &info_path,
            format!(
                "codebase_version is {}, this reads {CODEBASE_VERSION}",
                info["codebase_version"]
            ),
        ));
    }
    let fps = info["fps"]
        .as_u64()
        .ok_or_else(|| format_err(&info_path, "no whole-number fps"))? as u32;
    let period = config.control.period_s;
    let step = ticks_per_frame(fps, period)?;
    let t = &config.training;
    let policy_step = (t.policy_period_s / period).round() as usize;
    if step != policy_step {
        return Err(LeRobotError::Settings(format!(
            "the dataset has {fps} frames per second, but the trainer steps every {} s (training.policy_period_s): export it at {} fps",
            t.policy_period_s,
            (1.0 / t.policy_period_s).round()
        )));
    }
    if !t.average_over_period {
        return Err(LeRobotError::Settings(
            "the dataset's frames are period means, but training.average_over_period is false: train on the episodes themselves".into(),
        ));
    }
    if info["bilateral"]["ticks_per_frame"].as_u64() != Some(step as u64) {
        return Err(format_err(&info_path, "no bilateral.ticks_per_frame equal to its fps: not written by `bilateral export lerobot`"));
    }
    // Where each control-state field is: (feature, index) by its name in info.json.
    let mut at: BTreeMap<String, (String, usize)> = BTreeMap::new();
    let mut widths: BTreeMap<String, usize> = BTreeMap::new();
    for (key, names) in vector_features() {
        let listed: Vec<String> = serde_json::from_value(info["features"][key]["names"].clone())
            .map_err(|_| format_err(&info_path, format!("feature '{key}' has no names")))?;
        if listed != names {
            return Err(format_err(
                &info_path,
                format!("feature '{key}' names {listed:?}, this layout {names:?}"),
            ));
        }
        widths.insert(key.to_string(), names.len());
        for (i, n) in names.into_iter().enumerate() {
            at.insert(n, (key.to_string(), i));
        }
    }
    let data_dir = dir.join("data");
    let mut data_files = Vec::new();
    for chunk in sorted_dir(&data_dir)? {
        for f in sorted_dir(&chunk)? {
            if f.extension().is_some_and(|x| x == "parquet") {
                data_files.push(f);
            }
        }
    }
    if data_files.is_empty() {
        return Err(format_err(&data_dir, "no data/chunk-*/file-*.parquet"));
    }
    // Rows by episode, in order.
    let mut by_episode: BTreeMap<i64, Vec<DataRow>> = BTreeMap::new();
    for path in &data_files {
        for batch in read_batches(path)? {
            let episode = int_column(&batch, "episode_index", path)?;
            let frame = int_column(&batch, "frame_index", path)?;
            let tick = int_column(&batch, "episode_tick", path)?;
            let mut vectors = BTreeMap::new();
            for (key, width) in &widths {
                vectors.insert(
                    key.clone(),
                    (vector_column(&batch, key, *width, path)?, *width),
                );
            }
            for r in 0..batch.num_rows() {
                let row: BTreeMap<String, Vec<f64>> = vectors
                    .iter()
                    .map(|(k, (v, w))| (k.clone(), v[r * w..(r + 1) * w].to_vec()))
                    .collect();
                by_episode
                    .entry(episode[r])
                    .or_default()
                    .push((frame[r], tick[r], row));
            }
        }
    }
    let names = episode_names(dir)?;
    let (inputs_s, outputs_s) = dataset::signals_for(kind, config);
    let pick = |row: &BTreeMap<String, Vec<f64>>,
                signals: &[crate::policy::Signal]|
     -> Result<Vec<f64>, LeRobotError> {
        signals
            .iter()
            .map(|s| {
                let (key, i) = at.get(&s.name).ok_or_else(|| {
                    LeRobotError::Settings(format!("the dataset has no '{}'", s.name))
                })?;
                Ok(row[key][*i])
            })
            .collect()
    };
    let target_signals = |row: &BTreeMap<String, Vec<f64>>| pick(row, &outputs_s);
    let skip = (t.drop_first_s / period).round() as i64;
    let horizon = ((t.horizon_s / period).round() as usize) / step;
    let mut out = Vec::new();
    for (episode, mut rows) in by_episode {
        rows.sort_by_key(|r| r.0);
        let name = names
            .get(&episode)
            .cloned()
            .unwrap_or_else(|| format!("episode_{episode:06}"));
        let first = skip.max(step as i64 - 1);
        let start = rows.partition_point(|r| r.1 < first);
        if rows.len() <= start + horizon {
            return Err(LeRobotError::Settings(format!(
                "episode {name} has {} frames, too few after the first {} s",
                rows.len(),
                t.drop_first_s
            )));
        }
        let mut seq = Sequence {
            name,
            inputs: Vec::new(),
            targets: Vec::new(),
            current: Vec::new(),
            weights: None,
        };
        for j in start..rows.len() - horizon {
            seq.inputs
                .push(dataset::normalise(&pick(&rows[j].2, &inputs_s)?, &inputs_s));
            seq.targets.push(dataset::normalise(
                &target_signals(&rows[j + horizon].2)?,
                &outputs_s,
            ));
            seq.current
                .push(dataset::normalise(&target_signals(&rows[j].2)?, &outputs_s));
        }
        out.push(seq);
    }
    Ok((out, hash_dir(dir)?))
}

/// `source_episode` of each episode, where the episodes file has it.
fn episode_names(dir: &Path) -> Result<BTreeMap<i64, String>, LeRobotError> {
    let mut out = BTreeMap::new();
    let meta = dir.join("meta/episodes");
    for chunk in sorted_dir(&meta)? {
        for path in sorted_dir(&chunk)? {
            for batch in read_batches(&path)? {
                let episode = int_column(&batch, "episode_index", &path)?;
                let Some(names) = batch
                    .column_by_name("source_episode")
                    .and_then(|c| c.as_any().downcast_ref::<StringArray>().cloned())
                else {
                    continue;
                };
                for (e, n) in episode.iter().zip(names.iter()) {
                    if let Some(n) = n {
                        out.insert(*e, n.to_owned());
                    }
                }
            }
        }
    }
    Ok(out)
}

fn sorted_dir(dir: &Path) -> Result<Vec<PathBuf>, LeRobotError> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    v.sort();
    Ok(v)
}

/// SHA-256 over the dataset's files (relative path, then bytes), sorted by path.
fn hash_dir(dir: &Path) -> Result<String, LeRobotError> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), LeRobotError> {
        for p in sorted_dir(dir)? {
            if p.is_dir() {
                walk(&p, out)?;
            } else {
                out.push(p);
            }
        }
        Ok(())
    }
    let mut files = Vec::new();
    walk(dir, &mut files)?;
    let mut h = Sha256::new();
    for f in &files {
        let rel = f.strip_prefix(dir).unwrap_or(f);
        h.update(rel.to_string_lossy().as_bytes());
        h.update(std::fs::read(f).map_err(io(f))?);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frames::FrameHeader;

    fn states(n: usize) -> Vec<ControlState> {
        (0..n)
            .map(|k| {
                let mut s = ControlState {
                    header: FrameHeader::new(k as u64, 1_000 + k as u64 * 1_000_000),
                    sample_seq: k as u64,
                    ..ControlState::default()
                };
                s.slave.angle = [k as f64, 0.5, -(k as f64)];
                s.master.velocity = [0.0, 2.0 * k as f64, 0.0];
                s.slave.torque_reference = [0.0, 0.0, 0.001 * k as f64];
                s
            })
            .collect()
    }

    #[test]
    fn frames_are_period_means_on_the_trainers_grid() {
        let s = states(100);
        // 20 ticks a frame, the trainer dropping 40: on its grid (ticks 0 mod 20), from the
        // first full period.
        let f = frames(&s, 20, 40);
        assert_eq!(
            f.iter().map(|f| f.tick).collect::<Vec<_>>(),
            vec![20, 40, 60, 80]
        );
        // The mean of ticks 21..=40.
        assert_eq!(f[1].values[0][0], 30.5);
        assert_eq!(f[1].values[0][2], -30.5);
        assert_eq!(f[1].values[1][4], 61.0);
        assert!((f[1].values[2][2] - 0.0305).abs() < 1e-12);
        assert_eq!(f[1].stamp_ns, 1_000 + 40 * 1_000_000);
        // Dropping nothing: from the first full period.
        let f = frames(&s, 20, 0);
        assert_eq!(f[0].tick, 19);
        assert_eq!(f[0].values[0][0], 9.5);
    }

    #[test]
    fn a_frame_rate_must_divide_the_control_rate() {
        assert_eq!(ticks_per_frame(50, 0.001).unwrap(), 20);
        assert_eq!(ticks_per_frame(1000, 0.001).unwrap(), 1);
        for bad in [30, 0, 3000] {
            let e = ticks_per_frame(bad, 0.001).unwrap_err().to_string();
            assert!(
                e.contains("not a whole number of 1 ms control periods"),
                "{e}"
            );
        }
    }

    #[test]
    fn stats_are_exact_population_figures() {
        let s = stats(&[vec![4.0, 1.0, 3.0, 2.0, 5.0]]);
        assert_eq!(s["min"], vec![1.0]);
        assert_eq!(s["max"], vec![5.0]);
        assert_eq!(s["mean"], vec![3.0]);
        assert!((s["std"][0] - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(s["q50"], vec![3.0]);
        assert!((s["q10"][0] - 1.4).abs() < 1e-12);
    }
}
