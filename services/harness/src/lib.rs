//! The in-process harness: the same simulator and controller cores the services run, composed
//! in one loop in virtual time. Deterministic for a seed (no thread, no wall clock inside the
//! loop) and as fast as the CPU allows. [`teleop::run`] performs one teleoperation
//! demonstration and [`metrics::Metrics`] measures it.

pub mod metrics;
pub mod teleop;

pub use metrics::Report;
pub use teleop::{run, Tick};
