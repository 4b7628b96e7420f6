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
    /// locked; 0 asks for nothing. Refusal is reported, not fatal.
    pub realtime_priority: u8,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            prefix: "bilateral_".into(),
            health_period_s: 0.1,
            realtime_priority: 0,
        }
    }
}

impl RuntimeConfig {
    /// Checks every value of `[runtime]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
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
        Ok(())
    }
}
