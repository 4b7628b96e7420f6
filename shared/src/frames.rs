//! The fixed-size frames the processes exchange (DESIGN.md, "Processes"). Every frame is
//! `#[repr(C)]` plain data with no pointers and no implicit padding, starts with a
//! [`FrameHeader`] (sequence number, monotonic timestamp, schema version), and carries SI units.
//! They are iceoryx2 payloads as they are (`ZeroCopySend`, with an explicit type name that
//! carries the schema version, so two builds with different layouts refuse to connect); the
//! logger writes them to episode files as JSON with the JSON schema derived here, whose field
//! descriptions carry the units.

use crate::units::{Joint3, Nanos};
use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Version of the frame layouts below. Bump it whenever any frame changes shape or meaning.
pub const SCHEMA_VERSION: u32 = 1;

/// Common start of every frame.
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
#[type_name("bilateral.FrameHeader.v1")]
pub struct FrameHeader {
    /// Sequence number of this frame on its topic, starting at 0 when the publisher starts (count).
    pub seq: u64,
    /// Monotonic time at which the frame's content was valid (ns).
    pub stamp_ns: Nanos,
    /// [`SCHEMA_VERSION`] of the publisher (version number).
    pub schema_version: u32,
    /// Reserved, always 0 (keeps the layout free of implicit padding).
    pub reserved: u32,
}

impl FrameHeader {
    /// A header for frame number `seq` stamped at `stamp_ns`, with the current schema version.
    pub fn new(seq: u64, stamp_ns: Nanos) -> Self {
        Self {
            seq,
            stamp_ns,
            schema_version: SCHEMA_VERSION,
            reserved: 0,
        }
    }
}

/// Bits of [`DeviceSample::status`].
pub mod device_status {
    /// Motors are enabled and the newest torque command is being applied.
    pub const TORQUE_APPLIED: u32 = 1 << 0;
    /// No fresh torque command: the device applies zero torque (command watchdog).
    pub const COMMAND_STALE: u32 = 1 << 1;
    /// The backend reported an error (see the device's health frame).
    pub const DEVICE_ERROR: u32 = 1 << 2;
}

/// What the device measured at one tick. The Touch measures angles only.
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
#[type_name("bilateral.DeviceSample.v1")]
pub struct DeviceSample {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// Master joint angles, joint 3 absolute (rad).
    pub master_angle: Joint3,
    /// Slave joint angles, joint 3 absolute (rad).
    pub slave_angle: Joint3,
    /// Master motor torque applied during the period before this sample (N·m).
    pub applied_master_torque: Joint3,
    /// Slave motor torque applied during the period before this sample (N·m).
    pub applied_slave_torque: Joint3,
    /// How late the device woke for this tick after its deadline (ns).
    pub wake_lateness_ns: u64,
    /// Previous tick: from publishing its sample to receiving control's command for it; 0 if
    /// no command for it arrived in time (ns).
    pub round_trip_ns: u64,
    /// Bits of [`device_status`] describing the period before this sample (bit set).
    pub status: u32,
    /// Previous tick: how many samples before that tick's own the torque command it applied
    /// answered (0: the tick's own sample), or [`NO_COMMAND`] when it applied zero torque for
    /// want of a fresh command (count). The device's own record of what reached the motors.
    pub command_age_ticks: u32,
}

/// [`DeviceSample::command_age_ticks`] of a tick that applied no command.
pub const NO_COMMAND: u32 = u32::MAX;

/// Motor torques for both arms, computed from one device sample.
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
#[type_name("bilateral.TorqueCommand.v1")]
pub struct TorqueCommand {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// `header.seq` of the device sample this command answers (count).
    pub sample_seq: u64,
    /// Master motor torques, saturated (N·m).
    pub master_torque: Joint3,
    /// Slave motor torques, saturated (N·m).
    pub slave_torque: Joint3,
}

/// One arm's state as its side of the split 4-channel law sends it to the other side (master
/// and slave on two machines), every tick.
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
#[type_name("bilateral.RemoteArm.v1")]
pub struct RemoteArm {
    /// Sequence number (counts up by one per frame on its topic), stamp of the device sample
    /// it was computed from, schema version.
    pub header: FrameHeader,
    /// Which arm (`remote_side`).
    pub side: u32,
    /// `remote_flags` bits of the sender.
    pub flags: u32,
    /// Angle (rad).
    pub angle: Joint3,
    /// Angular velocity, pseudo-derivative (rad/s).
    pub velocity: Joint3,
    /// Reaction torque estimate (N·m).
    pub reaction: Joint3,
}

