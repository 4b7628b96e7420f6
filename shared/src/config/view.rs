//! `[view]`: the live viewer (`bilateral-view`): where its Foxglove WebSocket server listens,
//! how many messages a second each topic is forwarded at, and how the 3D scene is drawn.

use super::check::{invalid, non_negative, positive};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Messages per second the viewer forwards of each topic; 0 forwards every frame. Frames are
/// thinned by their own stamps (at most one per `1/rate` s of the topic's time), so a rate
/// holds whatever the publisher's speed and however late the viewer polls.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewRates {
    /// `bilateral/device/sample`, published at 1 kHz (Hz).
    pub device_sample: f64,
    /// `bilateral/device/sim_truth`, 1 kHz (Hz).
    pub sim_truth: f64,
    /// `bilateral/control/torque_command`, 1 kHz (Hz).
    pub torque_command: f64,
    /// `bilateral/control/state`, 1 kHz (Hz).
    pub control_state: f64,
    /// `bilateral/inference/policy_command`, 50 Hz (Hz).
    pub policy_command: f64,
    /// `bilateral/health`, one frame per service per health period (Hz).
    pub health: f64,
    /// The 3D scene and the frame transforms (Hz).
    pub scene: f64,
}

impl Default for ViewRates {
    fn default() -> Self {
        Self {
            device_sample: 100.0,
            sim_truth: 100.0,
            torque_command: 100.0,
            control_state: 100.0,
            policy_command: 0.0,
            health: 0.0,
            scene: 30.0,
        }
    }
}

impl ViewRates {
    /// Every topic at its full rate (an export of a recorded episode); the scene as given.
    pub fn full(scene: f64) -> Self {
        Self {
            device_sample: 0.0,
            sim_truth: 0.0,
            torque_command: 0.0,
            control_state: 0.0,
            policy_command: 0.0,
            health: 0.0,
            scene,
        }
    }
}

/// The live viewer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewConfig {
    /// Address and port of the Foxglove WebSocket server, `IP:PORT`. The default serves this
    /// machine only; another address exposes the run to that network.
    pub address: String,
    /// How often the viewer takes the frames waiting in shared memory (s).
    pub poll_period_s: f64,
    /// Messages per second forwarded of each topic.
    pub rates_hz: ViewRates,
    /// Where the master's base is drawn, from the slave's (x, y, z) (m): the two arms side by
    /// side, the master to the slave's left.
    pub master_offset_m: [f64; 3],
    /// Most points of the pencil trace kept; the oldest go first (count).
    pub trace_points: usize,
    /// A trace point is added when the pencil has moved this far from the last one (m).
    pub trace_spacing_m: f64,
    /// Length of the reaction-force arrow per newton (m/N).
    pub force_arrow_m_per_n: f64,
}

impl Default for ViewConfig {
    fn default() -> Self {
        Self {
            address: "127.0.0.1:8765".into(),
            poll_period_s: 0.005,
            rates_hz: ViewRates::default(),
            master_offset_m: [0.0, 0.35, 0.0],
            trace_points: 20_000,
            trace_spacing_m: 0.0005,
            force_arrow_m_per_n: 0.02,
        }
    }
}

impl ViewConfig {
    /// The server's address.
    pub fn socket_address(&self) -> Result<std::net::SocketAddr, ConfigError> {
        self.address.parse().or_else(|e| {
            invalid(
                "view.address",
                format!("{:?} is not IP:PORT ({e})", self.address),
            )
        })
    }

    /// Checks every value of `[view]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.socket_address()?;
        positive("view.poll_period_s", self.poll_period_s)?;
        if self.poll_period_s > 0.1 {
            return invalid(
                "view.poll_period_s",
                format!(
                    "must be at most 0.1 s (a 1 kHz topic's buffer holds 0.25 s), got {}",
                    self.poll_period_s
                ),
            );
        }
        let r = &self.rates_hz;
        for (key, v) in [
            ("device_sample", r.device_sample),
            ("sim_truth", r.sim_truth),
            ("torque_command", r.torque_command),
            ("control_state", r.control_state),
            ("policy_command", r.policy_command),
            ("health", r.health),
        ] {
            non_negative(&format!("view.rates_hz.{key}"), v)?;
        }
        positive("view.rates_hz.scene", r.scene)?;
        for (i, v) in self.master_offset_m.iter().enumerate() {
            super::check::finite(&format!("view.master_offset_m[{i}]"), *v)?;
        }
        if self.trace_points < 2 {
            return invalid(
                "view.trace_points",
                format!("must be at least 2, got {}", self.trace_points),
            );
        }
        positive("view.trace_spacing_m", self.trace_spacing_m)?;
        positive("view.force_arrow_m_per_n", self.force_arrow_m_per_n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_serve_this_machine_only() {
        let v = ViewConfig::default();
        v.validate().unwrap();
        assert!(v.socket_address().unwrap().ip().is_loopback());
    }

    #[test]
    fn a_bad_address_or_rate_is_named() {
        let v = ViewConfig {
            address: "localhost".into(),
            ..ViewConfig::default()
        };
        assert!(v
            .validate()
            .unwrap_err()
            .to_string()
            .contains("view.address"));
        let mut v = ViewConfig::default();
        v.rates_hz.control_state = -1.0;
        let e = v.validate().unwrap_err().to_string();
        assert!(e.contains("view.rates_hz.control_state"), "{e}");
    }
}
