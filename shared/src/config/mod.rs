//! The one TOML configuration of the runtime, one file per section: every key has a default;
//! the defaults of `[control]` and `[normalization]` are the paper's Tables I, II and III
//! (converted to SI), the rest describe the simulated lab (arms, paper, ruler, operator).
//!
//! Each section's struct lives in its own module and checks its own values (`validate`);
//! [`Config::validate`] calls them in turn. Every refusal names the key as a dotted path
//! (`control.kp`, `simulator.world.ruler_angle_deg`, `control.inertia_kg_m2[1]`), also when the
//! TOML itself is wrong: unknown keys (`deny_unknown_fields`) and wrong-typed values are
//! reported with the path serde was at ([`ConfigError::key`]).
//!
//! To add a key: put the field, its doc comment (with the unit) and its default in its
//! section's module, check it in that section's `validate`, and add it to
//! `tests/config/valid/defaults.toml` (a test compares that file with the defaults).

mod assist;
pub mod bridge;
mod check;
mod chunked;
mod control;
mod device;
mod envelope;
mod identify;
mod inference;
mod logger;
mod normalization;
mod operator;
mod remote_teleop;
mod runtime;
mod simulator;
mod training;
mod view;

pub use assist::AssistConfig;
pub use bridge::BridgeConfig;
pub use chunked::ChunkedConfig;
pub use control::{ArmNominal, ArmNominalConfig, ArmRole, ControlConfig};
pub use device::{DeviceBackend, DeviceConfig, TouchConfig};
pub use envelope::EnvelopeConfig;
pub use identify::IdentifyConfig;
pub use inference::InferenceConfig;
pub use logger::{EpisodeEncoding, LoggerConfig};
pub use normalization::{JointRange, Model1Ranges, Model2Ranges, NormalizationConfig};
pub use operator::OperatorConfig;
pub use remote_teleop::{DelayCompensation, RemoteTeleopConfig, TeleopSide};
pub use runtime::{RuntimeConfig, WaitStrategy};
pub use simulator::{EdgeKind, KinematicsConfig, PlantConfig, SimulatorConfig, WorldConfig};
pub use training::TrainingConfig;
pub use view::{ViewConfig, ViewRates};

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The text is not valid TOML for this schema: a syntax error, an unknown key, a value of
    /// the wrong type or shape.
    #[error("{}", parse_message(origin.as_deref(), key.as_deref(), *position, message))]
    Parse {
        /// The file, if the text came from one.
        origin: Option<String>,
        /// Dotted path of the offending key (`control.kp`, `control.kpp` for an unknown one);
        /// `None` for a syntax error, which only has a position.
        key: Option<String>,
        /// Line and column (from 1) where the parser stopped, if known.
        position: Option<(usize, usize)>,
        /// toml's and serde's reason, without the quoted line.
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("invalid config value `{key}`{}: {reason}", origin.as_deref().map(|o| format!(" in {o}")).unwrap_or_default())]
    Invalid {
        /// The file, if the text came from one.
        origin: Option<String>,
        /// Dotted path of the key, e.g. `control.kp` or `normalization.model1.angle_rad`.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl ConfigError {
    /// Dotted path of the key the error is about, if it is about one.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Io { .. } => None,
            ConfigError::Parse { key, .. } => key.as_deref(),
            ConfigError::Invalid { key, .. } => Some(key),
        }
    }

    fn with_origin(self, file: Option<&str>) -> Self {
        let file = file.map(str::to_owned);
        match self {
            ConfigError::Invalid { key, reason, .. } => ConfigError::Invalid {
                origin: file,
                key,
                reason,
            },
            ConfigError::Parse {
                key,
                position,
                message,
                ..
            } => ConfigError::Parse {
                origin: file,
                key,
                position,
                message,
            },
            other => other,
        }
    }
}

fn parse_message(
    origin: Option<&str>,
    key: Option<&str>,
    position: Option<(usize, usize)>,
    message: &str,
) -> String {
    let mut text = match key {
        Some(key) => format!("invalid config key `{key}`"),
        None => "invalid config".to_owned(),
    };
    if let Some(origin) = origin {
        text.push_str(&format!(" in {origin}"));
    }
    if let Some((line, column)) = position {
        text.push_str(&format!(" (line {line}, column {column})"));
    }
    text.push_str(": ");
    text.push_str(message.trim_end());
    text
}

