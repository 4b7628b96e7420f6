//! Writing one episode: an MCAP file with one channel per topic. Messages are the frames as
//! protobuf (`proto/episode.proto`, its FileDescriptorSet stored as each channel's schema, so
//! Foxglove and Python's MCAP libraries decode them without this code); [`Encoding::Json`]
//! writes them as JSON with the frames' JSON schemas instead (the format of earlier episodes,
//! kept for comparison and for tools that want text). The file is written as
//! `NAME.mcap.part` and renamed to `NAME.mcap` when it is finished, so a `.mcap` file is always
//! complete.

use crate::frame_encoding::{ProtoFrame, DESCRIPTOR_SET, PACKAGE};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};
use schemars::JsonSchema;
use serde::Serialize;
use shared::frames::{
    ControlState, DeviceSample, Health, PolicyChunk, PolicyCommand, SimTruth, TorqueCommand,
};
use shared::ipc::{self, Topic};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

/// Name of the metadata record that summarises an episode.
pub const SUMMARY_METADATA: &str = "bilateral.episode";

/// Why an episode could not be written.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The file could not be created, written or renamed.
    #[error("episode file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The reason.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("episode file {path}: {source}")]
    Mcap {
        /// The file.
        path: String,
        /// The reason.
        source: mcap::McapError,
    },
}

/// The topics an episode records, in a fixed order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    /// [`DeviceSample`]
    DeviceSample = 0,
    /// [`SimTruth`]
    SimTruth = 1,
    /// [`TorqueCommand`]
    TorqueCommand = 2,
    /// [`ControlState`]
    ControlState = 3,
    /// [`PolicyCommand`]
    PolicyCommand = 4,
    /// [`Health`]
    Health = 5,
    /// [`PolicyChunk`] (model 3's chunks; absent from files written before it existed).
    PolicyChunk = 6,
}

impl Channel {
    /// How many channels there are.
    pub const COUNT: usize = 7;

    /// Every channel, in the order of their ids (`channel as usize`).
    pub const ALL: [Channel; Channel::COUNT] = [
        Channel::DeviceSample,
        Channel::SimTruth,
        Channel::TorqueCommand,
        Channel::ControlState,
        Channel::PolicyCommand,
        Channel::Health,
        Channel::PolicyChunk,
    ];

    /// Whether the channel is declared in a file only with its first frame (and its summary
    /// keys written only if it had a frame, a loss or a restart): model 3's chunks, so that an
    /// episode without any (every demonstration) is byte for byte what the logger wrote before
    /// they existed, and the training data keeps its hash.
    pub fn declared_with_first_frame(self) -> bool {
        self == Channel::PolicyChunk
    }

    /// The topic (and MCAP channel) name.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::DeviceSample => ipc::DEVICE_SAMPLE.name,
            Channel::SimTruth => ipc::SIM_TRUTH.name,
            Channel::TorqueCommand => ipc::TORQUE_COMMAND.name,
            Channel::ControlState => ipc::CONTROL_STATE.name,
            Channel::PolicyCommand => ipc::POLICY_COMMAND.name,
            Channel::Health => ipc::HEALTH.name,
            Channel::PolicyChunk => ipc::POLICY_CHUNK.name,
        }
    }

    /// The channel of a topic name.
    pub fn from_topic(topic: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.topic() == topic)
    }

    /// The protobuf message name of the channel's frames (in [`PACKAGE`]).
    pub fn message_name(self) -> &'static str {
        match self {
            Channel::DeviceSample => DeviceSample::NAME,
            Channel::SimTruth => SimTruth::NAME,
            Channel::TorqueCommand => TorqueCommand::NAME,
            Channel::ControlState => ControlState::NAME,
            Channel::PolicyCommand => PolicyCommand::NAME,
            Channel::Health => Health::NAME,
            Channel::PolicyChunk => PolicyChunk::NAME,
        }
    }

    fn json_schema(self) -> (&'static str, String) {
        fn of<T: JsonSchema>(_: Topic<T>) -> String {
            serde_json::to_string(&schemars::schema_for!(T)).expect("schemas serialise")
        }
        match self {
            Channel::DeviceSample => ("bilateral.DeviceSample.v1", of(ipc::DEVICE_SAMPLE)),
            Channel::SimTruth => ("bilateral.SimTruth.v1", of(ipc::SIM_TRUTH)),
            Channel::TorqueCommand => ("bilateral.TorqueCommand.v1", of(ipc::TORQUE_COMMAND)),
            Channel::ControlState => ("bilateral.ControlState.v1", of(ipc::CONTROL_STATE)),
            Channel::PolicyCommand => ("bilateral.PolicyCommand.v1", of(ipc::POLICY_COMMAND)),
            Channel::Health => ("bilateral.Health.v1", of(ipc::HEALTH)),
            Channel::PolicyChunk => ("bilateral.PolicyChunk.v1", of(ipc::POLICY_CHUNK)),
        }
    }
}