/// Values of [`RemoteArm::side`].
pub mod remote_side {
    /// The operator's arm.
    pub const MASTER: u32 = 0;
    /// The robot's arm.
    pub const SLAVE: u32 = 1;
}

/// Bits of [`RemoteArm::flags`].
pub mod remote_flags {
    /// The sender receives fresh frames from the side it sends to (within
    /// `control.remote.link_timeout_ms`).
    pub const HEARS_PEER: u32 = 1 << 0;
}

/// Operating mode of the controller, as carried in [`ControlState::mode`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ControlMode {
    /// Hold both arms at the pose they had when safe hold began (the fallback of every fault).
    #[default]
    SafeHold = 0,
    /// 4-channel bilateral teleoperation: a person moves the master.
    Teleoperation = 1,
    /// Autonomous, model 1: a policy gives the slave's torque reference.
    AutonomousModel1 = 2,
    /// Autonomous, model 2: a policy gives master angle, velocity and torque commands that
    /// replace the master in the slave's bilateral law.
    AutonomousModel2 = 3,
    /// Assisted autonomy: teleoperation in which the policy's master command (model 2 or 3)
    /// pulls the master compliantly, so the operator feels what the policy does and wins by
    /// pushing against it (`control.assist`).
    Assist = 4,
}

impl ControlMode {
    /// The mode for a wire value, if it names one.
    pub fn from_u32(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::SafeHold),
            1 => Some(Self::Teleoperation),
            2 => Some(Self::AutonomousModel1),
            3 => Some(Self::AutonomousModel2),
            4 => Some(Self::Assist),
            _ => None,
        }
    }

    /// The name `bilateral-control --mode` takes for it (`teleop`, `model1`, `model2`, `assist`,
    /// `hold`).
    pub fn arg(self) -> &'static str {
        match self {
            Self::SafeHold => "hold",
            Self::Teleoperation => "teleop",
            Self::AutonomousModel1 => "model1",
            Self::AutonomousModel2 => "model2",
            Self::Assist => "assist",
        }
    }

    /// The mode a `--mode` value names: [`ControlMode::arg`]'s names, or [`ControlMode::name`]'s.
    pub fn from_arg(value: &str) -> Option<Self> {
        [
            Self::SafeHold,
            Self::Teleoperation,
            Self::AutonomousModel1,
            Self::AutonomousModel2,
            Self::Assist,
        ]
        .into_iter()
        .find(|m| m.arg() == value || m.name() == value)
    }

    /// A short lower-case name for logs and tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::SafeHold => "safe-hold",
            Self::Teleoperation => "teleoperation",
            Self::AutonomousModel1 => "autonomous-model1",
            Self::AutonomousModel2 => "autonomous-model2",
            Self::Assist => "assist",
        }
    }
}

/// Everything the controller knows about one arm after a tick.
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
#[type_name("bilateral.ArmState.v1")]
pub struct ArmState {
    /// Measured joint angles (rad).
    pub angle: Joint3,
    /// Pseudo-derivative angular velocity (rad/s).
    pub velocity: Joint3,
    /// Reaction torque from the reaction force observer, gravity and friction removed; the
    /// torque the arm exerts on its surroundings (N·m).
    pub reaction_torque: Joint3,
    /// Torque reference of the bilateral law (eqs. 5/6), before disturbance compensation (N·m).
    pub torque_reference: Joint3,
    /// Motor torque sent: reference plus disturbance compensation, saturated (N·m).
    pub motor_torque: Joint3,
}

