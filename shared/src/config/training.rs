//! `[training]`: the data set (policy period, horizon, dropped start) and the LSTM's training.

use super::check::{at_least_one, invalid, non_negative, positive};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Data set and training of the policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainingConfig {
    /// Period at which the policy is stepped and the data sampled (s).
    pub policy_period_s: f64,
    /// How far ahead the targets are (s). The paper: 20 ms.
    pub horizon_s: f64,
    /// Start of each demonstration dropped as master/slave synchronisation (s). The paper: 5 s.
    pub drop_first_s: f64,
    /// Sample each input and target as its mean over one policy period (an anti-alias filter
    /// before going from 1 kHz to the policy rate) instead of its value at the period's tick.
    pub average_over_period: bool,
    /// Length of the random windows each step trains on (s). The paper: 2 s.
    pub window_s: f64,
    /// Windows per training step.
    pub batch: usize,
    /// Training steps.
    pub iterations: usize,
    /// Adam learning rate at the first step.
    pub learning_rate: f64,
    /// Learning rate at the last step; it decays linearly from `learning_rate`.
    pub learning_rate_final: f64,
    /// Units per LSTM layer. The paper: 100.
    pub hidden_size: usize,
    /// LSTM layers. The paper: 2.
    pub layers: usize,
    /// Models (1, 2) trained in standardised units: each input, and each output's learned term
    /// (model 2: its residual over the bilateral prior), by its training-set mean and standard
    /// deviation, the loss weighing each output by its own spread; folded into the exported
    /// weights, so the model file and its min-max normalisation are unchanged. Measured: it
    /// lets model 1 learn its small torque references; model 2 did worse in closed loop with it.
    pub standardize_models: Vec<u32>,
    /// Standard deviation of Gaussian noise added to every input the LSTM sees in training
    /// (standardised units if the model is standardised, else normalised units); 0: none. A
    /// regulariser against memorising the few demonstrations (the skip term sees the clean
    /// input); 0.1 did not help model 1 on the held-out demonstration.
    pub input_noise: f64,
    /// Seed of the initial weights and of the window draws.
    pub seed: u64,
    /// Episode held out for validation (file name without `.mcap`); empty: the last in name order.
    pub validation_episode: String,
    /// Whether the policy sees the slave's reaction torque (the paper's models do). `false`
    /// trains the position-only ablation: the slave's angle and velocity only, same network,
    /// data and steps (model 2's bilateral prior then has no torque to mirror: zero torque).
    pub force_inputs: bool,
    /// Training with corrections (`bilateral train --corrections`): how many demonstration
    /// steps one marked correction step counts as, in the draw of windows (1: every counting step
    /// alike, DAgger's plain aggregation). Corrections are rare beside the demonstrations.
    pub correction_weight: f64,
    /// Model 3 (`[training.chunked]`).
    pub chunked: super::ChunkedConfig,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            policy_period_s: 0.02,
            horizon_s: 0.02,
            drop_first_s: 5.0,
            average_over_period: true,
            window_s: 2.0,
            batch: 16,
            iterations: 2500,
            learning_rate: 1e-3,
            learning_rate_final: 3e-4,
            hidden_size: 100,
            layers: 2,
            standardize_models: vec![1],
            input_noise: 0.0,
            seed: 1,
            validation_episode: String::new(),
            force_inputs: true,
            correction_weight: 1.0,
            chunked: super::ChunkedConfig::default(),
        }
    }
}

impl TrainingConfig {
    /// Checks every value of `[training]`; the policy period and horizon must be whole numbers
    /// of the control period `control_period_s`. The error names the first bad key.
    pub fn validate(&self, control_period_s: f64) -> Result<(), ConfigError> {
        if !(self.correction_weight.is_finite()
            && (0.01..=1000.0).contains(&self.correction_weight))
        {
            return invalid(
                "training.correction_weight",
                format!("must be within 0.01..=1000, got {}", self.correction_weight),
            );
        }
        positive("training.policy_period_s", self.policy_period_s)?;
        positive("training.horizon_s", self.horizon_s)?;
        non_negative("training.drop_first_s", self.drop_first_s)?;
        positive("training.window_s", self.window_s)?;
        positive("training.learning_rate", self.learning_rate)?;
        positive("training.learning_rate_final", self.learning_rate_final)?;
        non_negative("training.input_noise", self.input_noise)?;
        if let Some(m) = self
            .standardize_models
            .iter()
            .find(|m| !(1..=2).contains(*m))
        {
            return invalid(
                "training.standardize_models",
                format!("{m} is not a model (1 or 2)"),
            );
        }
        at_least_one("training.batch", self.batch as u64)?;
        at_least_one("training.iterations", self.iterations as u64)?;
        at_least_one("training.hidden_size", self.hidden_size as u64)?;
        at_least_one("training.layers", self.layers as u64)?;
        self.chunked.validate(control_period_s)?;
        for (key, v) in [
            ("training.policy_period_s", self.policy_period_s),
            ("training.horizon_s", self.horizon_s),
        ] {
            let ticks = v / control_period_s;
            if (ticks - ticks.round()).abs() > 1e-9 {
                return invalid(
                    key,
                    format!(
                        "must be a whole number of control periods ({control_period_s} s), got {v}"
                    ),
                );
            }
        }
        Ok(())
    }
}
