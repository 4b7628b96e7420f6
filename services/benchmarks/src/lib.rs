//! The benchmarks' drivers, outside the operator's CLI (which only parses and dispatches
//! `bilateral bench`): the transports side by side with a witness ([`ipc`], on the loop timing
//! and the Unix-socket baseline loop they share), a reader joining mid-run ([`join`]) and the
//! episode encodings ([`episode`]). The benchmarks that need the lab (inference, the bridge, the
//! viewer) are `lab::bench`'s; the harness's criterion benches are in `services/harness/benches`.

pub mod episode;
pub mod ipc;
pub mod join;
pub mod loop_timing;
pub mod socket_baseline;
