//! A service's state in words: the `state` word of each service's health frame read as a typed
//! value with `Display`. The services log their state through it, and whatever shows a running
//! system (`bilateral status`, `up`'s console, the supervisor's messages) prints it from here,
//! so that printing a state links only this crate, not the service crates (and their zenoh,
//! Foxglove or ONNX Runtime).

use crate::frames::{device_status, service_id, ControlMode, Health};
use std::fmt;

/// The values of the inference process's health state.
pub mod inference_state {
    /// Stepping the policy and publishing commands.
    pub const RUNNING: u32 = 1;
    /// No control state arrived in the last period: nothing published.
    pub const NO_INPUT: u32 = 2;
    /// The last step failed (input or output not finite, ONNX Runtime error).
    pub const STEP_FAILED: u32 = 3;
}

/// The values of the logger's health state.
pub mod logger_state {
    /// No episode open.
    pub const IDLE: u32 = 0;
    /// Recording an episode.
    pub const RECORDING: u32 = 1;
}

/// The name of an OpenHaptics HD error code (`hdGetError`'s `errorCode`), as the HD API's
/// headers spell it.
pub fn hd_error_name(code: u32) -> &'static str {
    match code {
        0x0000 => "HD_SUCCESS",
        0x0200 => "HD_WARM_MOTORS",
        0x0201 => "HD_EXCEEDED_MAX_FORCE",
        0x0202 => "HD_EXCEEDED_MAX_FORCE_IMPULSE",
        0x0203 => "HD_EXCEEDED_MAX_VELOCITY",
        0x0204 => "HD_FORCE_ERROR",
        0x0300 => "HD_DEVICE_FAULT",
        0x0301 => "HD_DEVICE_ALREADY_INITIATED",
        0x0302 => "HD_COMM_ERROR",
        0x0303 => "HD_COMM_CONFIG_ERROR",
        0x0304 => "HD_TIMER_ERROR",
        0x0400 => "HD_ILLEGAL_BEGIN",
        0x0401 => "HD_ILLEGAL_END",
        0x0402 => "HD_FRAME_ERROR",
        0x0500 => "HD_INVALID_PRIORITY",
        0x0501 => "HD_SCHEDULER_FULL",
        0x0600 => "HD_INVALID_LICENSE",
        _ => "HD error",
    }
}

/// The device's health state: the [`device_status`] bits in the low half, the backend's error
/// code (an HD error on the Touch) in the high half.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceStatus(pub u32);

impl DeviceStatus {
    /// The state in words, for the service skeleton's health log.
    pub fn describe(state: u32) -> String {
        Self(state).to_string()
    }

    /// The backend's error code, if it reported one.
    pub fn fault_code(self) -> Option<u32> {
        Some(self.0 >> 16).filter(|&c| c != 0)
    }
}

impl fmt::Display for DeviceStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut words: Vec<String> = Vec::new();
        if self.0 & device_status::TORQUE_APPLIED != 0 {
            words.push("applying commands".into());
        }
        if self.0 & device_status::COMMAND_STALE != 0 {
            words.push("no fresh command: zero torque".into());
        }
        if self.0 & device_status::DEVICE_ERROR != 0 {
            words.push("device error".into());
        }
        if let Some(code) = self.fault_code() {
            words.push(format!("{} (0x{code:04x})", hd_error_name(code)));
        }
        if words.is_empty() {
            words.push("idle".into());
        }
        f.pad(&words.join(", "))
    }
}

/// The inference process's health state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InferenceState {
    /// Stepping the policy and publishing commands.
    Running,
    /// No control state arrived in the last period.
    NoInput,
    /// The last step failed.
    StepFailed,
    /// A value this build does not know.
    Unknown(u32),
}

impl InferenceState {
    /// The state of a health word.
    pub fn of(state: u32) -> Self {
        match state {
            inference_state::RUNNING => Self::Running,
            inference_state::NO_INPUT => Self::NoInput,
            inference_state::STEP_FAILED => Self::StepFailed,
            other => Self::Unknown(other),
        }
    }

    /// The state in words, for the service skeleton's health log.
    pub fn describe(state: u32) -> String {
        Self::of(state).to_string()
    }
}

impl fmt::Display for InferenceState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Running => f.pad("running"),
            Self::NoInput => f.pad("no control states"),
            Self::StepFailed => f.pad("policy step failed"),
            Self::Unknown(v) => f.pad(&format!("unknown state {v}")),
        }
    }
}

/// The logger's health state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoggerState {
    /// No episode open.
    Idle,
    /// Recording an episode.
    Recording,
}

impl LoggerState {
    /// The state of a health word (anything but [`logger_state::RECORDING`] is idle).
    pub fn of(state: u32) -> Self {
        if state == logger_state::RECORDING {
            Self::Recording
        } else {
            Self::Idle
        }
    }

    /// The state in words, for the service skeleton's health log.
    pub fn describe(state: u32) -> String {
        Self::of(state).to_string()
    }
}

impl fmt::Display for LoggerState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            Self::Idle => "idle (no episode open)",
            Self::Recording => "recording an episode",
        })
    }
}

