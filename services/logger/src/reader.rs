//! Reading an episode back into frames. A complete file reads whole; a file cut short (the
//! logger killed with SIGKILL, a full disk) reads up to its last complete chunk, and the reader
//! says where and why it stopped instead of failing.

use crate::episode::{Channel, SUMMARY_METADATA};
use mcap::read::ChunkFlattener;
use mcap::records::Record;
use shared::frames::{ControlState, DeviceSample, Health, PolicyCommand, SimTruth, TorqueCommand};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Why an episode could not be read at all.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read episode {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The reason.
        source: std::io::Error,
    },
    /// Not an MCAP file.
    #[error("{path} is not an MCAP file: {reason}")]
    NotMcap {
        /// The file.
        path: String,
        /// The reason.
        reason: String,
    },
    /// A message does not decode as the frame its channel carries.
    #[error("{path}: message {index} on {topic} is not a valid frame: {reason}")]
    BadMessage {
        /// The file.
        path: String,
        /// The channel.
        topic: String,
        /// Index of the message in the file.
        index: usize,
        /// The reason.
        reason: String,
    },
}

/// The frames of an episode, per topic, in file order.
#[derive(Debug, Clone, Default)]
pub struct Episode {
    /// Device samples.
    pub device_samples: Vec<DeviceSample>,
    /// Simulator ground truth.
    pub sim_truth: Vec<SimTruth>,
    /// Torque commands.
    pub torque_commands: Vec<TorqueCommand>,
    /// Control states.
    pub control_states: Vec<ControlState>,
    /// Policy commands.
    pub policy_commands: Vec<PolicyCommand>,
    /// Health frames.
    pub health: Vec<Health>,
    /// The summary the logger wrote when it closed the episode (absent if it was cut short).
    pub summary: Option<BTreeMap<String, String>>,
    /// Why reading stopped early, if the file is cut short.
    pub truncated: Option<String>,
    /// Topics seen in the file (channels declared), whether or not they carry messages.
    pub topics: Vec<String>,
}

impl Episode {
    /// The summary's count of frames the logger lost (`lost_total`), if the summary is there.
    pub fn lost_total(&self) -> Option<&str> {
        self.summary
            .as_ref()
            .and_then(|s| s.get("lost_total"))
            .map(String::as_str)
    }
}

/// Reads the episode at `path`.
pub fn read_episode(path: &Path) -> Result<Episode, ReadError> {
    let label = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: label.clone(),
        source,
    })?;
    read_episode_bytes(&bytes, &label)
}

/// Reads an episode from memory; `label` names it in errors.
pub fn read_episode_bytes(bytes: &[u8], label: &str) -> Result<Episode, ReadError> {
    let records = ChunkFlattener::new(bytes).map_err(|e| ReadError::NotMcap {
        path: label.to_owned(),
        reason: e.to_string(),
    })?;
    if bytes.len() < 8 || &bytes[1..5] != b"MCAP" {
        return Err(ReadError::NotMcap {
            path: label.to_owned(),
            reason: "no MCAP magic at the start".into(),
        });
    }
    let mut episode = Episode::default();
    let mut channels: HashMap<u16, Channel> = HashMap::new();
    let mut index = 0usize;
    for record in records {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                episode.truncated = Some(e.to_string());
                break;
            }
        };
        match record {
            Record::Channel(c) => {
                episode.topics.push(c.topic.clone());
                if let Some(channel) = Channel::from_topic(&c.topic) {
                    channels.insert(c.id, channel);
                }
            }
            Record::Message { header, data } => {
                if let Some(channel) = channels.get(&header.channel_id) {
                    decode(&mut episode, *channel, &data).map_err(|e| ReadError::BadMessage {
                        path: label.to_owned(),
                        topic: channel.topic().to_owned(),
                        index,
                        reason: e.to_string(),
                    })?;
                }
                index += 1;
            }
            Record::Metadata(m) if m.name == SUMMARY_METADATA => episode.summary = Some(m.metadata),
            _ => {}
        }
    }
    Ok(episode)
}

fn decode(e: &mut Episode, channel: Channel, data: &[u8]) -> Result<(), serde_json::Error> {
    fn parse<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T, serde_json::Error> {
        serde_json::from_slice(data)
    }
    match channel {
        Channel::DeviceSample => e.device_samples.push(parse(data)?),
        Channel::SimTruth => e.sim_truth.push(parse(data)?),
        Channel::TorqueCommand => e.torque_commands.push(parse(data)?),
        Channel::ControlState => e.control_states.push(parse(data)?),
        Channel::PolicyCommand => e.policy_commands.push(parse(data)?),
        Channel::Health => e.health.push(parse(data)?),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::{EpisodeWriter, WriterSettings};
    use shared::frames::FrameHeader;
    use std::io::Cursor;

    const SETTINGS: WriterSettings = WriterSettings {
        chunk_size_bytes: 4096,
        zstd_level: 3,
    };

    fn state(seq: u64) -> ControlState {
        let mut s = ControlState {
            header: FrameHeader::new(seq, 1_000_000 * seq),
            sample_seq: seq,
            ..ControlState::default()
        };
        s.slave.angle = [0.1 * seq as f64, 1.0 / 3.0, -2.5e-7];
        s
    }

    fn written(n: u64) -> Vec<u8> {
        let mut w = EpisodeWriter::new(Cursor::new(Vec::new()), SETTINGS, "test").unwrap();
        for seq in 0..n {
            w.write(&state(seq), seq).unwrap();
            w.write(
                &DeviceSample {
                    header: FrameHeader::new(seq, seq),
                    ..DeviceSample::default()
                },
                seq,
            )
            .unwrap();
        }
        let mut summary = BTreeMap::new();
        summary.insert("frames".to_owned(), (2 * n).to_string());
        w.finish(summary).unwrap().into_inner()
    }

    #[test]
    fn frames_round_trip_exactly() {
        let bytes = written(500);
        let e = read_episode_bytes(&bytes, "mem").unwrap();
        assert!(e.truncated.is_none());
        assert_eq!(e.control_states.len(), 500);
        assert_eq!(e.device_samples.len(), 500);
        for (i, s) in e.control_states.iter().enumerate() {
            assert_eq!(*s, state(i as u64), "JSON must round-trip f64 exactly");
        }
        assert_eq!(e.summary.unwrap()["frames"], "1000");
        assert!(e.topics.iter().any(|t| t == Channel::SimTruth.topic()));
    }

    #[test]
    fn a_file_cut_short_reads_up_to_its_last_complete_chunk() {
        let bytes = written(2000);
        let cut = &bytes[..bytes.len() * 2 / 3];
        let e = read_episode_bytes(cut, "cut").unwrap();
        assert!(e.truncated.is_some());
        assert!(e.summary.is_none());
        let n = e.control_states.len();
        assert!(n > 500 && n < 2000, "{n} states");
        // What it has is a prefix of what was written, in order.
        for (i, s) in e.control_states.iter().enumerate() {
            assert_eq!(s.header.seq, i as u64);
        }
    }

    #[test]
    fn not_mcap_is_refused() {
        let err = read_episode_bytes(b"hello, this is not an episode", "x.mcap").unwrap_err();
        assert!(matches!(err, ReadError::NotMcap { .. }), "{err}");
    }
}
