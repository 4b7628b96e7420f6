//! `[runtime]`: what every process shares: the iceoryx2 prefix, the health period, real-time
//! priority.

use super::check::{invalid, positive};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Settings every process shares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// iceoryx2 `global.prefix` of every shared-memory file: deployments with different
    /// prefixes never see each other.
    pub prefix: String,
    /// Period of each service's health frame (s).
    pub health_period_s: f64,
    /// SCHED_FIFO priority the device and control processes ask for (1-99), with their memory
    /// locked, `/dev/cpu_dma_latency` held at 0 and their stacks prefaulted; 0 asks for
    /// nothing. Refusal is reported, not fatal.
    pub realtime_priority: u8,
    /// How device and control wait for each other on the sensor-to-actuation path: `event`
    /// (an iceoryx2 event wake-up on every hop) or `spin` (time-triggered: control sleeps to
    /// `spin_margin_s` before the device's next sample is due and polls for it, the device
    /// polls for the answer within its wait; events stay as the fallback). `spin` needs
    /// device and control pinned to two different CPUs.
    pub wait: WaitStrategy,
    /// With `wait = "spin"`: how long before the device's next deadline control wakes to
    /// poll for the sample (s).
    pub spin_margin_s: f64,
    /// CPU the device loop is pinned to (absent: not pinned).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device_cpu: Option<usize>,
    /// CPU the control loop is pinned to (absent: not pinned).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control_cpu: Option<usize>,
}

/// Values of `runtime.wait`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// An iceoryx2 event wake-up on every hop.
    Event,
    /// Time-triggered polling at the expected time, events as the fallback.
    Spin,
}

impl WaitStrategy {
    /// The value as written in the config (`event`, `spin`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Event => "event",
            Self::Spin => "spin",
        }
    }

    /// The value of [`crate::frames::LoopProfile::wait`] for this strategy.
    pub fn kind(self) -> u32 {
        match self {
            Self::Event => crate::frames::wait_kind::EVENT,
            Self::Spin => crate::frames::wait_kind::SPIN,
        }
    }
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            prefix: "bilateral_".into(),
            health_period_s: 0.1,
            realtime_priority: 0,
            wait: WaitStrategy::Event,
            spin_margin_s: 100e-6,
            device_cpu: None,
            control_cpu: None,
        }
    }
}

impl RuntimeConfig {
    /// Checks every value of `[runtime]` (`control_period_s` bounds the spin margin); the
    /// error names the first bad key.
    pub fn validate(&self, control_period_s: f64) -> Result<(), ConfigError> {
        let prefix_ok = !self.prefix.is_empty()
            && self.prefix.len() <= 64
            && self
                .prefix
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !prefix_ok {
            return invalid(
                "runtime.prefix",
                format!(
                    "must be 1-64 letters, digits, '_' or '-', got {:?}",
                    self.prefix
                ),
            );
        }
        positive("runtime.health_period_s", self.health_period_s)?;
        if self.realtime_priority > 99 {
            return invalid(
                "runtime.realtime_priority",
                format!("must be 0-99, got {}", self.realtime_priority),
            );
        }
        for (key, cpu) in [
            ("runtime.device_cpu", self.device_cpu),
            ("runtime.control_cpu", self.control_cpu),
        ] {
            if let Some(c) = cpu.filter(|c| *c >= 1024) {
                return invalid(key, format!("must be a CPU index below 1024, got {c}"));
            }
        }
        if self.wait == WaitStrategy::Spin {
            if !(self.spin_margin_s.is_finite()
                && self.spin_margin_s > 0.0
                && self.spin_margin_s < control_period_s)
            {
                return invalid(
                    "runtime.spin_margin_s",
                    format!(
                        "must be above 0 and below control.period_s ({control_period_s} s), got {}",
                        self.spin_margin_s
                    ),
                );
            }
            match (self.device_cpu, self.control_cpu) {
                (Some(d), Some(c)) if d != c => {}
                (d, c) => {
                    let name = |v: Option<usize>| v.map_or("none".into(), |v| v.to_string());
                    return invalid(
                        "runtime.device_cpu and runtime.control_cpu",
                        format!(
                            "must name two different CPUs with runtime.wait = \"spin\" (two polling loops on one CPU starve each other), got {} and {}",
                            name(d),
                            name(c)
                        ),
                    );
                }
            }
        }
        Ok(())
    }
}
