//! The frames as protobuf messages (`proto/episode.proto`, compiled by `build.rs`): the
//! encoding episode files carry, the schema stored with them, and the conversions from and to
//! the shared-memory frames. Physical values are stored as 32-bit floats (the proto file says
//! why nothing that training or evaluation reads is lost); integers and times are exact.

use shared::frames::{
    ArmState, ControlState, DeviceSample, FrameHeader, Health, PolicyChunk, PolicyCommand,
    SimTruth, TimingStats, TorqueCommand, MAX_CHUNK_STEPS,
};
use shared::units::Joint3;

/// The generated protobuf types, package `bilateral.episode`.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod proto {
    include!(concat!(env!("OUT_DIR"), "/bilateral.episode.rs"));
}

/// The FileDescriptorSet of `proto/episode.proto`: the schema data of every protobuf channel.
pub const DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/episode_descriptor.bin"));

/// The protobuf package of the messages; a channel's schema name is `PACKAGE.Message`.
pub const PACKAGE: &str = "bilateral.episode";

/// Why a stored message is not a valid frame.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Not a protobuf message of the channel's type.
    #[error("{0}")]
    Protobuf(#[from] prost::DecodeError),
    /// Not a JSON frame (an episode written with `encoding = "json"`).
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// A field is missing or has the wrong number of values.
    #[error("field {field}: {reason}")]
    Field {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// A frame with a protobuf form.
pub trait ProtoFrame: Sized {
    /// The generated message type.
    type Message: prost::Message + Default;
    /// The message name in [`PACKAGE`].
    const NAME: &'static str;
    /// The message of this frame.
    fn to_message(&self) -> Self::Message;
    /// The frame of a message.
    fn from_message(m: Self::Message) -> Result<Self, DecodeError>;

    /// Appends the encoded frame to `buf`.
    fn encode_into(&self, buf: &mut Vec<u8>) {
        prost::Message::encode(&self.to_message(), buf).expect("a Vec grows as needed");
    }

    /// Decodes a frame.
    fn decode(data: &[u8]) -> Result<Self, DecodeError> {
        Self::from_message(<Self::Message as prost::Message>::decode(data)?)
    }
}

fn narrow(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

fn widen<const N: usize>(field: &'static str, v: &[f32]) -> Result<[f64; N], DecodeError> {
    if v.len() != N {
        return Err(DecodeError::Field {
            field,
            reason: format!("{} values, expected {N}", v.len()),
        });
    }
    Ok(std::array::from_fn(|i| f64::from(v[i])))
}

fn header_to(h: &FrameHeader) -> Option<proto::Header> {
    Some(proto::Header {
        seq: h.seq,
        stamp_ns: h.stamp_ns,
        schema_version: h.schema_version,
    })
}

fn header_from(h: Option<proto::Header>) -> Result<FrameHeader, DecodeError> {
    let h = required("header", h)?;
    Ok(FrameHeader {
        seq: h.seq,
        stamp_ns: h.stamp_ns,
        schema_version: h.schema_version,
        reserved: 0,
    })
}

fn required<T>(field: &'static str, v: Option<T>) -> Result<T, DecodeError> {
    v.ok_or(DecodeError::Field {
        field,
        reason: "missing".into(),
    })
}

fn stats_to(s: &TimingStats) -> Option<proto::TimingStats> {
    Some(proto::TimingStats {
        median_ns: s.median_ns,
        p99_ns: s.p99_ns,
        p999_ns: s.p999_ns,
        max_ns: s.max_ns,
    })
}

fn stats_from(s: Option<proto::TimingStats>) -> TimingStats {
    // An all-zero window is encoded as an empty message, which proto3 may leave out.
    let s = s.unwrap_or_default();
    TimingStats {
        median_ns: s.median_ns,
        p99_ns: s.p99_ns,
        p999_ns: s.p999_ns,
        max_ns: s.max_ns,
    }
}

fn arm_to(a: &ArmState) -> Option<proto::ArmState> {
    Some(proto::ArmState {
        angle: narrow(&a.angle),
        velocity: narrow(&a.velocity),
        reaction_torque: narrow(&a.reaction_torque),
        torque_reference: narrow(&a.torque_reference),
        motor_torque: narrow(&a.motor_torque),
    })
}

fn arm_from(field: &'static str, a: Option<proto::ArmState>) -> Result<ArmState, DecodeError> {
    let a = required(field, a)?;
    let j = |name: &'static str, v: &[f32]| -> Result<Joint3, DecodeError> { widen(name, v) };
    Ok(ArmState {
        angle: j("angle", &a.angle)?,
        velocity: j("velocity", &a.velocity)?,
        reaction_torque: j("reaction_torque", &a.reaction_torque)?,
        torque_reference: j("torque_reference", &a.torque_reference)?,
        motor_torque: j("motor_torque", &a.motor_torque)?,
    })
}

impl ProtoFrame for DeviceSample {
    type Message = proto::DeviceSample;
    const NAME: &'static str = "DeviceSample";
    fn to_message(&self) -> Self::Message {
        proto::DeviceSample {
            header: header_to(&self.header),
            master_angle: narrow(&self.master_angle),
            slave_angle: narrow(&self.slave_angle),
            applied_master_torque: narrow(&self.applied_master_torque),
            applied_slave_torque: narrow(&self.applied_slave_torque),
            wake_lateness_ns: self.wake_lateness_ns,
            round_trip_ns: self.round_trip_ns,
            status: self.status,
            command_age_ticks: self.command_age_ticks,
        }
    }
    fn from_message(m: Self::Message) -> Result<Self, DecodeError> {
        Ok(DeviceSample {
            header: header_from(m.header)?,
            master_angle: widen("master_angle", &m.master_angle)?,
            slave_angle: widen("slave_angle", &m.slave_angle)?,
            applied_master_torque: widen("applied_master_torque", &m.applied_master_torque)?,
            applied_slave_torque: widen("applied_slave_torque", &m.applied_slave_torque)?,
            wake_lateness_ns: m.wake_lateness_ns,
            round_trip_ns: m.round_trip_ns,
            status: m.status,
            command_age_ticks: m.command_age_ticks,
        })
    }
}

impl ProtoFrame for SimTruth {
    type Message = proto::SimTruth;
    const NAME: &'static str = "SimTruth";
    fn to_message(&self) -> Self::Message {
        proto::SimTruth {
            header: header_to(&self.header),
            pencil_tip: narrow(&self.pencil_tip),
            master_tip: narrow(&self.master_tip),
            contact_force: narrow(&self.contact_force),
            operator_force: narrow(&self.operator_force),
            master_angle: narrow(&self.master_angle),
            slave_angle: narrow(&self.slave_angle),
            slave_external_torque: narrow(&self.slave_external_torque),
            master_external_torque: narrow(&self.master_external_torque),
            pencil_on_paper: self.pencil_on_paper,
            touching_edge: self.touching_edge,
        }
    }
    fn from_message(m: Self::Message) -> Result<Self, DecodeError> {
        Ok(SimTruth {
            header: header_from(m.header)?,
            pencil_tip: widen("pencil_tip", &m.pencil_tip)?,
            master_tip: widen("master_tip", &m.master_tip)?,
            contact_force: widen("contact_force", &m.contact_force)?,
            operator_force: widen("operator_force", &m.operator_force)?,
            master_angle: widen("master_angle", &m.master_angle)?,
            slave_angle: widen("slave_angle", &m.slave_angle)?,
            slave_external_torque: widen("slave_external_torque", &m.slave_external_torque)?,
            master_external_torque: widen("master_external_torque", &m.master_external_torque)?,
            pencil_on_paper: m.pencil_on_paper,
            touching_edge: m.touching_edge,
        })
    }
}

impl ProtoFrame for TorqueCommand {
    type Message = proto::TorqueCommand;
    const NAME: &'static str = "TorqueCommand";
    fn to_message(&self) -> Self::Message {
        proto::TorqueCommand {
            header: header_to(&self.header),
            sample_seq: self.sample_seq,
            master_torque: narrow(&self.master_torque),
            slave_torque: narrow(&self.slave_torque),
        }
    }
    fn from_message(m: Self::Message) -> Result<Self, DecodeError> {
        Ok(TorqueCommand {
            header: header_from(m.header)?,
            sample_seq: m.sample_seq,
            master_torque: widen("master_torque", &m.master_torque)?,
            slave_torque: widen("slave_torque", &m.slave_torque)?,
        })
    }
}

impl ProtoFrame for ControlState {
    type Message = proto::ControlState;
    const NAME: &'static str = "ControlState";
    fn to_message(&self) -> Self::Message {
        proto::ControlState {
            header: header_to(&self.header),
            sample_seq: self.sample_seq,
            policy_seq: self.policy_seq,
            mode: self.mode,
            flags: self.flags,
            master: arm_to(&self.master),
            slave: arm_to(&self.slave),
        }
    }
    fn from_message(m: Self::Message) -> Result<Self, DecodeError> {
        Ok(ControlState {
            header: header_from(m.header)?,
            sample_seq: m.sample_seq,
            policy_seq: m.policy_seq,
            mode: m.mode,
            flags: m.flags,
            master: arm_from("master", m.master)?,
            slave: arm_from("slave", m.slave)?,
        })
    }
}

impl ProtoFrame for PolicyCommand {
    type Message = proto::PolicyCommand;
    const NAME: &'static str = "PolicyCommand";
    fn to_message(&self) -> Self::Message {
        proto::PolicyCommand {
            header: header_to(&self.header),
            state_seq: self.state_seq,
            state_stamp_ns: self.state_stamp_ns,
            due_ns: self.due_ns,
            expiry_ns: self.expiry_ns,
            model_hash: self.model_hash,
            model_kind: self.model_kind,
            values: narrow(&self.values),
        }
    }
    fn from_message(m: Self::Message) -> Result<Self, DecodeError> {
        Ok(PolicyCommand {
            header: header_from(m.header)?,
            state_seq: m.state_seq,
            state_stamp_ns: m.state_stamp_ns,
            due_ns: m.due_ns,
            expiry_ns: m.expiry_ns,
            model_hash: m.model_hash,
            model_kind: m.model_kind,
            reserved: 0,
            values: widen("values", &m.values)?,
        })
    }
}

/// Values of one command of a [`PolicyChunk`] (as [`PolicyCommand::values`]).
const CHUNK_ROW: usize = 9;

impl ProtoFrame for PolicyChunk {
    type Message = proto::PolicyChunk;
    const NAME: &'static str = "PolicyChunk";
    fn to_message(&self) -> Self::Message {
        proto::PolicyChunk {
            header: header_to(&self.header),
            state_seq: self.state_seq,
            state_stamp_ns: self.state_stamp_ns,
            first_tick: self.first_tick,
            step_ticks: self.step_ticks,
            expiry_ns: self.expiry_ns,
            model_hash: self.model_hash,
            model_kind: self.model_kind,
            len: self.len,
            values: narrow(self.values.as_flattened()),
        }
    }
    fn from_message(m: Self::Message) -> Result<Self, DecodeError> {
        let flat: [f64; MAX_CHUNK_STEPS * CHUNK_ROW] = widen("values", &m.values)?;
        Ok(PolicyChunk {
            header: header_from(m.header)?,
            state_seq: m.state_seq,
            state_stamp_ns: m.state_stamp_ns,
            first_tick: m.first_tick,
            step_ticks: m.step_ticks,
            expiry_ns: m.expiry_ns,
            model_hash: m.model_hash,
            model_kind: m.model_kind,
            len: m.len,
            values: std::array::from_fn(|r| std::array::from_fn(|c| flat[r * CHUNK_ROW + c])),
        })
    }
}

impl ProtoFrame for Health {
    type Message = proto::Health;
    const NAME: &'static str = "Health";
    fn to_message(&self) -> Self::Message {
        proto::Health {
            header: header_to(&self.header),
            service: self.service,
            state: self.state,
            ticks: self.ticks,
            missed_ticks: self.missed_ticks,
            faults: self.faults,
            period: stats_to(&self.period),
            compute: stats_to(&self.compute),
            lateness: stats_to(&self.lateness),
            round_trip: stats_to(&self.round_trip),
        }
    }
    fn from_message(m: Self::Message) -> Result<Self, DecodeError> {
        Ok(Health {
            header: header_from(m.header)?,
            service: m.service,
            state: m.state,
            ticks: m.ticks,
            missed_ticks: m.missed_ticks,
            faults: m.faults,
            period: stats_from(m.period),
            compute: stats_from(m.compute),
            lateness: stats_from(m.lateness),
            round_trip: stats_from(m.round_trip),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    fn sample() -> DeviceSample {
        DeviceSample {
            header: FrameHeader::new(7, 123_456_789_012),
            master_angle: [0.1, -1.0 / 3.0, 2.9],
            slave_angle: [1e-7, 0.5, -0.25],
            applied_master_torque: [0.0, 0.35, -0.2],
            applied_slave_torque: [0.01, -0.02, 0.03],
            wake_lateness_ns: 12_345,
            round_trip_ns: 67_890,
            status: 5,
            command_age_ticks: 2,
        }
    }

    #[test]
    fn integers_are_exact_and_floats_within_their_32_bit_rounding() {
        let s = sample();
        let mut buf = Vec::new();
        s.encode_into(&mut buf);
        let back = DeviceSample::decode(&buf).unwrap();
        assert_eq!(back.header, s.header);
        assert_eq!(
            (back.wake_lateness_ns, back.round_trip_ns, back.status),
            (12_345, 67_890, 5)
        );
        for (a, b) in s.master_angle.iter().zip(back.master_angle) {
            assert!((a - b).abs() <= a.abs() * 6e-8, "{a} -> {b}");
        }
        assert_eq!(back.applied_master_torque[0], 0.0);
        // A frame is a few times smaller than its JSON.
        let json = serde_json::to_vec(&s).unwrap();
        assert!(
            buf.len() * 3 < json.len(),
            "{} vs {}",
            buf.len(),
            json.len()
        );
    }

    /// A chunk of 5 commands whose values differ in every row and column, zeros past `len`.
    fn chunk() -> PolicyChunk {
        let mut c = PolicyChunk {
            header: FrameHeader::new(11, 987_654_321_000),
            state_seq: 4_321,
            state_stamp_ns: 987_600_000_000,
            first_tick: 4_330,
            step_ticks: 2,
            expiry_ns: 987_754_321_000,
            model_hash: 0xfedc_ba98_7654_3210,
            model_kind: shared::frames::model_kind::CHUNKED_MASTER_COMMAND,
            len: 5,
            ..PolicyChunk::default()
        };
        for (r, row) in c.values.iter_mut().take(5).enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (r as f64 + 1.0) * 0.1 + j as f64 / 3.0 - 1e-7 * (r * 9 + j) as f64;
            }
        }
        c
    }

    #[test]
    fn a_policy_chunk_keeps_its_rows_in_order_and_its_values_within_32_bit_rounding() {
        let c = chunk();
        let mut buf = Vec::new();
        c.encode_into(&mut buf);
        let back = PolicyChunk::decode(&buf).unwrap();
        let mut want = c;
        for v in want.values.as_flattened_mut() {
            *v = f64::from(*v as f32);
        }
        assert_eq!(back, want, "integers exact, values as PolicyCommand's");
        for (a, b) in c
            .values
            .as_flattened()
            .iter()
            .zip(back.values.as_flattened())
        {
            assert!((a - b).abs() <= a.abs() * 6e-8, "{a} -> {b}");
        }
        assert!(back.values[5..].iter().flatten().all(|&v| v == 0.0));
        // JSON keeps the 64-bit values exactly.
        let json = serde_json::to_vec(&c).unwrap();
        assert_eq!(serde_json::from_slice::<PolicyChunk>(&json).unwrap(), c);
        // A chunk short of values is refused.
        let mut m = c.to_message();
        m.values.truncate(5 * 9);
        let e = PolicyChunk::decode(&m.encode_to_vec()).unwrap_err();
        assert!(e.to_string().contains("values"), "{e}");
    }

    #[test]
    fn a_message_of_the_wrong_shape_is_refused_naming_the_field() {
        let mut m = sample().to_message();
        m.slave_angle.pop();
        let e = DeviceSample::decode(&m.encode_to_vec()).unwrap_err();
        assert!(e.to_string().contains("slave_angle"), "{e}");
        let mut m = sample().to_message();
        m.header = None;
        let e = DeviceSample::decode(&m.encode_to_vec()).unwrap_err();
        assert!(e.to_string().contains("header"), "{e}");
        assert!(DeviceSample::decode(&[0xff, 0xff, 0xff]).is_err());
    }

    #[test]
    fn the_schema_describes_every_recorded_message() {
        let fds = prost_types::FileDescriptorSet::decode(DESCRIPTOR_SET).unwrap();
        let file = &fds.file[0];
        assert_eq!(file.package.as_deref(), Some(PACKAGE));
        let names: Vec<_> = file
            .message_type
            .iter()
            .filter_map(|m| m.name.as_deref())
            .collect();
        for n in [
            DeviceSample::NAME,
            SimTruth::NAME,
            TorqueCommand::NAME,
            ControlState::NAME,
            PolicyCommand::NAME,
            Health::NAME,
            PolicyChunk::NAME,
        ] {
            assert!(names.contains(&n), "{n} not in {names:?}");
        }
    }
}
