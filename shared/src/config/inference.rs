//! `[inference]`: the inference process: the starting model, the ONNX Runtime library, how long
//! a policy command stays usable.

use super::check::invalid;
use super::ConfigError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The inference process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InferenceConfig {
    /// ONNX policy loaded at start; empty: none until `bilateral model load` (relative paths
    /// are taken from the working directory).
    pub model: String,
    /// ONNX Runtime shared library; empty: `$BILATERAL_ONNXRUNTIME`, else the copy
    /// `deploy/fetch-onnxruntime.sh` fetched into `target/onnxruntime/`.
    pub onnxruntime_library: String,
    /// Time after its step at which a policy command expires and control stops using it (s).
    /// Three policy periods by default: one late step is bridged, a stalled process is not.
    pub expiry_s: f64,
    /// How long after its input a chunked policy's (model 3's) chunk starts to count (s): rows
    /// for earlier moments are dropped. The evaluation delivers every policy step 20 ms after
    /// its input (`eval::conditions`), so at 20 ms the processes, whose chunks arrive within a
    /// millisecond, blend each chunk from the moment the evaluation's does.
    pub chunk_start_s: f64,
}

impl Default for InferenceConfig {
    fn default() -> Self {
        Self {
            model: String::new(),
            onnxruntime_library: String::new(),
            expiry_s: 0.06,
            chunk_start_s: 0.02,
        }
    }
}

impl InferenceConfig {
    /// The configured ONNX Runtime library, if one is set.
    pub fn library(&self) -> Option<&Path> {
        (!self.onnxruntime_library.is_empty()).then(|| Path::new(&self.onnxruntime_library))
    }
}

impl InferenceConfig {
    /// Checks every value of `[inference]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.expiry_s.is_finite() && self.expiry_s > 0.0 && self.expiry_s <= 1.0) {
            return invalid(
                "inference.expiry_s",
                format!("must be above 0 and at most 1 s, got {}", self.expiry_s),
            );
        }
        if !(self.chunk_start_s.is_finite()
            && self.chunk_start_s >= 0.0
            && self.chunk_start_s < self.expiry_s)
        {
            return invalid(
                "inference.chunk_start_s",
                format!(
                    "must be at least 0 and below inference.expiry_s ({} s), got {}",
                    self.expiry_s, self.chunk_start_s
                ),
            );
        }
        Ok(())
    }
}
