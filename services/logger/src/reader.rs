//! Reading an episode back into frames. A complete file reads whole; a file cut short (the
//! logger killed with SIGKILL, a full disk) reads up to its last complete chunk, and the reader
//! says where and why it stopped instead of failing. Messages decode by their channel's
//! encoding: protobuf (what the logger writes) or JSON (episodes of earlier versions).

use crate::episode::{Channel, Encoding, SUMMARY_METADATA};
use crate::frame_encoding::{DecodeError, ProtoFrame};
use mcap::read::ChunkFlattener;
use mcap::records::Record;
use shared::frames::{
    ControlState, DeviceSample, Health, PolicyChunk, PolicyCommand, SimTruth, TorqueCommand,
};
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
    /// Policy chunks (model 3); empty for files written before the logger recorded them.
    pub policy_chunks: Vec<PolicyChunk>,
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
    let mut channels: HashMap<u16, (Channel, Encoding)> = HashMap::new();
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
                    let encoding = match c.message_encoding.as_str() {
                        "protobuf" => Encoding::Protobuf,
                        "json" => Encoding::Json,
                        other => {
                            return Err(ReadError::BadMessage {
                                path: label.to_owned(),
                                topic: c.topic.clone(),
                                index,
                                reason: format!(
                                    "message encoding {other:?}: only protobuf and json are read"
                                ),
                            })
                        }
                    };
                    channels.insert(c.id, (channel, encoding));
                }
            }
            Record::Message { header, data } => {
                if let Some(&(channel, encoding)) = channels.get(&header.channel_id) {
                    decode(&mut episode, channel, encoding, &data).map_err(|e| {
                        ReadError::BadMessage {
                            path: label.to_owned(),
                            topic: channel.topic().to_owned(),
                            index,
                            reason: e.to_string(),
                        }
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

fn decode(
    e: &mut Episode,
    channel: Channel,
    encoding: Encoding,
    data: &[u8],
) -> Result<(), DecodeError> {
    fn parse<T: serde::de::DeserializeOwned + ProtoFrame>(
        encoding: Encoding,
        data: &[u8],
    ) -> Result<T, DecodeError> {
        Ok(match encoding {
            Encoding::Protobuf => T::decode(data)?,
            Encoding::Json => serde_json::from_slice(data)?,
        })
    }
    match channel {
        Channel::DeviceSample => e.device_samples.push(parse(encoding, data)?),
        Channel::SimTruth => e.sim_truth.push(parse(encoding, data)?),
        Channel::TorqueCommand => e.torque_commands.push(parse(encoding, data)?),
        Channel::ControlState => e.control_states.push(parse(encoding, data)?),
        Channel::PolicyCommand => e.policy_commands.push(parse(encoding, data)?),
        Channel::Health => e.health.push(parse(encoding, data)?),
        Channel::PolicyChunk => e.policy_chunks.push(parse(encoding, data)?),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::{EpisodeWriter, WriterSettings};
    use shared::frames::FrameHeader;
    use std::io::Cursor;

    fn settings(encoding: Encoding) -> WriterSettings {
        WriterSettings {
            chunk_size_bytes: 4096,
            zstd_level: 3,
            encoding,
        }
    }

    fn state(seq: u64) -> ControlState {
        let mut s = ControlState {
            header: FrameHeader::new(seq, 1_000_000 * seq),
            sample_seq: seq,
            ..ControlState::default()
        };
        s.slave.angle = [0.1 * seq as f64, 1.0 / 3.0, -2.5e-7];
        s
    }

    fn written(n: u64, encoding: Encoding) -> Vec<u8> {
        let mut w =
            EpisodeWriter::new(Cursor::new(Vec::new()), settings(encoding), "test").unwrap();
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
    fn json_frames_round_trip_exactly() {
        let bytes = written(500, Encoding::Json);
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
    fn protobuf_frames_keep_integers_exactly_and_floats_as_32_bit_floats() {
        let bytes = written(500, Encoding::Protobuf);
        let e = read_episode_bytes(&bytes, "mem").unwrap();
        assert!(e.truncated.is_none());
        assert_eq!(e.control_states.len(), 500);
        assert_eq!(e.device_samples.len(), 500);
        for (i, s) in e.control_states.iter().enumerate() {
            let mut want = state(i as u64);
            for v in &mut want.slave.angle {
                *v = f64::from(*v as f32);
            }
            assert_eq!(*s, want);
        }
        assert_eq!(e.summary.unwrap()["frames"], "1000");
        // Smaller than the same frames as JSON even when they are mostly zeros, which JSON
        // compresses best (`bilateral bench episode` measures a real demonstration).
        let json = written(500, Encoding::Json);
        assert!(
            bytes.len() < json.len(),
            "{} vs {}",
            bytes.len(),
            json.len()
        );
    }

    /// Policy chunk `seq`: `len` commands whose values differ in every row and column.
    fn policy_chunk(seq: u64, len: u32) -> PolicyChunk {
        let mut c = PolicyChunk {
            header: FrameHeader::new(seq, 10_000_000 * seq),
            state_seq: 10 * seq,
            state_stamp_ns: 10_000_000 * seq - 1_000,
            first_tick: 10 * seq + 1,
            step_ticks: 2,
            expiry_ns: 10_000_000 * seq + 100_000_000,
            model_hash: 0x0123_4567_89ab_cdef,
            model_kind: shared::frames::model_kind::CHUNKED_MASTER_COMMAND,
            len,
            ..PolicyChunk::default()
        };
        for (r, row) in c.values.iter_mut().take(len as usize).enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = seq as f64 + r as f64 / 7.0 - j as f64 * 0.3;
            }
        }
        c
    }

    #[test]
    fn policy_chunks_read_back_in_both_encodings() {
        let chunks: Vec<_> = (1..=40)
            .map(|seq| policy_chunk(seq, 1 + (seq % 32) as u32))
            .collect();
        for encoding in [Encoding::Protobuf, Encoding::Json] {
            let mut w =
                EpisodeWriter::new(Cursor::new(Vec::new()), settings(encoding), "test").unwrap();
            for (i, c) in chunks.iter().enumerate() {
                w.write(&state(i as u64), i as u64).unwrap();
                w.write(c, i as u64).unwrap();
            }
            assert_eq!(w.count(Channel::PolicyChunk), 40);
            let bytes = w.finish(BTreeMap::new()).unwrap().into_inner();
            let e = read_episode_bytes(&bytes, "mem").unwrap();
            assert!(e.truncated.is_none());
            assert_eq!(e.control_states.len(), 40);
            let want: Vec<_> = match encoding {
                // JSON keeps the 64-bit values; protobuf keeps them as PolicyCommand's, 32-bit.
                Encoding::Json => chunks.clone(),
                Encoding::Protobuf => chunks
                    .iter()
                    .map(|c| {
                        let mut c = *c;
                        for v in c.values.as_flattened_mut() {
                            *v = f64::from(*v as f32);
                        }
                        c
                    })
                    .collect(),
            };
            assert_eq!(e.policy_chunks, want, "{encoding:?}");
            assert!(e.topics.iter().any(|t| t == Channel::PolicyChunk.topic()));
        }
    }

    #[test]
    fn a_file_without_the_policy_chunk_channel_reads_no_chunks() {
        // An episode of an earlier version: its channels do not include the chunks'.
        let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
        let name = format!("{}.{}", crate::frame_encoding::PACKAGE, ControlState::NAME);
        let schema = w
            .add_schema(&name, "protobuf", crate::frame_encoding::DESCRIPTOR_SET)
            .unwrap();
        let id = w
            .add_channel(
                schema,
                Channel::ControlState.topic(),
                "protobuf",
                &BTreeMap::new(),
            )
            .unwrap();
        let mut buf = Vec::new();
        state(3).encode_into(&mut buf);
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: 3,
            log_time: 3,
            publish_time: 3,
        };
        w.write_to_known_channel(&header, &buf).unwrap();
        w.finish().unwrap();
        let bytes = w.into_inner().into_inner();
        let e = read_episode_bytes(&bytes, "old").unwrap();
        assert!(e.truncated.is_none());
        assert_eq!(e.control_states.len(), 1);
        assert!(e.policy_chunks.is_empty());
        assert!(!e.topics.iter().any(|t| t == Channel::PolicyChunk.topic()));
    }

    #[test]
    fn a_file_cut_short_reads_up_to_its_last_complete_chunk() {
        for encoding in [Encoding::Protobuf, Encoding::Json] {
            let bytes = written(20_000, encoding);
            let cut = &bytes[..bytes.len() * 2 / 3];
            let e = read_episode_bytes(cut, "cut").unwrap();
            assert!(e.truncated.is_some());
            assert!(e.summary.is_none());
            let n = e.control_states.len();
            assert!(n > 5000 && n < 20_000, "{encoding:?}: {n} states");
            // What it has is a prefix of what was written, in order.
            for (i, s) in e.control_states.iter().enumerate() {
                assert_eq!(s.header.seq, i as u64);
            }
        }
    }

    #[test]
    fn not_mcap_is_refused() {
        let err = read_episode_bytes(b"hello, this is not an episode", "x.mcap").unwrap_err();
        assert!(matches!(err, ReadError::NotMcap { .. }), "{err}");
    }
}
