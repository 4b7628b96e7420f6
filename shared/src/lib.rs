//! The crate every process of the bilateral runtime links: SI units, the fixed-size frames the
//! processes exchange, the one TOML configuration, and the clock abstraction.
//!
//! Nothing in here does I/O except [`config::Config::load`], and nothing reads a clock except
//! [`clock::MonotonicClock`]: the cores (plant, controller, policy) take what they need as
//! arguments so they can run in real time in the services and in virtual time in the harness.

pub mod clock;
pub mod config;
pub mod frames;
pub mod units;

pub use config::{Config, ConfigError};
pub use frames::SCHEMA_VERSION;
pub use units::Joint3;
