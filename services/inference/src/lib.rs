//! The inference process's library. [`runner::PolicyRunner`] is the pure core (control states in,
//! expiring policy commands out); [`service`] is the process's loop around it (iceoryx2, the
//! policy period, health) and [`loader`] the thread that opens and checks models for run-time
//! swaps. The virtual-time evaluation that drives the same core against the simulator is the
//! `bilateral-eval` crate, so this real-time process links neither the simulator nor the
//! trainer nor the plotting.

pub mod app;
pub mod loader;
pub mod runner;
pub mod service;

pub use runner::{PolicyRunner, StepError};
