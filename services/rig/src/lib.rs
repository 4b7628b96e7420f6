//! Running the service processes as a bench: the launch plans and their start and stop, the
//! readiness wait, the supervisor that restarts like the systemd units, the model client, the
//! rig of two machines, and the fault matrix and seeded chaos runs that test all of it. The
//! operator's CLI (`up`, `record`, `faults`, `model`) and the process tests are its users.

pub mod bench;
pub mod faults;
pub mod health;
pub mod model_client;
pub mod process;
pub mod remote;
pub mod restart;
pub mod supervisor;
