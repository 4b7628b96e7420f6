//! `[logger]`: the logger process: where episodes go and how their chunks are written.

use super::check::{invalid, not_empty, positive};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// How the messages of an episode file are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EpisodeEncoding {
    /// Protobuf with physical values as 32-bit floats, the schema (a FileDescriptorSet) in the
    /// file: about a fifth of the JSON's size.
    #[default]
    Protobuf,
    /// JSON at full precision with JSON schemas: the format of episodes before protobuf (the
    /// committed models were trained on it; recording with it reproduces their data exactly).
    Json,
}

impl EpisodeEncoding {
    /// The MCAP message encoding.
    pub fn message_encoding(self) -> &'static str {
        match self {
            Self::Protobuf => "protobuf",
            Self::Json => "json",
        }
    }
}

/// The logger process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggerConfig {
    /// Directory of the episode files.
    pub episode_dir: String,
    /// Uncompressed size at which an MCAP chunk is closed and written (bytes).
    pub chunk_size_bytes: u64,
    /// Longest time a received frame waits in memory before its chunk is written (s).
    pub flush_period_s: f64,
    /// zstd compression level of the chunks.
    pub zstd_level: u32,
    /// Message encoding of the episodes written (`protobuf` or `json`); both are read.
    pub encoding: EpisodeEncoding,
}

impl Default for LoggerConfig {
    fn default() -> Self {
        Self {
            episode_dir: "episodes".into(),
            chunk_size_bytes: 256 * 1024,
            flush_period_s: 0.25,
            zstd_level: 3,
            encoding: EpisodeEncoding::Protobuf,
        }
    }
}

impl LoggerConfig {
    /// Checks every value of `[logger]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        not_empty("logger.episode_dir", &self.episode_dir)?;
        if self.chunk_size_bytes < 1024 {
            return invalid(
                "logger.chunk_size_bytes",
                format!("must be at least 1024, got {}", self.chunk_size_bytes),
            );
        }
        positive("logger.flush_period_s", self.flush_period_s)?;
        if !(1..=19).contains(&self.zstd_level) {
            return invalid(
                "logger.zstd_level",
                format!("must be 1..=19, got {}", self.zstd_level),
            );
        }
        Ok(())
    }
}