/// A frame the episode writer can record.
pub trait Recordable: Serialize + ProtoFrame {
    /// Its channel.
    const CHANNEL: Channel;
    /// Its sequence number on its topic.
    fn seq(&self) -> u64;
    /// Its timestamp (ns).
    fn stamp_ns(&self) -> u64;
    /// Which publisher's sequence it belongs to, for topics several services publish on
    /// (health: the service id); 0 elsewhere.
    fn stream(&self) -> u32 {
        0
    }
}

macro_rules! recordable {
    ($t:ty, $c:expr) => {
        impl Recordable for $t {
            const CHANNEL: Channel = $c;
            fn seq(&self) -> u64 {
                self.header.seq
            }
            fn stamp_ns(&self) -> u64 {
                self.header.stamp_ns
            }
        }
    };
}
recordable!(DeviceSample, Channel::DeviceSample);
recordable!(SimTruth, Channel::SimTruth);
recordable!(TorqueCommand, Channel::TorqueCommand);
recordable!(ControlState, Channel::ControlState);
recordable!(PolicyCommand, Channel::PolicyCommand);
recordable!(PolicyChunk, Channel::PolicyChunk);

impl Recordable for Health {
    const CHANNEL: Channel = Channel::Health;
    fn seq(&self) -> u64 {
        self.header.seq
    }
    fn stamp_ns(&self) -> u64 {
        self.header.stamp_ns
    }
    fn stream(&self) -> u32 {
        self.service
    }
}

/// What the summary metadata of an episode says, beyond the per-channel frame counts.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SummaryFacts {
    /// Episode name.
    pub name: String,
    /// Device samples requested (0: until stopped).
    pub ticks_requested: u64,
    /// Sequence number of the first device sample.
    pub first_device_seq: Option<u64>,
    /// When it started and stopped (ns).
    pub started_ns: u64,
    /// When it stopped (ns).
    pub stopped_ns: u64,
    /// Frames lost per channel.
    pub lost: [u64; Channel::COUNT],
    /// Publisher restarts per channel.
    pub restarts: [u64; Channel::COUNT],
    /// How it was recorded: `real-time` or `virtual-time`.
    pub clock: &'static str,
}

/// The summary metadata record of an episode, the same for every way of recording one.
pub fn summary_metadata(
    facts: &SummaryFacts,
    counts: impl Fn(Channel) -> u64,
) -> BTreeMap<String, String> {
    let mut meta = BTreeMap::new();
    meta.insert("name".into(), facts.name.clone());
    meta.insert("schema_version".into(), shared::SCHEMA_VERSION.to_string());
    meta.insert("clock".into(), facts.clock.to_owned());
    meta.insert("ticks_requested".into(), facts.ticks_requested.to_string());
    meta.insert(
        "first_device_seq".into(),
        facts
            .first_device_seq
            .map_or("none".into(), |f| f.to_string()),
    );
    meta.insert("started_ns".into(), facts.started_ns.to_string());
    meta.insert("stopped_ns".into(), facts.stopped_ns.to_string());
    for c in Channel::ALL {
        let i = c as usize;
        if c.declared_with_first_frame()
            && counts(c) == 0
            && facts.lost[i] == 0
            && facts.restarts[i] == 0
        {
            // Not in the file at all: an episode without it is what it was before it existed.
            continue;
        }
        meta.insert(format!("frames.{}", c.topic()), counts(c).to_string());
        meta.insert(format!("lost.{}", c.topic()), facts.lost[i].to_string());
        meta.insert(
            format!("publisher_restarts.{}", c.topic()),
            facts.restarts[i].to_string(),
        );
    }
    meta.insert(
        "lost_total".into(),
        facts.lost.iter().sum::<u64>().to_string(),
    );
    meta
}

