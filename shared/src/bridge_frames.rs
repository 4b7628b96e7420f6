//! The frame in which the zenoh bridge (`bilateral-bridge`) reports what it forwarded, per
//! topic and direction: frames, sequence gaps, drops and refusals, the age of the policy
//! commands it imported, and whether a peer is connected. Published on
//! [`crate::ipc::BRIDGE_STATS`] with every health frame; `bilateral status` prints it.

use crate::frames::{FrameHeader, TimingStats};
use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Most topics one bridge forwards (both directions together).
pub const MAX_BRIDGED_TOPICS: usize = 12;

/// Values of [`BridgeTopicStats::direction`].
pub mod bridge_direction {
    /// Unused slot.
    pub const NONE: u32 = 0;
    /// From this machine's shared memory to zenoh.
    pub const EXPORT: u32 = 1;
    /// From zenoh into this machine's shared memory.
    pub const IMPORT: u32 = 2;
}

/// Counters of one bridged topic in one direction, since the bridge started.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    ZeroCopySend,
    Serialize,
    Deserialize,
    JsonSchema,
    Pod,
    Zeroable,
)]
#[type_name("bilateral.BridgeTopicStats.v1")]
pub struct BridgeTopicStats {
    /// Which topic: its index in the bridge's topic table (`bridge::topics`) (enumeration).
    pub topic: u32,
    /// One of [`bridge_direction`] (enumeration).
    pub direction: u32,
    /// Frames forwarded (count).
    pub frames: u64,
    /// Frames missing from the sequence numbers seen: on export, lost in shared memory before
    /// the bridge read them; on import, lost between the two bridges (count).
    pub gaps: u64,
    /// Frames the bridge itself dropped because a hand-over queue was full or zenoh refused
    /// to send (count).
    pub drops: u64,
    /// Imported frames refused: wrong size or schema version, or a policy command that was
    /// stale on arrival or answers no control state this machine published (count).
    pub refused: u64,
}

/// What the bridge forwarded, per topic and direction.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    Serialize,
    Deserialize,
    JsonSchema,
    Pod,
    Zeroable,
)]
#[type_name("bilateral.BridgeStats.v1")]
pub struct BridgeStats {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// zenoh peers (or routers) this bridge's session is connected to now (count).
    pub peers: u32,
    /// Slots of `topics` in use (count).
    pub topics_used: u32,
    /// Age of each imported policy command on arrival, in this machine's clock: from the
    /// stamp of the control state it answers to its arrival, over the last health window.
    pub command_age: TimingStats,
    /// Counters per topic and direction; the first `topics_used` are in use.
    pub topics: [BridgeTopicStats; MAX_BRIDGED_TOPICS],
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::size_of;

    #[test]
    fn layouts_have_no_padding() {
        assert_eq!(size_of::<BridgeTopicStats>(), 8 + 4 * 8);
        assert_eq!(
            size_of::<BridgeStats>(),
            24 + 8 + 32 + MAX_BRIDGED_TOPICS * 40
        );
    }
}
