//! The inference process's library. [`runner::PolicyRunner`] is the pure core (control states in,
//! expiring policy commands out); [`eval`] runs it against the simulator in virtual time.

pub mod eval;
pub mod runner;

pub use runner::{PolicyRunner, StepError};
