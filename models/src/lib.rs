//! The learning pipeline of the paper's Sections III and IV-B/C: the data set read from
//! episode files, training of the two LSTM policies, their export to ONNX, and loading them
//! through ONNX Runtime.

pub mod dataset;
pub mod fixtures;
pub mod onnx;
pub mod pipeline;
pub mod plot;
pub mod policy;
pub mod runtime;
pub mod scaling;
pub mod train;