/// How the messages of an episode are encoded (`logger.encoding`).
pub use shared::config::EpisodeEncoding as Encoding;

/// Chunking, compression and encoding of an episode file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterSettings {
    /// Uncompressed chunk size at which a chunk is written (bytes).
    pub chunk_size_bytes: u64,
    /// zstd level.
    pub zstd_level: u32,
    /// Message encoding.
    pub encoding: Encoding,
}

impl WriterSettings {
    /// The settings of `[logger]`.
    pub fn from_config(logger: &shared::config::LoggerConfig) -> Self {
        Self {
            chunk_size_bytes: logger.chunk_size_bytes,
            zstd_level: logger.zstd_level,
            encoding: logger.encoding,
        }
    }
}

/// Writes frames into an MCAP stream.
pub struct EpisodeWriter<W: Write + Seek> {
    writer: Writer<W>,
    /// Each channel's MCAP id, once declared.
    channel_ids: [Option<u16>; Channel::COUNT],
    counts: [u64; Channel::COUNT],
    label: String,
    encoding: Encoding,
    buf: Vec<u8>,
}

impl<W: Write + Seek> std::fmt::Debug for EpisodeWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeWriter")
            .field("label", &self.label)
            .field("counts", &self.counts)
            .finish()
    }
}

impl<W: Write + Seek> EpisodeWriter<W> {
    /// Starts an MCAP stream on `out`, with every channel and its schema declared (but those
    /// [`Channel::declared_with_first_frame`]); `label` names the stream in errors.
    pub fn new(out: W, settings: WriterSettings, label: &str) -> Result<Self, EpisodeError> {
        let mcap_err = |source| EpisodeError::Mcap {
            path: label.to_owned(),
            source,
        };
        let options = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_level(settings.zstd_level)
            .chunk_size(Some(settings.chunk_size_bytes))
            .profile("")
            .library(concat!("bilateral-logger ", env!("CARGO_PKG_VERSION")));
        let mut writer = Writer::with_options(out, options).map_err(mcap_err)?;
        let mut channel_ids = [None; Channel::COUNT];
        for channel in Channel::ALL {
            if !channel.declared_with_first_frame() {
                channel_ids[channel as usize] =
                    Some(declare(&mut writer, channel, settings.encoding).map_err(mcap_err)?);
            }
        }
        Ok(Self {
            writer,
            channel_ids,
            counts: [0; Channel::COUNT],
            label: label.to_owned(),
            encoding: settings.encoding,
            buf: Vec::with_capacity(1024),
        })
    }

    /// Writes one frame, logged at `log_time_ns`.
    pub fn write<T: Recordable>(
        &mut self,
        frame: &T,
        log_time_ns: u64,
    ) -> Result<(), EpisodeError> {
        self.buf.clear();
        match self.encoding {
            Encoding::Protobuf => frame.encode_into(&mut self.buf),
            Encoding::Json => {
                serde_json::to_writer(&mut self.buf, frame).expect("frames serialise")
            }
        }
        let slot = T::CHANNEL as usize;
        let channel_id = match self.channel_ids[slot] {
            Some(id) => id,
            None => {
                let id =
                    declare(&mut self.writer, T::CHANNEL, self.encoding).map_err(|source| {
                        EpisodeError::Mcap {
                            path: self.label.clone(),
                            source,
                        }
                    })?;
                self.channel_ids[slot] = Some(id);
                id
            }
        };
        let header = MessageHeader {
            channel_id,
            sequence: frame.seq() as u32,
            log_time: log_time_ns,
            publish_time: frame.stamp_ns(),
        };
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| EpisodeError::Mcap {
                path: self.label.clone(),
                source,
            })?;
        self.counts[T::CHANNEL as usize] += 1;
        Ok(())
    }

    /// Frames written per channel.
    pub fn count(&self, channel: Channel) -> u64 {
        self.counts[channel as usize]
    }

    /// Closes the current chunk and pushes it to the underlying writer, so a crash loses only
    /// what comes after.
    pub fn flush(&mut self) -> Result<(), EpisodeError> {
        self.writer.flush().map_err(|source| EpisodeError::Mcap {
            path: self.label.clone(),
            source,
        })
    }

    /// Writes the summary metadata and the MCAP summary section, and returns the stream.
    pub fn finish(mut self, summary: BTreeMap<String, String>) -> Result<W, EpisodeError> {
        let label = self.label.clone();
        let mcap_err = |source| EpisodeError::Mcap {
            path: label.clone(),
            source,
        };
        self.writer
            .write_metadata(&Metadata {
                name: SUMMARY_METADATA.into(),
                metadata: summary,
            })
            .map_err(mcap_err)?;
        self.writer.finish().map_err(mcap_err)?;
        Ok(self.writer.into_inner())
    }
}