/// Bits of [`ControlState::flags`].
pub mod control_flags {
    /// An input of this tick was not finite; outputs were replaced by safe values.
    pub const NON_FINITE_INPUT: u32 = 1 << 0;
    /// A motor torque was clipped at its limit this tick.
    pub const SATURATED: u32 = 1 << 1;
    /// Autonomous mode without a fresh policy command of the right kind: holding.
    pub const POLICY_STALE: u32 = 1 << 2;
    /// The slave left the safety envelope in an autonomous mode (tip outside the configured
    /// box, or a joint faster than its bound): holding in safe hold until a mode is requested
    /// again. Set on every tick of that hold.
    pub const ENVELOPE_STOP: u32 = 1 << 3;
    /// Master and slave on two machines: nothing (new) from the other side within
    /// `control.remote.link_timeout_ms`; the slave holds its pose, the master floats.
    pub const LINK_LOST: u32 = 1 << 4;
    /// Assisted autonomy: the operator is correcting the policy (pushing against its pull
    /// beyond `control.assist.intervene_force_n`, until released), the tick belongs to a
    /// correction span.
    pub const OPERATOR_INTERVENED: u32 = 1 << 5;
}

/// The controller's full state after one tick: what the logger records and the policy reads.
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
#[type_name("bilateral.ControlState.v1")]
pub struct ControlState {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// `header.seq` of the device sample this state was computed from (count).
    pub sample_seq: u64,
    /// `header.seq` of the policy command used this tick, or `u64::MAX` if none (count).
    pub policy_seq: u64,
    /// [`ControlMode`] as its `u32` value.
    pub mode: u32,
    /// Bits of [`control_flags`] (bit set).
    pub flags: u32,
    /// Master arm.
    pub master: ArmState,
    /// Slave arm.
    pub slave: ArmState,
}

/// Which model produced a [`PolicyCommand`], as carried in `PolicyCommand::model_kind`.
pub mod model_kind {
    /// Model 1: `values[0..3]` are the slave torque reference (N·m); the rest are 0.
    pub const TORQUE_REFERENCE: u32 = 1;
    /// Model 2: `values` are master angle (rad), velocity (rad/s) and reaction torque (N·m).
    pub const MASTER_COMMAND: u32 = 2;
    /// Model 3: a chunk of model 2's commands a step ([`super::PolicyChunk`]).
    pub const CHUNKED_MASTER_COMMAND: u32 = 3;

    /// The kind of command a model of `kind` gives control: its own, model 2's for model 3
    /// (control blends its chunks into model 2's commands); `None` for an unknown kind.
    pub fn commands_of(kind: u32) -> Option<u32> {
        match kind {
            TORQUE_REFERENCE => Some(TORQUE_REFERENCE),
            MASTER_COMMAND | CHUNKED_MASTER_COMMAND => Some(MASTER_COMMAND),
            _ => None,
        }
    }
}

/// Commands a [`PolicyChunk`] holds at most.
pub const MAX_CHUNK_STEPS: usize = 32;

/// One step of a chunked policy (model 3): the next `len` master commands, `step_ticks` control
/// ticks apart, the first for control tick `first_tick`. Control blends every live chunk that
/// covers a tick into that tick's command (`control::chunk_blend`).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema, Pod, Zeroable,
)]
#[type_name("bilateral.PolicyChunk.v1")]
pub struct PolicyChunk {
    /// Sequence number (the policy's step), timestamp (when it stepped), schema version.
    pub header: FrameHeader,
    /// `header.seq` of the control state the policy read (its newest input) (count).
    pub state_seq: u64,
    /// `header.stamp_ns` of that control state (ns).
    pub state_stamp_ns: Nanos,
    /// The control tick (control state number) the first command is for (count).
    pub first_tick: u64,
    /// Control ticks between the commands (count, at least 1).
    pub step_ticks: u64,
    /// Monotonic time after which no command of the chunk may be used (ns).
    pub expiry_ns: Nanos,
    /// First 8 bytes of the model file's hash, as a little-endian integer (identity).
    pub model_hash: u64,
    /// One of [`model_kind`]: the model's ([`model_kind::CHUNKED_MASTER_COMMAND`]) (enumeration).
    pub model_kind: u32,
    /// Commands in use, 1 to [`MAX_CHUNK_STEPS`] (count).
    pub len: u32,
    /// The commands in order, each as model 2's `PolicyCommand::values`: master angle (rad),
    /// angular velocity (rad/s), reaction torque (N·m), three joints each; zeros past `len`.
    pub values: [[f64; 9]; MAX_CHUNK_STEPS],
}

impl Default for PolicyChunk {
    fn default() -> Self {
        Zeroable::zeroed()
    }
}

