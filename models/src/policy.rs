//! The policy network as plain data: two LSTM layers and a linear layer, with PyTorch's (and
//! candle's) weight layout, and a reference forward pass that steps it one sample at a time
//! with carried state. The trainer produces these weights, the ONNX exporter writes them, and
//! tests compare ONNX Runtime's output with [`PolicyState::step`].
//!
//! Layout per LSTM layer k (gate order i, f, g, o; row-major):
//! `w_ih` [4H, in_k], `w_hh` [4H, H], `b_ih` [4H], `b_hh` [4H]; linear `w` [out, H], `b` [out].
//! The network works in normalised units (min-max over the ranges in [`PolicyMetadata`]).

use serde::{Deserialize, Serialize};

pub use onnx_policy::metadata::{
    kind_outputs, metadata_version_for, names, ChunkShape, PolicyMetadata, Signal,
    CHUNKED_METADATA_VERSION, METADATA_KEY, METADATA_VERSION,
};

/// Weights of one LSTM layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LstmLayer {
    /// Input weights, [4H, input] row-major, gates i, f, g, o.
    pub w_ih: Vec<f32>,
    /// Recurrent weights, [4H, H] row-major.
    pub w_hh: Vec<f32>,
    /// Input bias, [4H].
    pub b_ih: Vec<f32>,
    /// Recurrent bias, [4H].
    pub b_hh: Vec<f32>,
}

/// The whole network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyWeights {
    /// Inputs per step (9: slave angle, velocity, reaction torque).
    pub input_size: usize,
    /// Units per LSTM layer (100).
    pub hidden_size: usize,
    /// The LSTM layers, first to last (2).
    pub layers: Vec<LstmLayer>,
    /// Linear weights, [output, H] row-major.
    pub linear_w: Vec<f32>,
    /// Linear bias, [output].
    pub linear_b: Vec<f32>,
    /// Outputs per step (3 for model 1, 9 for model 2).
    pub output_size: usize,
    /// A fixed (not trained) linear map from the input to the output, added to the linear
    /// layer's output: model 2's prior from the bilateral law (master = slave in position,
    /// master = -slave in reaction torque), so the network learns only the deviation from it.
    #[serde(default)]
    pub skip: Option<Skip>,
}

/// `y += weight x + bias`, in normalised units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skip {
    /// [output, input] row-major.
    pub weight: Vec<f32>,
    /// [output].
    pub bias: Vec<f32>,
}

impl Skip {
    /// Model 2's prior: each master output equals the slave input of the same quantity, the
    /// reaction torque with the opposite sign (the paper's eqs. 3 and 4), expressed between the
    /// input's and the output's normalisation ranges; an output whose quantity is not among the
    /// inputs (the position-only ablation's torques) gets zero. `None` unless the outputs are
    /// the master's 9 (model 2).
    pub fn bilateral_prior(inputs: &[Signal], outputs: &[Signal]) -> Option<Skip> {
        if outputs.len() != 9 || !outputs.iter().all(|o| o.name.starts_with("master.")) {
            return None;
        }
        let n = inputs.len();
        let quantity = |name: &str| name.split_once('.').map(|(_, q)| q.to_owned());
        let mut weight = vec![0.0f32; 9 * n];
        let mut bias = vec![0.0f32; 9];
        for (o, out) in outputs.iter().enumerate() {
            let Some(i) = inputs
                .iter()
                .position(|s| quantity(&s.name) == quantity(&out.name))
            else {
                // Not observed (the position-only ablation's torques): zero.
                bias[o] = out.normalise(0.0) as f32;
                continue;
            };
            let inp = &inputs[i];
            let sign = if out.name.contains("reaction_torque") {
                -1.0
            } else {
                1.0
            };
            let (ri, ro) = (inp.max - inp.min, out.max - out.min);
            // out_n = (sign * (min_i + x_n ri) - min_o) / ro
            weight[o * n + i] = (sign * ri / ro) as f32;
            bias[o] = ((sign * inp.min - out.min) / ro) as f32;
        }
        Some(Skip { weight, bias })
    }

    /// `weight x + bias`, the term added to the network's output.
    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        let n = x.len();
        self.bias
            .iter()
            .enumerate()
            .map(|(o, b)| {
                b + self.weight[o * n..(o + 1) * n]
                    .iter()
                    .zip(x)
                    .map(|(w, v)| w * v)
                    .sum::<f32>()
            })
            .collect()
    }
}