/// Declares `channel` and its schema in `writer`; its MCAP channel id.
fn declare<W: Write + Seek>(
    writer: &mut Writer<W>,
    channel: Channel,
    encoding: Encoding,
) -> Result<u16, mcap::McapError> {
    let schema_id = match encoding {
        Encoding::Protobuf => writer.add_schema(
            &format!("{PACKAGE}.{}", channel.message_name()),
            "protobuf",
            DESCRIPTOR_SET,
        ),
        Encoding::Json => {
            let (schema_name, schema) = channel.json_schema();
            writer.add_schema(schema_name, "jsonschema", schema.as_bytes())
        }
    }?;
    writer.add_channel(
        schema_id,
        channel.topic(),
        encoding.message_encoding(),
        &BTreeMap::new(),
    )
}

/// An episode being written to `DIR/NAME.mcap.part`.
#[derive(Debug)]
pub struct EpisodeFile {
    writer: EpisodeWriter<BufWriter<File>>,
    part: PathBuf,
    path: PathBuf,
}

impl EpisodeFile {
    /// Creates `dir/name.mcap.part` (and `dir`). If `name.mcap` exists, the episode is named
    /// `name-2`, `name-3`, ... instead: an earlier recording is never overwritten.
    pub fn create(dir: &Path, name: &str, settings: WriterSettings) -> Result<Self, EpisodeError> {
        let io_err = |path: &Path, source| EpisodeError::Io {
            path: path.display().to_string(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let mut n = 1;
        let (path, part, file) = loop {
            let stem = if n == 1 {
                name.to_owned()
            } else {
                format!("{name}-{n}")
            };
            let path = dir.join(format!("{stem}.mcap"));
            let part = dir.join(format!("{stem}.mcap.part"));
            if !path.exists() {
                match std::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&part)
                {
                    Ok(file) => break (path, part, file),
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                    Err(e) => return Err(io_err(&part, e)),
                }
            }
            n += 1;
        };
        let writer =
            EpisodeWriter::new(BufWriter::new(file), settings, &part.display().to_string())?;
        Ok(Self { writer, part, path })
    }

    /// The writer.
    pub fn writer(&mut self) -> &mut EpisodeWriter<BufWriter<File>> {
        &mut self.writer
    }

    /// Frames written per channel.
    pub fn count(&self, channel: Channel) -> u64 {
        self.writer.count(channel)
    }

    /// Where the finished episode will be.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Finishes the file, syncs it to disk and renames it to `NAME.mcap`.
    pub fn finish(self, summary: BTreeMap<String, String>) -> Result<PathBuf, EpisodeError> {
        let io_err = |path: &Path, source| EpisodeError::Io {
            path: path.display().to_string(),
            source,
        };
        let out = self.writer.finish(summary)?;
        let file = out
            .into_inner()
            .map_err(|e| io_err(&self.part, e.into_error()))?;
        file.sync_all().map_err(|e| io_err(&self.part, e))?;
        std::fs::rename(&self.part, &self.path).map_err(|e| io_err(&self.path, e))?;
        Ok(self.path)
    }
}
