//! Running the service processes: the running system as data ([`topology`]), its one
//! lifecycle (start wave by wave with the readiness waits, watch and restart like the systemd
//! units, stop device first: [`supervisor`]), the processes themselves ([`process`]), the
//! restart policy ([`restart`]), the health topic seen from outside ([`health`]) and the model
//! client. The operator's CLI and the lab (the fault matrix, chaos, the two-machine rigs, the
//! benchmarks) are its users; it links only `shared`.

pub mod health;
pub mod model_client;
pub mod process;
pub mod restart;
pub mod supervisor;
pub mod topology;
