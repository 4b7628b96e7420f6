//! The inference process's library. [`runner::PolicyRunner`] is the pure core (control states in,
//! expiring policy commands out); [`service`] is the process's loop around it (iceoryx2, the
//! policy period, health) and [`loader`] the thread that opens and checks models for run-time
//! swaps; [`eval`] runs the core against the simulator in virtual time.

pub mod app;
pub mod episode_trace;
pub mod eval;
pub mod figures;
pub mod loader;
pub mod runner;
pub mod service;

pub use runner::{PolicyRunner, StepError};