/// One output of the policy, denormalised to SI units.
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
#[type_name("bilateral.PolicyCommand.v2")]
pub struct PolicyCommand {
    /// Sequence number, timestamp (when the policy stepped), schema version.
    pub header: FrameHeader,
    /// `header.seq` of the control state the policy read (its newest input) (count).
    pub state_seq: u64,
    /// `header.stamp_ns` of that control state: its device sample's time (ns).
    pub state_stamp_ns: Nanos,
    /// The moment the command is for: `state_stamp_ns` plus the model's horizon (ns). Control
    /// applies it at the tick nearest this moment, and after it until a newer one falls due
    /// (`control::policy_schedule`).
    pub due_ns: Nanos,
    /// Monotonic time after which the command must not be used (ns).
    pub expiry_ns: Nanos,
    /// First 8 bytes of the model file's hash, as a little-endian integer (identity).
    pub model_hash: u64,
    /// One of [`model_kind`] (enumeration).
    pub model_kind: u32,
    /// Reserved, always 0.
    pub reserved: u32,
    /// Model 1: slave torque reference (N·m) then zeros. Model 2: master angle (rad),
    /// angular velocity (rad/s), reaction torque (N·m), three joints each.
    pub values: [f64; 9],
}

/// Ground truth of the simulator at one tick, which a real device cannot know: where the
/// pencil is, what touches it, and the true torques. Published by the simulated device only.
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
#[type_name("bilateral.SimTruth.v1")]
pub struct SimTruth {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// Slave pencil tip in the base frame: x forward, y left, z up (m).
    pub pencil_tip: [f64; 3],
    /// Master handle (gimbal point) in the base frame (m).
    pub master_tip: [f64; 3],
    /// Force of the world (paper, ruler, protractor) on the pencil tip (N).
    pub contact_force: [f64; 3],
    /// Force of the virtual operator's hand on the master (N).
    pub operator_force: [f64; 3],
    /// True master joint angles, unquantised (rad).
    pub master_angle: Joint3,
    /// True slave joint angles, unquantised (rad).
    pub slave_angle: Joint3,
    /// True external joint torque on the slave, from contact (N·m).
    pub slave_external_torque: Joint3,
    /// True external joint torque on the master, from the operator's hand (N·m).
    pub master_external_torque: Joint3,
    /// 1 while the pencil presses on the paper, else 0 (flag).
    pub pencil_on_paper: u32,
    /// 1 while the pencil touches the ruler or protractor edge, else 0 (flag).
    pub touching_edge: u32,
}

/// Which process a [`Health`] frame describes.
pub mod service_id {
    /// The device process.
    pub const DEVICE: u32 = 1;
    /// The control process.
    pub const CONTROL: u32 = 2;
    /// The inference process.
    pub const INFERENCE: u32 = 3;
    /// The logger process.
    pub const LOGGER: u32 = 4;
    /// The zenoh bridge process (`bilateral-bridge`).
    pub const BRIDGE: u32 = 5;
    /// The live viewer (`bilateral-view`).
    pub const VIEW: u32 = 6;
}

/// Order statistics of a timing quantity over a reporting window (ns).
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
#[type_name("bilateral.TimingStats.v1")]
pub struct TimingStats {
    /// Median (ns).
    pub median_ns: u64,
    /// 99th percentile (ns).
    pub p99_ns: u64,
    /// 99.9th percentile (ns).
    pub p999_ns: u64,
    /// Maximum (ns).
    pub max_ns: u64,
}

/// Periodic health report of one service (about 10 per second).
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
#[type_name("bilateral.Health.v1")]
pub struct Health {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// One of [`service_id`] (enumeration).
    pub service: u32,
    /// Service-specific state: for control, the [`ControlMode`]; for the device, its status bits.
    pub state: u32,
    /// Ticks or steps since start (count).
    pub ticks: u64,
    /// Ticks missed since start (count).
    pub missed_ticks: u64,
    /// Service-specific fault counter: stale commands, sequence gaps, rejected models (count).
    pub faults: u64,
    /// Loop period over the window.
    pub period: TimingStats,
    /// Compute time per tick over the window.
    pub compute: TimingStats,
    /// Lateness over the window: of each wake-up against its deadline (device), of each torque
    /// command against the sample it answers (control).
    pub lateness: TimingStats,
    /// Device only: from publishing a sample to receiving control's command for it.
    pub round_trip: TimingStats,
}

