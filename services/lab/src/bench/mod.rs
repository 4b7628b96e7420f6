//! The benchmarks that need the lab (`bilateral bench inference`, `bench remote`, `bench view`):
//! models made on purpose, the two-machine rigs, the viewer's client. Their arguments are
//! `clap` structs the operator's CLI dispatches to.

pub mod inference;
pub mod remote;
pub mod view;
