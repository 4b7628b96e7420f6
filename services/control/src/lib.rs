//! The control process's library: the paper's controller as a pure step function per 1 ms tick.
//!
//! Per arm ([`arm_observer`]): a pseudo-derivative gives the angular velocity from the measured
//! angle, a disturbance observer estimates everything that is not the nominal inertia's
//! acceleration, and a reaction force observer estimates the torque the arm exerts on its
//! surroundings (gravity and friction removed). [`bilateral_law`] is the 4-channel law of the
//! paper's eqs. 5 and 6, built from position control J(Kp + Kv s) and force control Kf.
//! [`controller::Controller`] runs both arms in one of four modes and guarantees a finite,
//! saturated torque whatever its inputs. [`split_law`] splits the law between two machines, each
//! half beside its own arm, with delay compensation of the link by a
//! [`communication_disturbance_observer`]. [`policy_schedule`] decides which policy command a
//! tick uses: the one due at its moment, in every loop that runs a policy; [`chunk_blend`]
//! turns a chunked policy's overlapping chunks into one smooth command per tick; [`assist`]
//! renders a policy on the master for an operator to correct.

pub mod app;
pub mod arm_observer;
pub mod assist;
pub mod bilateral_law;
pub mod chunk_blend;
pub mod communication_disturbance_observer;
pub mod controller;
pub mod filters;
pub mod nominal_model;
pub mod observer_feed;
pub mod policy_schedule;
pub mod service;
pub mod split_law;

pub use controller::{Controller, Output};
pub use policy_schedule::PolicySchedule;