/// Parts of a loop's tick timed in [`LoopProfile::parts`], by service.
pub mod profile_part {
    /// Number of parts.
    pub const COUNT: usize = 5;
    /// The device's parts: reading the arms and publishing the sample to control, waking
    /// control, waiting for control's answer, applying the torque, publishing the sample and
    /// the ground truth for the observers and (every health period) health.
    pub const DEVICE: [&str; COUNT] = [
        "read and publish sample",
        "wake control",
        "wait for the command",
        "apply torque",
        "publish for observers",
    ];
    /// Control's parts: the controller step, publishing the torque command to the device,
    /// waking the device, publishing the command and the state for the observers and taking
    /// the newest policy command, publishing health.
    pub const CONTROL: [&str; COUNT] = [
        "controller step",
        "publish command",
        "wake device",
        "publish for observers",
        "publish health",
    ];
}

/// Bits of [`LoopProfile::realtime`]: what the process holds of its real-time set-up.
pub mod realtime_bits {
    /// The loop runs at SCHED_FIFO.
    pub const FIFO: u32 = 1 << 0;
    /// All memory is locked (mlockall).
    pub const MEMORY_LOCKED: u32 = 1 << 1;
    /// `/dev/cpu_dma_latency` is held at 0 (no deep C-states) while the process runs.
    pub const DMA_LATENCY: u32 = 1 << 2;
    /// The loop's stack was touched before the loop started (no page faults in it later).
    pub const STACK_PREFAULTED: u32 = 1 << 3;
    /// The loop is pinned to [`super::LoopProfile::cpu`].
    pub const PINNED: u32 = 1 << 4;
}

/// Values of [`LoopProfile::wait`].
pub mod wait_kind {
    /// Event wake-ups on every hop.
    pub const EVENT: u32 = 0;
    /// The time-triggered fast path: polling at the expected time, events as the fallback.
    pub const SPIN: u32 = 1;
}

/// How a real-time loop spends its ticks and how it is set up, published with its health by
/// the device and control (`bilateral status`, `bilateral bench ipc`).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("bilateral.LoopProfile.v1")]
pub struct LoopProfile {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// One of [`service_id`] (enumeration).
    pub service: u32,
    /// One of [`wait_kind`] (enumeration).
    pub wait: u32,
    /// Bits of [`realtime_bits`] (bit set).
    pub realtime: u32,
    /// SCHED_FIFO priority of the loop, 0 for normal scheduling (priority).
    pub priority: u32,
    /// CPU the loop is pinned to, -1 when not pinned (index).
    pub cpu: i32,
    /// Reserved, always 0.
    pub reserved: u32,
    /// Ticks whose input arrived on the fast path since start (count).
    pub fast_ticks: u64,
    /// Ticks whose input came through an event wake-up since start (count).
    pub event_ticks: u64,
    /// Time of each part of a tick over the window, in the order of [`profile_part`].
    pub parts: [TimingStats; profile_part::COUNT],
}

/// Values of [`EpisodeRequest::action`].
pub mod episode_action {
    /// Open a new episode file named by the request.
    pub const START: u32 = 1;
    /// Close the open episode.
    pub const STOP: u32 = 2;
}

/// An episode name the logger refuses (it becomes a file name in the episode directory).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("episode name {0:?} must be 1-64 characters of letters, digits, '-', '_' or '.', not starting with '.'")]
pub struct EpisodeNameError(pub String);

/// Asks the logger to start or stop an episode.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("bilateral.EpisodeRequest.v1")]
pub struct EpisodeRequest {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// One of [`episode_action`] (enumeration).
    pub action: u32,
    /// Reserved, always 0.
    pub reserved: u32,
    /// Device samples to record before the episode closes by itself; 0 records until STOP (count).
    pub ticks: u64,
    /// Episode name, UTF-8, zero-padded: the file is `NAME.mcap` (text).
    pub name: [u8; 64],
}

impl Default for EpisodeRequest {
    fn default() -> Self {
        Self {
            header: FrameHeader::default(),
            action: 0,
            reserved: 0,
            ticks: 0,
            name: [0; 64],
        }
    }
}

