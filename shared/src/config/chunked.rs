//! `[training.chunked]`: model 3, the chunked master-command policy: its policy period, the
//! window of steps it reads and the chunk it writes, the transformer's size and its training.

use super::check::{at_least_one, invalid, positive};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Model 3's shape and training; the data set's dropped start, averaging and seed are
/// `[training]`'s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChunkedConfig {
    /// Period at which model 3 is stepped and its data sampled (s); 10 ms: ILBiT's 100 Hz.
    pub policy_period_s: f64,
    /// Policy steps of the slave's state the encoder reads (H), the newest last.
    pub window_steps: usize,
    /// Master commands per chunk (K), one policy period apart, the first one period ahead.
    pub chunk_steps: usize,
    /// Width of the encoder (d).
    pub width: usize,
    /// Attention heads; `width` must be a multiple of it.
    pub heads: usize,
    /// Encoder layers.
    pub layers: usize,
    /// Units of each feed-forward block.
    pub feed_forward: usize,
    /// Windows per training step.
    pub batch: usize,
    /// Training steps.
    pub iterations: usize,
    /// AdamW learning rate at the first step; it decays linearly to `learning_rate_final`.
    pub learning_rate: f64,
    /// Learning rate at the last step.
    pub learning_rate_final: f64,
}

impl Default for ChunkedConfig {
    fn default() -> Self {
        Self {
            policy_period_s: 0.01,
            window_steps: 20,
            chunk_steps: 10,
            width: 32,
            heads: 4,
            layers: 2,
            feed_forward: 64,
            batch: 32,
            iterations: 10000,
            learning_rate: 1e-3,
            learning_rate_final: 1e-4,
        }
    }
}

impl ChunkedConfig {
    /// Checks every value; the period must be a whole number of control periods.
    pub fn validate(&self, control_period_s: f64) -> Result<(), ConfigError> {
        positive("training.chunked.policy_period_s", self.policy_period_s)?;
        let ticks = self.policy_period_s / control_period_s;
        if (ticks - ticks.round()).abs() > 1e-9 {
            return invalid(
                "training.chunked.policy_period_s",
                format!(
                    "must be a whole number of control periods ({control_period_s} s), got {}",
                    self.policy_period_s
                ),
            );
        }
        for (key, v) in [
            ("training.chunked.window_steps", self.window_steps),
            ("training.chunked.chunk_steps", self.chunk_steps),
            ("training.chunked.width", self.width),
            ("training.chunked.heads", self.heads),
            ("training.chunked.layers", self.layers),
            ("training.chunked.feed_forward", self.feed_forward),
            ("training.chunked.batch", self.batch),
            ("training.chunked.iterations", self.iterations),
        ] {
            at_least_one(key, v as u64)?;
        }
        if !self.width.is_multiple_of(self.heads) {
            return invalid(
                "training.chunked.heads",
                format!(
                    "width {} is not a multiple of {} heads",
                    self.width, self.heads
                ),
            );
        }
        positive("training.chunked.learning_rate", self.learning_rate)?;
        positive(
            "training.chunked.learning_rate_final",
            self.learning_rate_final,
        )?;
        Ok(())
    }
}
