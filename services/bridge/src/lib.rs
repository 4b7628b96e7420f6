//! The zenoh bridge (`bilateral-bridge`): forwards chosen iceoryx2 topics of this machine to
//! zenoh key expressions and zenoh samples back into iceoryx2, as the same fixed-size frames,
//! so the policy can run on another machine (README "Policy on a GPU host"). Policy commands
//! are judged in the receiving machine's clock by the control state they answer
//! ([`freshness`]), so no clock offset, delay or partition can make a stale one look fresh.
//! The two machines on one that the tests and benchmarks run it between are the lab crate's
//! (`lab::netlab`).

pub mod app;
pub mod freshness;
pub mod link;
pub mod service;
pub mod topics;
