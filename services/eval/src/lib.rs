//! The evaluation of trained policies, apart from the real-time processes: [`trial`] runs
//! autonomous trials in virtual time (the simulator, the controller and the inference process's
//! own [`inference::PolicyRunner`] stepped together, the policy's latency emulated) under the
//! named [`conditions`], with the baselines (open-loop replay, hold); [`suite`] runs several
//! policies over the same trials and summarises them per policy over its training seeds;
//! [`episode_trace`] turns a run recorded by the logger into the same outcome, [`parity`] sets
//! a trial's virtual-time outcome beside the same trial run through the real processes, and
//! [`figures`] draws them; [`assist`] runs correction rounds (assisted runs with the virtual
//! corrector, written as correction episodes). The `bilateral eval` command and `bilateral up --autonomous` use it; the
//! `bilateral-inference` process does not link it.

pub mod assist;
pub mod conditions;
pub mod episode_trace;
pub mod figures;
pub mod parity;
pub mod suite;
pub mod trial;
