//! Model 3, the chunked master-command policy, as plain data: a small transformer encoder over
//! the last `window` policy steps of the slave's state that outputs the next `chunk` master
//! commands at once (angle, velocity and reaction torque per joint, model 2's outputs), and a
//! reference forward pass in plain Rust. The trainer (`crate::train_chunked`) produces these
//! weights, the ONNX exporter writes them, and tests compare candle's and ONNX Runtime's
//! outputs with [`ChunkWeights::forward`].
//!
//! The network, in normalised units (the min-max ranges of the metadata), for a window `x`
//! [window, inputs] whose last row is the newest step:
//!
//! ```text
//! e = x embed_wᵀ + position                       [window, width]   (embed's bias is in position)
//! per layer: a = e + attention(norm1(e))          pre-norm, `heads` heads of width/heads
//!            e = a + w2 relu(w1 norm2(a) + b1) + b2
//! y = head_w flatten(final_norm(e)) + head_b      [chunk * outputs], step-major
//! y[k] += skip x[window - 1]                      model 2's bilateral prior, every step k
//! ```
//!
//! Row-major throughout; a matrix `[rows, cols]` maps `cols` inputs to `rows` outputs.
//! Output `y[k]` is the master command `k + 1` policy periods after the window's newest step.

use crate::policy::Skip;
use serde::{Deserialize, Serialize};

/// Epsilon of every layer normalisation (PyTorch's default).
pub const NORM_EPSILON: f32 = 1e-5;

/// Gain and offset of one layer normalisation, [width] each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Norm {
    /// Gain (γ).
    pub gain: Vec<f32>,
    /// Offset (β).
    pub offset: Vec<f32>,
}

/// One pre-norm encoder layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncoderLayer {
    /// Before attention.
    pub norm1: Norm,
    /// Query, key, value and output projections, [width, width] each, with their biases.
    pub wq: Vec<f32>,
    /// Query bias, [width].
    pub bq: Vec<f32>,
    /// Key projection.
    pub wk: Vec<f32>,
    /// Key bias.
    pub bk: Vec<f32>,
    /// Value projection.
    pub wv: Vec<f32>,
    /// Value bias.
    pub bv: Vec<f32>,
    /// Output projection.
    pub wo: Vec<f32>,
    /// Output bias.
    pub bo: Vec<f32>,
    /// Before the feed-forward block.
    pub norm2: Norm,
    /// Feed-forward in, [feed_forward, width].
    pub w1: Vec<f32>,
    /// Its bias, [feed_forward].
    pub b1: Vec<f32>,
    /// Feed-forward out, [width, feed_forward].
    pub w2: Vec<f32>,
    /// Its bias, [width].
    pub b2: Vec<f32>,
}

/// The whole network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChunkWeights {
    /// Inputs per step (9: slave angle, velocity, reaction torque; 6 without force).
    pub input_size: usize,
    /// Outputs per chunk step (9: master angle, velocity, reaction torque).
    pub output_size: usize,
    /// Policy steps in the input window (H).
    pub window: usize,
    /// Policy steps in the output chunk (K).
    pub chunk: usize,
    /// Width of the encoder (d).
    pub width: usize,
    /// Attention heads; `width` is a multiple of it.
    pub heads: usize,
    /// Units of the feed-forward blocks.
    pub feed_forward: usize,
    /// Input embedding, [width, input_size].
    pub embed_w: Vec<f32>,
    /// Learned position embedding with the embedding's bias folded in, [window, width].
    pub position: Vec<f32>,
    /// The encoder layers, first to last.
    pub layers: Vec<EncoderLayer>,
    /// After the last layer.
    pub final_norm: Norm,
    /// Chunk head, [chunk * output_size, window * width].
    pub head_w: Vec<f32>,
    /// Its bias, [chunk * output_size].
    pub head_b: Vec<f32>,
    /// The fixed prior added to every chunk step from the newest input (see [`Skip`]).
    #[serde(default)]
    pub skip: Option<Skip>,
}

/// `out[r] = b[r] + Σ_c m[r, c] x[c]` for a [rows, x.len()] matrix.
fn affine(m: &[f32], b: &[f32], x: &[f32]) -> Vec<f32> {
    let n = x.len();
    b.iter()
        .enumerate()
        .map(|(r, b)| {
            b + m[r * n..(r + 1) * n]
                .iter()
                .zip(x)
                .map(|(a, v)| a * v)
                .sum::<f32>()
        })
        .collect()
}