/// Line and column (from 1) of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The controller: the paper's Table I.
    pub control: ControlConfig,
    /// Min-max normalisation ranges of the policies: the paper's Tables II and III.
    pub normalization: NormalizationConfig,
    /// The simulated device: both arms and the slave's world.
    pub simulator: SimulatorConfig,
    /// The virtual operator holding the master in the simulator.
    pub operator: OperatorConfig,
    /// Settings every process shares.
    pub runtime: RuntimeConfig,
    /// The device process.
    pub device: DeviceConfig,
    /// The logger process.
    pub logger: LoggerConfig,
    /// The inference process.
    pub inference: InferenceConfig,
    /// Data set and training of the policies (paper, Sec. III and IV-C).
    pub training: TrainingConfig,
    /// The zenoh bridge to another machine (`bilateral-bridge`).
    pub bridge: BridgeConfig,
    /// The live viewer (`bilateral-view`).
    pub view: ViewConfig,
    /// `bilateral identify`: the excitation that measures each arm's nominal model, and its
    /// envelope.
    pub identify: IdentifyConfig,
}

impl Config {
    /// Reads, parses and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, Some(&path.display().to_string()))
    }

    /// Parses and validates TOML text; `origin` names the file in errors.
    pub fn parse(text: &str, origin: Option<&str>) -> Result<Self, ConfigError> {
        let config: Config = serde_path_to_error::deserialize(toml::Deserializer::new(text))
            .map_err(|e| {
                let path = e.path().to_string();
                let key = (path != ".").then_some(path);
                let inner = e.into_inner();
                ConfigError::Parse {
                    origin: None,
                    key,
                    position: inner.span().map(|s| line_column(text, s.start)),
                    message: inner.message().to_owned(),
                }
            })
            .map_err(|e| e.with_origin(origin))?;
        config.validate().map_err(|e| e.with_origin(origin))?;
        Ok(config)
    }

    /// The configuration as TOML text (every key, with its value).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the config always serialises")
    }

    /// Checks every value against its allowed range, section by section; the error names the
    /// first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.control.validate()?;
        self.normalization.validate()?;
        self.simulator.validate()?;
        self.operator.validate()?;
        self.runtime.validate(self.control.period_s)?;
        self.device.validate()?;
        self.logger.validate()?;
        self.inference.validate()?;
        self.training.validate(self.control.period_s)?;
        self.bridge.validate()?;
        self.view.validate()?;
        self.identify.validate(self.control.period_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_tables() {
        let c = Config::default();
        assert_eq!(c.control.cutoff_rad_s, 40.0);
        assert_eq!(
            (c.control.kp, c.control.kv, c.control.kf),
            (100.0, 20.0, 1.0)
        );
        assert_eq!(c.control.inertia_kg_m2, [4.0e-3, 8.21e-3, 3.43e-3]);
        assert_eq!(c.control.gravity_nm, [0.0, 0.095, 0.095]);
        assert_eq!(
            c.normalization.model1.reaction_torque_nm.min,
            [-0.25, -0.6, -0.1]
        );
        assert_eq!(
            c.normalization.model2.reaction_torque_nm.max,
            [0.25, 0.6, 0.1]
        );
        c.validate().expect("defaults are valid");
    }

    #[test]
    fn empty_text_gives_the_defaults_and_round_trips() {
        let c = Config::parse("", None).unwrap();
        assert_eq!(c, Config::default());
        let again = Config::parse(&c.to_toml(), None).unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn a_partial_table_keeps_the_other_defaults() {
        let c = Config::parse("[control]\nkp = 150.0\n", None).unwrap();
        assert_eq!(c.control.kp, 150.0);
        assert_eq!(c.control.kv, 20.0);
    }

    #[test]
    fn each_arm_takes_its_own_table_and_the_shared_keys_otherwise() {
        let c = Config::parse(
            "[control]\ncoulomb_nm = [0.001, 0.002, 0.003]\n\n[control.slave]\ninertia_kg_m2 = [0.005, 0.009, 0.004]\n",
            None,
        )
        .unwrap();
        let (m, s) = (
            c.control.nominal(ArmRole::Master),
            c.control.nominal(ArmRole::Slave),
        );
        assert_eq!(m.inertia_kg_m2, c.control.inertia_kg_m2);
        assert_eq!(s.inertia_kg_m2, [0.005, 0.009, 0.004]);
        assert_eq!(s.coulomb_nm, [0.001, 0.002, 0.003]);
        assert_eq!(m.gravity_nm, s.gravity_nm);
        // Without the tables both arms are the shared model, and the text round-trips.
        let d = ControlConfig::default();
        assert_eq!(d.nominal(ArmRole::Master), d.nominal(ArmRole::Slave));
        assert!(!Config::default().to_toml().contains("[control.master]"));
        assert_eq!(Config::parse(&c.to_toml(), None).unwrap(), c);
    }

    fn refusal(text: &str) -> ConfigError {
        Config::parse(text, Some("lab.toml")).expect_err("accepted")
    }

    #[test]
    fn a_wrong_typed_value_names_its_dotted_key_and_position() {
        let e = refusal("[control]\nkv = 20.0\nkp = \"high\"\n");
        assert_eq!(e.key(), Some("control.kp"));
        let text = e.to_string();
        assert!(text.contains("`control.kp`"), "{text}");
        assert!(text.contains("lab.toml"), "{text}");
        assert!(text.contains("line 3, column 6"), "{text}");
        assert!(text.contains("expected f64"), "{text}");
    }

    #[test]
    fn parse_level_errors_name_nested_and_element_keys() {
        let cases = [
            (
                "[simulator.world]\nruler_angel_deg = 1.0\n",
                "simulator.world.ruler_angel_deg",
            ),
            ("[contorl]\n", "contorl"),
            (
                "[control]\ninertia_kg_m2 = [1.0, \"a\", 2.0]\n",
                "control.inertia_kg_m2[1]",
            ),
            (
                "[control]\ninertia_kg_m2 = [1.0, 2.0]\n",
                "control.inertia_kg_m2",
            ),
            ("[device]\nbackend = \"usb\"\n", "device.backend"),
            (
                "[runtime]\nrealtime_priority = -1\n",
                "runtime.realtime_priority",
            ),
            ("control = 3\n", "control"),
            (
                "[control.master]\ninertia = [1.0, 1.0, 1.0]\n",
                "control.master.inertia",
            ),
        ];
        for (text, key) in cases {
            assert_eq!(refusal(text).key(), Some(key), "{text}");
        }
    }

    #[test]
    fn a_syntax_error_gives_its_line() {
        let e = refusal("[control]\nkp = 1.0\n[simulator\n");
        assert_eq!(e.key(), None);
        assert!(e.to_string().contains("line 3"), "{e}");
    }

    #[test]
    fn each_section_names_its_own_key() {
        let cases = [
            ("[control]\nkp = 0.0\n", "control.kp"),
            (
                "[control.slave]\ninertia_kg_m2 = [1.0, 0.0, 1.0]\n",
                "control.slave.inertia_kg_m2[1]",
            ),
            (
                "[control]\ninertia_kg_m2 = [1.0, -1.0, 1.0]\n",
                "control.inertia_kg_m2[1]",
            ),
            (
                "[normalization.model2.angle_rad]\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 0.0, 1.0]\n",
                "normalization.model2.angle_rad",
            ),
            (
                "[simulator.slave]\nreach_mass_kg = -1.0\n",
                "simulator.slave.reach_mass_kg",
            ),
            (
                "[simulator.world]\nruler_pivot_m = [0.1, nan]\n",
                "simulator.world.ruler_pivot_m[1]",
            ),
            (
                "[operator]\nspeed_m_s = [0.02, 0.01]\n",
                "operator.speed_m_s",
            ),
            ("[runtime]\nprefix = \"a b\"\n", "runtime.prefix"),
            ("[device.touch]\nlibrary = \"\"\n", "device.touch.library"),
            ("[logger]\nzstd_level = 0\n", "logger.zstd_level"),
            ("[inference]\nexpiry_s = 2.0\n", "inference.expiry_s"),
            ("[training]\nhorizon_s = 0.0205\n", "training.horizon_s"),
        ];
        for (text, key) in cases {
            let e = refusal(text);
            assert_eq!(e.key(), Some(key), "{text}: {e}");
            assert!(e.to_string().contains("lab.toml"), "{e}");
        }
    }
}
