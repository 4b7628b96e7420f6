//! The lab around the runtime, apart from the product (as iceoryx2 keeps its benchmarks and
//! examples apart from its library): the process-level fault matrix and seeded chaos with
//! their verdicts ([`faults`]), models made wrong or heavy on purpose from a good one
//! ([`fixtures`]), two machines on one for the tests and the benchmarks
//! ([`netlab`]: network namespaces, a delaying wire, clocks of their own) and the rigs of two
//! machines built on them ([`remote`]), and the benchmarks that need them ([`bench`]: inference
//! and model swaps, the bridge's command age, the viewer's cost). `bilateral faults`, `bilateral up --remote`, the
//! benchmarks and the process tests use it; the services and `rig` never do.

pub mod bench;
pub mod faults;
pub mod fixtures;
pub mod netlab;
pub mod remote;