impl EpisodeRequest {
    /// A request to start episode `name` (at most 64 bytes of letters, digits, `-`, `_`, `.`)
    /// recording `ticks` device samples (0: until stopped).
    pub fn start(
        seq: u64,
        stamp_ns: Nanos,
        name: &str,
        ticks: u64,
    ) -> Result<Self, EpisodeNameError> {
        let ok = !name.is_empty()
            && name.len() <= 64
            && !name.starts_with('.')
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
        if !ok {
            return Err(EpisodeNameError(name.to_owned()));
        }
        let mut bytes = [0u8; 64];
        bytes[..name.len()].copy_from_slice(name.as_bytes());
        Ok(Self {
            header: FrameHeader::new(seq, stamp_ns),
            action: episode_action::START,
            ticks,
            name: bytes,
            ..Self::default()
        })
    }

    /// A request to stop the open episode.
    pub fn stop(seq: u64, stamp_ns: Nanos) -> Self {
        Self {
            header: FrameHeader::new(seq, stamp_ns),
            action: episode_action::STOP,
            ..Self::default()
        }
    }

    /// The episode name, if it is valid UTF-8.
    pub fn name(&self) -> Option<&str> {
        let end = self.name.iter().position(|b| *b == 0).unwrap_or(64);
        std::str::from_utf8(&self.name[..end]).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::size_of;

    #[test]
    fn frames_have_fixed_sizes_without_padding() {
        // Sizes are the sum of the fields: any implicit padding would change them.
        assert_eq!(size_of::<FrameHeader>(), 24);
        assert_eq!(size_of::<DeviceSample>(), 24 + 96 + 16 + 8);
        assert_eq!(size_of::<EpisodeRequest>(), 24 + 16 + 64);
        assert_eq!(size_of::<TorqueCommand>(), 24 + 8 + 48);
        assert_eq!(size_of::<RemoteArm>(), 24 + 8 + 72);
        assert_eq!(size_of::<ArmState>(), 5 * 24);
        assert_eq!(size_of::<ControlState>(), 24 + 16 + 8 + 2 * 120);
        assert_eq!(size_of::<PolicyCommand>(), 24 + 8 + 24 + 16 + 72);
        assert_eq!(size_of::<PolicyChunk>(), 24 + 6 * 8 + 8 + 32 * 72);
        assert_eq!(size_of::<SimTruth>(), 24 + 8 * 24 + 8);
        assert_eq!(size_of::<Health>(), 24 + 8 + 24 + 4 * 32);
        assert_eq!(size_of::<LoopProfile>(), 24 + 24 + 16 + 5 * 32);
    }

    #[test]
    fn episode_requests_carry_their_name() {
        let r = EpisodeRequest::start(1, 2, "demo_30deg-seed1", 10_000).unwrap();
        assert_eq!(r.name(), Some("demo_30deg-seed1"));
        assert_eq!((r.action, r.ticks), (episode_action::START, 10_000));
        assert!(EpisodeRequest::start(1, 2, "../etc/passwd", 0).is_err());
        assert!(EpisodeRequest::start(1, 2, "", 0).is_err());
        assert!(EpisodeRequest::start(1, 2, &"x".repeat(65), 0).is_err());
        assert_eq!(EpisodeRequest::stop(3, 4).action, episode_action::STOP);
    }

    #[test]
    #[allow(unsafe_code)] // `type_name` is an unsafe trait function; reading it is harmless.
    fn type_names_carry_the_schema_version() {
        // SAFETY: type_name only returns a string constant.
        let name = unsafe { <ControlState as ZeroCopySend>::type_name() };
        assert!(name.ends_with(&format!(".v{SCHEMA_VERSION}")), "{name}");
    }

    #[test]
    fn header_carries_the_schema_version() {
        let h = FrameHeader::new(7, 1_000);
        assert_eq!(
            (h.seq, h.stamp_ns, h.schema_version),
            (7, 1_000, SCHEMA_VERSION)
        );
    }

    #[test]
    fn control_mode_round_trips_through_u32() {
        for mode in [
            ControlMode::SafeHold,
            ControlMode::Teleoperation,
            ControlMode::AutonomousModel1,
            ControlMode::AutonomousModel2,
            ControlMode::Assist,
        ] {
            assert_eq!(ControlMode::from_u32(mode as u32), Some(mode));
            assert_eq!(ControlMode::from_arg(mode.arg()), Some(mode));
            assert_eq!(ControlMode::from_arg(mode.name()), Some(mode));
        }
        assert_eq!(ControlMode::from_u32(9), None);
        assert_eq!(ControlMode::from_arg("model4"), None);
    }
}
