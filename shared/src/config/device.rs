//! `[device]`: the device process: command watchdog, the simulated operator's seed, and which
//! arms (`backend`, `[device.touch]`).

use super::check::{invalid, not_empty};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// The device process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceConfig {
    /// Ticks without a fresh torque command after which the device applies zero torque.
    pub command_timeout_ticks: u32,
    /// How far into each tick the device waits for control's command for this tick's sample
    /// before applying the newest it has (fraction of the period). A control silent for twice
    /// `command_timeout_ticks` is not waited for (one look per tick) until it answers again.
    pub command_wait_fraction: f64,
    /// Seed of the simulated operator's demonstration.
    pub seed: u64,
    /// Which arms: `simulator` (the default) or `touch` (two Geomagic Touch through OpenHaptics).
    pub backend: DeviceBackend,
    /// The Touch backend's library and device names.
    pub touch: TouchConfig,
}

impl Default for DeviceConfig {
    fn default() -> Self {
        Self {
            command_timeout_ticks: 3,
            command_wait_fraction: 0.7,
            seed: 1,
            backend: DeviceBackend::Simulator,
            touch: TouchConfig::default(),
        }
    }
}

/// Which arms the device process drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceBackend {
    /// The physics simulator of both arms and the slave's world.
    Simulator,
    /// Two Geomagic Touch arms through OpenHaptics' HD API.
    Touch,
}

/// Two Geomagic Touch arms through OpenHaptics' HD API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TouchConfig {
    /// The HD library, loaded at run time: a file name is looked up by the dynamic linker
    /// (`LD_LIBRARY_PATH`, /usr/lib), a path is used as it is.
    pub library: String,
    /// The master's device name, as Touch Setup shows it.
    pub master: String,
    /// The slave's device name.
    pub slave: String,
}

impl Default for TouchConfig {
    fn default() -> Self {
        Self {
            library: "libHD.so".into(),
            master: "Master".into(),
            slave: "Slave".into(),
        }
    }
}

impl DeviceConfig {
    /// Checks every value of `[device]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.command_timeout_ticks == 0 {
            return invalid(
                "device.command_timeout_ticks",
                "must be at least 1, got 0".into(),
            );
        }
        if !(self.command_wait_fraction > 0.0 && self.command_wait_fraction < 1.0) {
            return invalid(
                "device.command_wait_fraction",
                format!(
                    "must be between 0 and 1, got {}",
                    self.command_wait_fraction
                ),
            );
        }
        self.touch.validate()
    }
}

impl TouchConfig {
    /// Checks `[device.touch]`: every name set, master and slave different.
    pub fn validate(&self) -> Result<(), ConfigError> {
        not_empty("device.touch.library", &self.library)?;
        not_empty("device.touch.master", &self.master)?;
        not_empty("device.touch.slave", &self.slave)?;
        if self.master == self.slave {
            return invalid(
                "device.touch.slave",
                format!("must differ from device.touch.master ({:?})", self.master),
            );
        }
        Ok(())
    }
}
