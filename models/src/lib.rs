//! The learning pipeline of the paper's Sections III and IV-B/C: the data set read from
//! episode files, training of the two LSTM policies, their export to ONNX, and (re-exported
//! from the lean `onnx_policy` crate) loading them through ONNX Runtime.

pub mod chunked;
pub mod dataset;
pub mod lerobot;
pub mod onnx;
pub mod pipeline;
pub mod plot;
pub mod policy;
pub mod scaling;
pub mod train;
pub mod train_chunked;

/// Loading and stepping exported policies through ONNX Runtime (the lean `onnx_policy` crate's,
/// which the inference process links without the trainer).
pub use onnx_policy::runtime;
