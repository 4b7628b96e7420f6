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
}

impl Default for InferenceConfig {
    fn default() -> Self {
        Self {
            model: String::new(),
            onnxruntime_library: String::new(),
            expiry_s: 0.06,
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
        Ok(())
    }
}