fn normalise_row(n: &Norm, x: &[f32]) -> Vec<f32> {
    let len = x.len() as f32;
    let mean = x.iter().sum::<f32>() / len;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / len;
    let inv = 1.0 / (var + NORM_EPSILON).sqrt();
    x.iter()
        .zip(n.gain.iter().zip(&n.offset))
        .map(|(v, (g, o))| (v - mean) * inv * g + o)
        .collect()
}

impl ChunkWeights {
    /// Head width (`width / heads`).
    pub fn head_width(&self) -> usize {
        self.width / self.heads
    }

    /// The chunk for a window of normalised inputs (`window` rows of `input_size`, oldest
    /// first): `chunk` rows of `output_size` normalised outputs, the first one policy period
    /// after the newest input. The reference the trainer's and ONNX Runtime's outputs are
    /// checked against.
    pub fn forward(&self, window: &[Vec<f32>]) -> Vec<Vec<f32>> {
        assert_eq!(
            window.len(),
            self.window,
            "a window of {} steps",
            self.window
        );
        let (d, dh) = (self.width, self.head_width());
        let mut e: Vec<Vec<f32>> = window
            .iter()
            .enumerate()
            .map(|(t, x)| affine(&self.embed_w, &self.position[t * d..(t + 1) * d], x))
            .collect();
        let scale = 1.0 / (dh as f32).sqrt();
        for l in &self.layers {
            let a: Vec<Vec<f32>> = e.iter().map(|r| normalise_row(&l.norm1, r)).collect();
            let q: Vec<Vec<f32>> = a.iter().map(|r| affine(&l.wq, &l.bq, r)).collect();
            let k: Vec<Vec<f32>> = a.iter().map(|r| affine(&l.wk, &l.bk, r)).collect();
            let v: Vec<Vec<f32>> = a.iter().map(|r| affine(&l.wv, &l.bv, r)).collect();
            let mut mixed = vec![vec![0.0f32; d]; self.window];
            for h in 0..self.heads {
                let cols = h * dh..(h + 1) * dh;
                for (i, out) in mixed.iter_mut().enumerate() {
                    let scores: Vec<f32> = (0..self.window)
                        .map(|j| {
                            q[i][cols.clone()]
                                .iter()
                                .zip(&k[j][cols.clone()])
                                .map(|(a, b)| a * b)
                                .sum::<f32>()
                                * scale
                        })
                        .collect();
                    let top = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let exp: Vec<f32> = scores.iter().map(|s| (s - top).exp()).collect();
                    let sum: f32 = exp.iter().sum();
                    for (j, w) in exp.iter().enumerate() {
                        for c in cols.clone() {
                            out[c] += w / sum * v[j][c];
                        }
                    }
                }
            }
            for (row, m) in e.iter_mut().zip(&mixed) {
                for (x, y) in row.iter_mut().zip(affine(&l.wo, &l.bo, m)) {
                    *x += y;
                }
                let n = normalise_row(&l.norm2, row);
                let hidden: Vec<f32> = affine(&l.w1, &l.b1, &n)
                    .into_iter()
                    .map(|v| v.max(0.0))
                    .collect();
                for (x, y) in row.iter_mut().zip(affine(&l.w2, &l.b2, &hidden)) {
                    *x += y;
                }
            }
        }
        let flat: Vec<f32> = e
            .iter()
            .flat_map(|r| normalise_row(&self.final_norm, r))
            .collect();
        let y = affine(&self.head_w, &self.head_b, &flat);
        let prior = self
            .skip
            .as_ref()
            .map(|s| s.apply(&window[self.window - 1]));
        y.chunks(self.output_size)
            .map(|step| match &prior {
                Some(p) => step.iter().zip(p).map(|(a, b)| a + b).collect(),
                None => step.to_vec(),
            })
            .collect()
    }