/// Carried state of the network: h and c per layer.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyState {
    /// Hidden state per layer, [layers][H].
    pub h: Vec<Vec<f32>>,
    /// Cell state per layer, [layers][H].
    pub c: Vec<Vec<f32>>,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl PolicyState {
    /// Zero state for `w`.
    pub fn zeros(w: &PolicyWeights) -> Self {
        Self {
            h: vec![vec![0.0; w.hidden_size]; w.layers.len()],
            c: vec![vec![0.0; w.hidden_size]; w.layers.len()],
        }
    }

    /// One step of the network on normalised input `x`; returns the normalised output and
    /// updates the state. The reference the trainer's and ONNX Runtime's outputs are checked
    /// against (PyTorch's LSTM equations).
    pub fn step(&mut self, w: &PolicyWeights, x: &[f32]) -> Vec<f32> {
        let hsz = w.hidden_size;
        let mut input: Vec<f32> = x.to_vec();
        for (k, layer) in w.layers.iter().enumerate() {
            let n_in = input.len();
            let mut gates = vec![0.0f32; 4 * hsz];
            for r in 0..4 * hsz {
                let mut acc = layer.b_ih[r] + layer.b_hh[r];
                let wi = &layer.w_ih[r * n_in..(r + 1) * n_in];
                for (a, b) in wi.iter().zip(&input) {
                    acc += a * b;
                }
                let wh = &layer.w_hh[r * hsz..(r + 1) * hsz];
                for (a, b) in wh.iter().zip(&self.h[k]) {
                    acc += a * b;
                }
                gates[r] = acc;
            }
            for j in 0..hsz {
                let i = sigmoid(gates[j]);
                let f = sigmoid(gates[hsz + j]);
                let g = gates[2 * hsz + j].tanh();
                let o = sigmoid(gates[3 * hsz + j]);
                self.c[k][j] = f * self.c[k][j] + i * g;
                self.h[k][j] = o * self.c[k][j].tanh();
            }
            input = self.h[k].clone();
        }
        let skip = w.skip.as_ref().map(|s| s.apply(x));
        (0..w.output_size)
            .map(|o| {
                let row = &w.linear_w[o * hsz..(o + 1) * hsz];
                let y = w.linear_b[o] + row.iter().zip(&input).map(|(a, b)| a * b).sum::<f32>();
                skip.as_ref().map_or(y, |s| y + s[o])
            })
            .collect()
    }
}

/// `n` small deterministic pseudo-random values in [-0.2, 0.2) per call, from a linear
/// congruential sequence seeded by `seed` (test weights of the exporter and runtime).
pub(crate) fn pseudo_random_values(seed: u64) -> impl FnMut(usize) -> Vec<f32> {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    move |n| {
        (0..n)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 33) as f32 / (1u64 << 31) as f32 - 0.5) * 0.4
            })
            .collect()
    }
}

impl PolicyWeights {
    /// Small deterministic pseudo-random weights (for tests of the exporter and runtime).
    pub fn pseudo_random(
        input_size: usize,
        hidden_size: usize,
        layers: usize,
        output_size: usize,
        seed: u64,
    ) -> Self {
        let mut gen = pseudo_random_values(seed);
        let layers = (0..layers)
            .map(|k| {
                let n_in = if k == 0 { input_size } else { hidden_size };
                LstmLayer {
                    w_ih: gen(4 * hidden_size * n_in),
                    w_hh: gen(4 * hidden_size * hidden_size),
                    b_ih: gen(4 * hidden_size),
                    b_hh: gen(4 * hidden_size),
                }
            })
            .collect();
        Self {
            input_size,
            hidden_size,
            layers,
            linear_w: gen(output_size * hidden_size),
            linear_b: gen(output_size),
            output_size,
            skip: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bilateral_prior_maps_slave_to_master() {
        let config = shared::Config::default();
        let (inputs, outputs) =
            crate::dataset::signals_for(crate::dataset::ModelKind::MasterCommand, &config);
        let skip = Skip::bilateral_prior(&inputs, &outputs).unwrap();
        let raw_slave = [0.1, 0.3, 0.4, -0.1, 0.02, 0.2, 0.05, -0.3, 0.02];
        let x: Vec<f32> = raw_slave
            .iter()
            .zip(&inputs)
            .map(|(v, s)| s.normalise(*v) as f32)
            .collect();
        let held = skip.apply(&x);
        for o in 0..9 {
            let y = held[o];
            let expected = if o >= 6 { -raw_slave[o] } else { raw_slave[o] };
            assert!(
                (outputs[o].denormalise(f64::from(y)) - expected).abs() < 1e-6,
                "output {o}"
            );
        }
        let (i1, o1) =
            crate::dataset::signals_for(crate::dataset::ModelKind::TorqueReference, &config);
        assert!(Skip::bilateral_prior(&i1, &o1).is_none());
    }

    #[test]
    fn the_position_only_prior_mirrors_angles_and_velocities_and_asks_no_torque() {
        let mut config = shared::Config::default();
        config.training.force_inputs = false;
        let (inputs, outputs) =
            crate::dataset::signals_for(crate::dataset::ModelKind::MasterCommand, &config);
        assert_eq!(inputs.len(), 6);
        assert!(inputs.iter().all(|s| !s.name.contains("torque")));
        let skip = Skip::bilateral_prior(&inputs, &outputs).unwrap();
        let raw_slave = [0.1, 0.3, 0.4, -0.1, 0.02, 0.2];
        let x: Vec<f32> = raw_slave
            .iter()
            .zip(&inputs)
            .map(|(v, s)| s.normalise(*v) as f32)
            .collect();
        let y = skip.apply(&x);
        for o in 0..9 {
            let expected = if o >= 6 { 0.0 } else { raw_slave[o] };
            let got = outputs[o].denormalise(f64::from(y[o]));
            assert!((got - expected).abs() < 1e-6, "output {o}: {got}");
        }
    }

    #[test]
    fn state_carries_between_steps() {
        let w = PolicyWeights::pseudo_random(9, 8, 2, 3, 1);
        let mut s = PolicyState::zeros(&w);
        let x = [0.5f32; 9];
        let y1 = s.step(&w, &x);
        let y2 = s.step(&w, &x);
        assert_eq!(y1.len(), 3);
        assert_ne!(y1, y2, "the second step sees the carried state");
        let mut fresh = PolicyState::zeros(&w);
        assert_eq!(fresh.step(&w, &x), y1);
    }
}
