//! The crate every process of the bilateral runtime links: SI units, the fixed-size frames the
//! processes exchange, the one TOML configuration, and the clock abstraction.
//!
//! It also holds what every *service* shares: the one place that opens iceoryx2 nodes and
//! topics ([`ipc`]), signal-owned shutdown ([`shutdown`]) and loop timing statistics
//! ([`timing`]). The cores (plant, controller, policy) use none of these: they take what they
//! need as arguments so they run in real time in the services and in virtual time in the harness.

pub mod arg_range;
pub mod bridge_frames;
pub mod clock;
pub mod config;
pub mod exit;
pub mod frames;
pub mod health_log;
pub mod health_state;
pub mod ipc;
pub mod kinematics;
pub mod loop_report;
pub mod model_frames;
pub mod process;
pub mod realtime;
pub mod service;
pub mod shm;
pub mod shutdown;
pub mod systemd;
pub mod timing;
pub mod units;
pub mod witness;

pub use config::{Config, ConfigError};
pub use frames::SCHEMA_VERSION;
pub use units::Joint3;
