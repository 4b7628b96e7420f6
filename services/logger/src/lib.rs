//! The logger process's library. [`episode::EpisodeWriter`] is the pure core: frames in, an
//! MCAP file out (zstd-compressed chunks, JSON messages with JSON schemas, so Foxglove and
//! Python's `mcap` package read them). [`reader::read_episode`] reads an episode back, also one
//! cut short by a crash, up to its last complete chunk. [`service`] is the process's loop.

pub mod app;
pub mod episode;
pub mod frame_encoding;
pub mod reader;
pub mod service;

/// MCAP channel (topic) names, the iceoryx2 topic names.
pub mod channel {
    pub use shared::ipc::{
        CONTROL_STATE, DEVICE_SAMPLE, HEALTH, POLICY_CHUNK, POLICY_COMMAND, SIM_TRUTH,
        TORQUE_COMMAND,
    };
}