/// How many of something a service is connected to (the bridge's peers, the viewer's clients),
/// in words: "no peer", "1 peer", "3 peers".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Connections {
    /// How many.
    pub count: u32,
    /// What one is called ("peer", "client").
    pub noun: &'static str,
}

impl fmt::Display for Connections {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(&match self.count {
            0 => format!("no {}", self.noun),
            1 => format!("1 {}", self.noun),
            n => format!("{n} {}s", self.noun),
        })
    }
}

/// The bridge's state in words (its health word is the number of peers it hears).
pub fn describe_bridge(state: u32) -> String {
    ServiceState::of(service_id::BRIDGE, state).to_string()
}

/// The viewer's state in words (its health word is the number of Foxglove clients).
pub fn describe_view(state: u32) -> String {
    ServiceState::of(service_id::VIEW, state).to_string()
}

/// Any service's state, read from its health frame's service id and state word.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceState {
    /// The device.
    Device(DeviceStatus),
    /// Control: its mode (`None`: a value this build does not know).
    Control(Option<ControlMode>),
    /// The logger.
    Logger(LoggerState),
    /// The inference process.
    Inference(InferenceState),
    /// The bridge: its peers.
    Bridge(Connections),
    /// The viewer: its clients.
    View(Connections),
    /// A service id this build does not know, with its state word.
    Unknown {
        /// The service id.
        service: u32,
        /// The state word.
        state: u32,
    },
}

impl ServiceState {
    /// The state of service `service` whose health word is `state`.
    pub fn of(service: u32, state: u32) -> Self {
        match service {
            service_id::DEVICE => Self::Device(DeviceStatus(state)),
            service_id::CONTROL => Self::Control(ControlMode::from_u32(state)),
            service_id::LOGGER => Self::Logger(LoggerState::of(state)),
            service_id::INFERENCE => Self::Inference(InferenceState::of(state)),
            service_id::BRIDGE => Self::Bridge(Connections {
                count: state,
                noun: "peer",
            }),
            service_id::VIEW => Self::View(Connections {
                count: state,
                noun: "client",
            }),
            _ => Self::Unknown { service, state },
        }
    }

    /// The state a health frame reports.
    pub fn of_health(h: &Health) -> Self {
        Self::of(h.service, h.state)
    }
}

impl fmt::Display for ServiceState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Device(s) => s.fmt(f),
            Self::Control(Some(m)) => f.pad(m.name()),
            Self::Control(None) => f.pad("?"),
            Self::Logger(s) => s.fmt(f),
            Self::Inference(s) => s.fmt(f),
            Self::Bridge(c) | Self::View(c) => c.fmt(f),
            Self::Unknown { state, .. } => f.pad(&state.to_string()),
        }
    }
}

/// The short name of a service id, as `bilateral status` prints it ("device", "control", ...).
pub fn service_name(id: u32) -> &'static str {
    match id {
        service_id::DEVICE => "device",
        service_id::CONTROL => "control",
        service_id::INFERENCE => "inference",
        service_id::LOGGER => "logger",
        service_id::BRIDGE => "bridge",
        service_id::VIEW => "view",
        _ => "unknown",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_devices_bits_and_its_backends_error_are_named() {
        assert_eq!(DeviceStatus(0).to_string(), "idle");
        assert_eq!(
            DeviceStatus(device_status::TORQUE_APPLIED).to_string(),
            "applying commands"
        );
        let s = DeviceStatus(
            device_status::COMMAND_STALE | device_status::DEVICE_ERROR | (0x0302 << 16),
        );
        assert_eq!(
            s.to_string(),
            "no fresh command: zero torque, device error, HD_COMM_ERROR (0x0302)"
        );
        assert_eq!(s.fault_code(), Some(0x0302));
        assert_eq!(DeviceStatus(0x1234 << 16).to_string(), "HD error (0x1234)");
    }

    #[test]
    fn every_service_id_reads_its_own_state_and_an_unknown_one_prints_the_word() {
        let words = |service, state| ServiceState::of(service, state).to_string();
        assert_eq!(words(service_id::CONTROL, 3), "autonomous-model2");
        assert_eq!(words(service_id::CONTROL, 99), "?");
        assert_eq!(words(service_id::LOGGER, 1), "recording an episode");
        assert_eq!(words(service_id::LOGGER, 0), "idle (no episode open)");
        assert_eq!(words(service_id::INFERENCE, 3), "policy step failed");
        assert_eq!(words(service_id::INFERENCE, 7), "unknown state 7");
        assert_eq!(words(service_id::BRIDGE, 0), "no peer");
        assert_eq!(words(service_id::BRIDGE, 1), "1 peer");
        assert_eq!(words(service_id::VIEW, 2), "2 clients");
        assert_eq!(words(77, 5), "5");
        assert_eq!(service_name(service_id::VIEW), "view");
        // Widths pad, as `bilateral status`'s table needs.
        assert_eq!(
            format!("{:<8}|", ServiceState::of(service_id::BRIDGE, 1)),
            "1 peer  |"
        );
        assert_eq!(service_name(77), "unknown");
    }
}
