//! What the transport and loop benchmarks share outside the operator's CLI: the loop timing
//! they measure and the Unix-socket baseline loop (`bilateral bench ipc` drives them beside the
//! real processes); the harness's criterion benches are in `services/harness/benches`.

pub mod loop_timing;
pub mod socket_baseline;
