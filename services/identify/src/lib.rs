//! Identification of each Touch arm's nominal model, the parameters the controller's
//! observers, gravity and friction compensation rest on (`[control.master]`,
//! `[control.slave]`): inertia, viscous and Coulomb friction, gravity, per joint.
//!
//! - [`plan`]: the excitation's trajectory, planned and checked against the envelope and the
//!   torque budget before anything moves;
//! - [`excitation`]: the excitation as a step function per device sample: tracking, the
//!   envelope's checks, the stop and the release; it gives the torques and the row to record;
//! - [`fit`]: the least-squares fit of the controller's model over a recorded run, with
//!   standard errors;
//! - [`verify`]: the observers replayed over a free-air run with two nominal models;
//! - [`sim`]: runs on the in-process simulator in virtual time, arms drawn from a seed, and
//!   the simulator's truth in the controller's terms;
//! - [`study`]: seeded simulated arms identified and compared with their truth, and
//!   teleoperation with the nominal and the identified models;
//! - [`live`]: the excitation in a real-time loop of its own against the device process;
//! - [`report`]: the table beside the current config and the TOML fragment `bilateral up`
//!   reads.
//!
//! The cores (`plan`, `excitation`, `fit`, `verify`) have no clock and no I/O.

pub mod excitation;
pub mod fit;
pub mod live;
pub mod plan;
pub mod report;
pub mod sim;
pub mod study;
pub mod verify;