    /// The length every weight vector must have for the declared sizes, by name.
    pub fn expected_lengths(&self) -> Vec<(String, usize, usize)> {
        let (n_in, n_out, d, f) = (
            self.input_size,
            self.output_size,
            self.width,
            self.feed_forward,
        );
        let mut v = vec![
            ("embed_w".to_owned(), self.embed_w.len(), d * n_in),
            ("position".to_owned(), self.position.len(), self.window * d),
            ("final_norm.gain".to_owned(), self.final_norm.gain.len(), d),
            (
                "final_norm.offset".to_owned(),
                self.final_norm.offset.len(),
                d,
            ),
            (
                "head_w".to_owned(),
                self.head_w.len(),
                self.chunk * n_out * self.window * d,
            ),
            ("head_b".to_owned(), self.head_b.len(), self.chunk * n_out),
        ];
        for (k, l) in self.layers.iter().enumerate() {
            for (name, len, want) in [
                ("norm1.gain", l.norm1.gain.len(), d),
                ("norm1.offset", l.norm1.offset.len(), d),
                ("wq", l.wq.len(), d * d),
                ("bq", l.bq.len(), d),
                ("wk", l.wk.len(), d * d),
                ("bk", l.bk.len(), d),
                ("wv", l.wv.len(), d * d),
                ("bv", l.bv.len(), d),
                ("wo", l.wo.len(), d * d),
                ("bo", l.bo.len(), d),
                ("norm2.gain", l.norm2.gain.len(), d),
                ("norm2.offset", l.norm2.offset.len(), d),
                ("w1", l.w1.len(), f * d),
                ("b1", l.b1.len(), f),
                ("w2", l.w2.len(), d * f),
                ("b2", l.b2.len(), d),
            ] {
                v.push((format!("layers[{k}].{name}"), len, want));
            }
        }
        if let Some(s) = &self.skip {
            v.push(("skip.weight".to_owned(), s.weight.len(), n_out * n_in));
            v.push(("skip.bias".to_owned(), s.bias.len(), n_out));
        }
        v
    }

    /// Small deterministic pseudo-random weights (for tests of the exporter and runtime).
    #[allow(clippy::too_many_arguments)]
    pub fn pseudo_random(
        input_size: usize,
        output_size: usize,
        window: usize,
        chunk: usize,
        width: usize,
        heads: usize,
        layers: usize,
        seed: u64,
    ) -> Self {
        let mut gen = crate::policy::pseudo_random_values(seed);
        let (d, f) = (width, 2 * width);
        let norm = |gen: &mut dyn FnMut(usize) -> Vec<f32>| Norm {
            gain: gen(d).into_iter().map(|v| 1.0 + v).collect(),
            offset: gen(d),
        };
        let layers = (0..layers)
            .map(|_| EncoderLayer {
                norm1: norm(&mut gen),
                wq: gen(d * d),
                bq: gen(d),
                wk: gen(d * d),
                bk: gen(d),
                wv: gen(d * d),
                bv: gen(d),
                wo: gen(d * d),
                bo: gen(d),
                norm2: norm(&mut gen),
                w1: gen(f * d),
                b1: gen(f),
                w2: gen(d * f),
                b2: gen(d),
            })
            .collect();
        Self {
            input_size,
            output_size,
            window,
            chunk,
            width,
            heads,
            feed_forward: f,
            embed_w: gen(d * input_size),
            position: gen(window * d),
            layers,
            final_norm: norm(&mut gen),
            head_w: gen(chunk * output_size * window * d),
            head_b: gen(chunk * output_size),
            skip: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(w: &ChunkWeights, seed: f32) -> Vec<Vec<f32>> {
        (0..w.window)
            .map(|t| {
                (0..w.input_size)
                    .map(|i| ((t * 7 + i) as f32 * 0.37 + seed).sin() * 0.5 + 0.5)
                    .collect()
            })
            .collect()
    }

    #[test]
    fn a_chunk_has_its_shape_and_every_weight_its_length() {
        let w = ChunkWeights::pseudo_random(9, 9, 5, 4, 8, 2, 2, 1);
        let y = w.forward(&window(&w, 0.0));
        assert_eq!(y.len(), 4);
        assert!(y
            .iter()
            .all(|r| r.len() == 9 && r.iter().all(|v| v.is_finite())));
        for (name, len, want) in w.expected_lengths() {
            assert_eq!(len, want, "{name}");
        }
    }

    #[test]
    fn every_step_of_the_window_matters_and_the_prior_adds_the_newest_input() {
        let mut w = ChunkWeights::pseudo_random(9, 9, 5, 4, 8, 2, 2, 2);
        let x = window(&w, 0.0);
        let y = w.forward(&x);
        for t in 0..w.window {
            let mut changed = x.clone();
            changed[t][0] += 0.1;
            assert_ne!(w.forward(&changed), y, "step {t} of the window is ignored");
        }
        // An identity-like prior on the newest input only shifts every chunk step by it.
        w.skip = Some(Skip {
            weight: (0..81)
                .map(|i| if i % 10 == 0 { 1.0 } else { 0.0 })
                .collect(),
            bias: vec![0.0; 9],
        });
        let with = w.forward(&x);
        for k in 0..w.chunk {
            for o in 0..9 {
                assert!((with[k][o] - y[k][o] - x[w.window - 1][o]).abs() < 1e-5);
            }
        }
    }
}
