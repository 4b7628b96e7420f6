//! An exported policy as the runtime sees it, in one lean crate that the real-time inference
//! process and the trainer both link (the process links nothing of the trainer, the plotting or
//! the simulator): the policy metadata every model file carries ([`metadata`]), reading an ONNX
//! file's protobuf and telling a bad file from a truncated one ([`onnx`]), and loading and
//! stepping it through ONNX Runtime ([`runtime`]).

pub mod metadata;
pub mod onnx;
pub mod runtime;

pub use metadata::{names, InputMap, PolicyMetadata, Signal, METADATA_KEY};
pub use runtime::{check_file, FileCheck, OrtPolicy, RuntimeError};
