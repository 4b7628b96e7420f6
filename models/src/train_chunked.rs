//! Training model 3 (`crate::chunked`) with candle on the CPU: each step draws `batch` random
//! (window, chunk) pairs from random demonstrations of model 2's data sampled at model 3's
//! period, and AdamW minimises the squared error of the chunk in standardised units (each input
//! by its training-set mean and spread; each output's residual over model 2's bilateral prior by
//! its own), so the network learns only how the master departs from the slave. Both affine maps
//! are folded into the exported weights, whose inputs and outputs are min-max normalised as the
//! metadata says. Initial weights (PyTorch's uniform initialisation) and draws come from one
//! seeded generator; candle runs on one thread, so the same seed gives the same weights.

use crate::chunked::{ChunkWeights, EncoderLayer, Norm, NORM_EPSILON};
use crate::dataset::{Dataset, Sequence};
use crate::policy::Skip;
use crate::scaling::Scaling;
use crate::train::{mse, mse_per_output, TrainError, TrainReport};
use candle_core::{Device, Tensor, Var, D};
use candle_nn::Optimizer;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::config::ChunkedConfig;
use std::time::Instant;

/// A training pair: the window ending at step `t` of demonstration `seq`.
#[derive(Debug, Clone, Copy)]
struct Pick {
    seq: usize,
    t: usize,
}

/// The steps `t` of a sequence of `len` steps with a whole window before and a whole chunk
/// after: `window - 1 ..= len - chunk`.
fn window_ends(len: usize, window: usize, chunk: usize) -> std::ops::RangeInclusive<usize> {
    (window - 1)..=(len.saturating_sub(chunk))
}

/// Model 3 in candle: every weight a variable of [`ChunkWeights`]'s layout.
pub struct ChunkNet {
    /// The sizes (its weight vectors empty until [`ChunkNet::weights`]).
    shape: ChunkWeights,
    layers: usize,
    vars: Vec<(String, Var)>,
    skip: Option<(Skip, Tensor, Tensor)>,
    standard: Scaling,
    t_input_mean: Tensor,
    t_input_inv_std: Tensor,
    t_output_std: Tensor,
    t_output_mean: Tensor,
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.gen_range(-bound..bound)).collect()
}

impl ChunkNet {
    fn new(
        n_in: usize,
        n_out: usize,
        c: &ChunkedConfig,
        skip: Option<Skip>,
        standard: Scaling,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, TrainError> {
        let dev = Device::Cpu;
        let (d, f, h, k) = (c.width, c.feed_forward, c.window_steps, c.chunk_steps);
        let mut vars = Vec::new();
        let mut add =
            |name: String, shape: Vec<usize>, values: Vec<f32>| -> Result<(), TrainError> {
                let t = Tensor::from_vec(values, shape, &dev)?;
                vars.push((name, Var::from_tensor(&t)?));
                Ok(())
            };
        let linear =
            |add: &mut dyn FnMut(String, Vec<usize>, Vec<f32>) -> Result<(), TrainError>,
             rng: &mut ChaCha8Rng,
             name: &str,
             rows: usize,
             cols: usize,
             bias: bool|
             -> Result<(), TrainError> {
                let bound = 1.0 / (cols as f32).sqrt();
                add(
                    format!("{name}.w"),
                    vec![rows, cols],
                    uniform(rng, rows * cols, bound),
                )?;
                if bias {
                    add(format!("{name}.b"), vec![rows], uniform(rng, rows, bound))?;
                }
                Ok(())
            };
        let norm = |add: &mut dyn FnMut(String, Vec<usize>, Vec<f32>) -> Result<(), TrainError>,
                    name: &str|
         -> Result<(), TrainError> {
            add(format!("{name}.gain"), vec![d], vec![1.0; d])?;
            add(format!("{name}.offset"), vec![d], vec![0.0; d])
        };
        linear(&mut add, rng, "embed", d, n_in, false)?;
        add("position".into(), vec![h, d], uniform(rng, h * d, 0.02))?;
        for l in 0..c.layers {
            let p = format!("layer{l}");
            norm(&mut add, &format!("{p}.norm1"))?;
            for m in ["q", "k", "v", "o"] {
                linear(&mut add, rng, &format!("{p}.{m}"), d, d, true)?;
            }
            norm(&mut add, &format!("{p}.norm2"))?;
            linear(&mut add, rng, &format!("{p}.ff1"), f, d, true)?;
            linear(&mut add, rng, &format!("{p}.ff2"), d, f, true)?;
        }
        norm(&mut add, "final_norm")?;
        linear(&mut add, rng, "head", k * n_out, h * d, true)?;
        let skip = match skip {
            Some(s) => {
                let w = Tensor::from_vec(s.weight.clone(), (n_out, n_in), &dev)?
                    .t()?
                    .contiguous()?;
                let b = Tensor::from_vec(s.bias.clone(), n_out, &dev)?;
                Some((s, w, b))
            }
            None => None,
        };
        let row = |v: Vec<f32>| -> Result<Tensor, TrainError> {
            let n = v.len();
            Ok(Tensor::from_vec(v, n, &dev)?)
        };
        Ok(Self {
            shape: ChunkWeights {
                input_size: n_in,
                output_size: n_out,
                window: h,
                chunk: k,
                width: d,
                heads: c.heads,
                feed_forward: f,
                embed_w: Vec::new(),
                position: Vec::new(),
                layers: Vec::new(),
                final_norm: Norm {
                    gain: Vec::new(),
                    offset: Vec::new(),
                },
                head_w: Vec::new(),
                head_b: Vec::new(),
                skip: None,
            },
            layers: c.layers,
            vars,
            skip,
            t_input_mean: row(standard.input_mean.clone())?,
            t_input_inv_std: row(standard.input_std.iter().map(|v| 1.0 / v).collect())?,
            t_output_std: row(standard.output_std.clone())?,
            t_output_mean: row(standard.output_mean.clone())?,
            standard,
        })
    }

    fn var(&self, name: &str) -> &Tensor {
        self.vars
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_tensor())
            .unwrap_or_else(|| panic!("model 3 has no variable {name}"))
    }

    /// `x · wᵀ (+ b)` over the last dimension.
    fn linear(&self, x: &Tensor, name: &str, bias: bool) -> Result<Tensor, TrainError> {
        let y = x.broadcast_matmul(&self.var(&format!("{name}.w")).t()?)?;
        Ok(if bias {
            y.broadcast_add(self.var(&format!("{name}.b")))?
        } else {
            y
        })
    }

    fn norm(&self, x: &Tensor, name: &str) -> Result<Tensor, TrainError> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let centred = x.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        let normed = centred.broadcast_div(&(var + f64::from(NORM_EPSILON))?.sqrt()?)?;
        Ok(normed
            .broadcast_mul(self.var(&format!("{name}.gain")))?
            .broadcast_add(self.var(&format!("{name}.offset")))?)
    }

    /// The chunks [batch, chunk, outputs] for windows `x` [batch, window, inputs], normalised
    /// units.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, TrainError> {
        let s = &self.shape;
        let b = x.dim(0)?;
        let (h, d, heads) = (s.window, s.width, s.heads);
        let dh = d / heads;
        let z = x
            .broadcast_sub(&self.t_input_mean)?
            .broadcast_mul(&self.t_input_inv_std)?;
        let mut e = self
            .linear(&z, "embed", false)?
            .broadcast_add(self.var("position"))?;
        let scale = 1.0 / (dh as f64).sqrt();
        for l in 0..self.layers {
            let p = format!("layer{l}");
            let a = self.norm(&e, &format!("{p}.norm1"))?;
            let split = |t: Tensor| -> Result<Tensor, TrainError> {
                Ok(t.reshape((b, h, heads, dh))?
                    .transpose(1, 2)?
                    .contiguous()?)
            };
            let q = split(self.linear(&a, &format!("{p}.q"), true)?)?;
            let k = split(self.linear(&a, &format!("{p}.k"), true)?)?;
            let v = split(self.linear(&a, &format!("{p}.v"), true)?)?;
            let scores = (q.matmul(&k.t()?.contiguous()?)? * scale)?;
            let weights = candle_nn::ops::softmax(&scores, D::Minus1)?;
            let mixed = weights
                .matmul(&v)?
                .transpose(1, 2)?
                .contiguous()?
                .reshape((b, h, d))?;
            let r = (&e + self.linear(&mixed, &format!("{p}.o"), true)?)?;
            let n2 = self.norm(&r, &format!("{p}.norm2"))?;
            let hidden = self.linear(&n2, &format!("{p}.ff1"), true)?.relu()?;
            e = (&r + self.linear(&hidden, &format!("{p}.ff2"), true)?)?;
        }
        let flat = self.norm(&e, "final_norm")?.reshape((b, h * d))?;
        let mut y = self
            .linear(&flat, "head", true)?
            .reshape((b, s.chunk, s.output_size))?
            .broadcast_mul(&self.t_output_std)?
            .broadcast_add(&self.t_output_mean)?;
        if let Some((_, w, bias)) = &self.skip {
            let newest = x.narrow(1, h - 1, 1)?; // [b, 1, inputs]
            let prior = newest.broadcast_matmul(w)?.broadcast_add(bias)?;
            y = y.broadcast_add(&prior)?;
        }
        Ok(y)
    }

    /// The chunk for one window (rows oldest first), normalised units.
    pub fn predict(&self, window: &[Vec<f32>]) -> Result<Vec<Vec<f32>>, TrainError> {
        let n = self.shape.input_size;
        let flat: Vec<f32> = window.concat();
        let x = Tensor::from_vec(flat, (1, window.len(), n), &Device::Cpu)?;
        let y = self.forward(&x)?.squeeze(0)?;
        Ok(y.to_vec2::<f32>()?)
    }

    /// The weights as plain data, the standardisation folded in.
    pub fn weights(&self) -> Result<ChunkWeights, TrainError> {
        let get = |name: &str| -> Result<Vec<f32>, TrainError> {
            Ok(self.var(name).flatten_all()?.to_vec1::<f32>()?)
        };
        let norm = |name: &str| -> Result<Norm, TrainError> {
            Ok(Norm {
                gain: get(&format!("{name}.gain"))?,
                offset: get(&format!("{name}.offset"))?,
            })
        };
        let mut w = self.shape.clone();
        let (n_in, n_out, d) = (w.input_size, w.output_size, w.width);
        // Inputs: z = (x - mean) / std, so embed z = (embed / std) x - embed (mean / std).
        let embed = get("embed.w")?;
        let st = &self.standard;
        w.embed_w = (0..d * n_in)
            .map(|i| embed[i] / st.input_std[i % n_in])
            .collect();
        let shift: Vec<f32> = (0..d)
            .map(|r| {
                (0..n_in)
                    .map(|c| embed[r * n_in + c] * st.input_mean[c] / st.input_std[c])
                    .sum()
            })
            .collect();
        let position = get("position")?;
        w.position = position
            .iter()
            .enumerate()
            .map(|(i, p)| p - shift[i % d])
            .collect();
        w.layers = (0..self.layers)
            .map(|l| {
                let p = format!("layer{l}");
                let g = |m: &str| get(&format!("{p}.{m}"));
                Ok(EncoderLayer {
                    norm1: norm(&format!("{p}.norm1"))?,
                    wq: g("q.w")?,
                    bq: g("q.b")?,
                    wk: g("k.w")?,
                    bk: g("k.b")?,
                    wv: g("v.w")?,
                    bv: g("v.b")?,
                    wo: g("o.w")?,
                    bo: g("o.b")?,
                    norm2: norm(&format!("{p}.norm2"))?,
                    w1: g("ff1.w")?,
                    b1: g("ff1.b")?,
                    w2: g("ff2.w")?,
                    b2: g("ff2.b")?,
                })
            })
            .collect::<Result<_, TrainError>>()?;
        w.final_norm = norm("final_norm")?;
        // Outputs: y = head · std + mean, per output j of every chunk step.
        let head_w = get("head.w")?;
        let head_b = get("head.b")?;
        let cols = w.window * d;
        w.head_w = head_w
            .iter()
            .enumerate()
            .map(|(i, v)| v * st.output_std[(i / cols) % n_out])
            .collect();
        w.head_b = head_b
            .iter()
            .enumerate()
            .map(|(r, v)| v * st.output_std[r % n_out] + st.output_mean[r % n_out])
            .collect();
        w.skip = self.skip.as_ref().map(|s| s.0.clone());
        Ok(w)
    }
}

/// Model 3's validation losses over a whole held-out sequence, every window: the chunk's MSE
/// (all steps and outputs) and per output.
fn validate(
    net: &ChunkNet,
    seq: &Sequence,
    window: usize,
    chunk: usize,
) -> Result<(f32, Vec<f32>), TrainError> {
    let (mut pred, mut target) = (Vec::new(), Vec::new());
    for t in window_ends(seq.inputs.len(), window, chunk) {
        let y = net.predict(&seq.inputs[t + 1 - window..=t])?;
        pred.extend(y);
        target.extend(seq.targets[t..t + chunk].iter().cloned());
    }
    Ok((mse(&pred, &target), mse_per_output(&pred, &target)))
}

/// Trains model 3 on `data` (model 2's data at model 3's period) with `c`, seeded by `seed`;
/// `on_step(step, loss)` is called after every step.
pub fn train(
    data: &Dataset,
    c: &ChunkedConfig,
    seed: u64,
    mut on_step: impl FnMut(usize, f32),
) -> Result<(ChunkNet, TrainReport), TrainError> {
    let (h, k) = (c.window_steps, c.chunk_steps);
    let seqs: Vec<&Sequence> = data.train.iter().chain([&data.validation]).collect();
    if let Some(short) = seqs.iter().find(|s| s.inputs.len() < h + k) {
        return Err(TrainError::Settings(format!(
            "episode {} has {} steps, fewer than a window of {h} and a chunk of {k}",
            short.name,
            short.inputs.len()
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (n_in, n_out) = (data.inputs.len(), data.outputs.len());
    let skip = Skip::bilateral_prior(&data.inputs, &data.outputs);
    let standard = Scaling::from_chunks(&data.train, skip.as_ref(), k);
    let net = ChunkNet::new(n_in, n_out, c, skip.clone(), standard, &mut rng)?;
    let vars: Vec<Var> = net.vars.iter().map(|(_, v)| v.clone()).collect();
    let params = candle_nn::ParamsAdamW {
        lr: c.learning_rate,
        weight_decay: 0.0,
        ..Default::default()
    };
    let mut opt = candle_nn::AdamW::new(vars, params)?;
    // Baselines over the same (window, chunk) pairs as the validation loss: holding the
    // master's present command, and the bilateral prior alone.
    let v = &data.validation;
    let (mut held, mut prior, mut target) = (Vec::new(), Vec::new(), Vec::new());
    for t in window_ends(v.inputs.len(), h, k) {
        for j in 0..k {
            held.push(v.current[t].clone());
            if let Some(s) = &skip {
                prior.push(s.apply(&v.inputs[t]));
            }
            target.push(v.targets[t + j].clone());
        }
    }
    let mut report = TrainReport {
        baseline_loss: mse(&held, &target),
        baseline_per_output: mse_per_output(&held, &target),
        prior_loss: skip.as_ref().map(|_| mse(&prior, &target)),
        ..TrainReport::default()
    };
    let dev = Device::Cpu;
    let started = Instant::now();
    let picks_of: Vec<Pick> = data
        .train
        .iter()
        .enumerate()
        .flat_map(|(seq, s)| window_ends(s.inputs.len(), h, k).map(move |t| Pick { seq, t }))
        .collect();
    for step in 0..c.iterations {
        let progress = step as f64 / c.iterations.max(2).saturating_sub(1) as f64;
        opt.set_learning_rate(
            c.learning_rate + (c.learning_rate_final - c.learning_rate) * progress,
        );
        let (mut xs, mut ys) = (
            Vec::with_capacity(c.batch * h * n_in),
            Vec::with_capacity(c.batch * k * n_out),
        );
        for _ in 0..c.batch {
            let p = picks_of[rng.gen_range(0..picks_of.len())];
            let s = &data.train[p.seq];
            for row in &s.inputs[p.t + 1 - h..=p.t] {
                xs.extend_from_slice(row);
            }
            for row in &s.targets[p.t..p.t + k] {
                ys.extend_from_slice(row);
            }
        }
        let x = Tensor::from_vec(xs, (c.batch, h, n_in), &dev)?;
        let y = Tensor::from_vec(ys, (c.batch, k, n_out), &dev)?;
        let pred = net.forward(&x)?;
        let plain = candle_nn::loss::mse(&pred, &y)?;
        let z = (&pred - &y)?.broadcast_div(&net.t_output_std)?;
        opt.backward_step(&z.sqr()?.mean_all()?)?;
        let loss = plain.to_scalar::<f32>()?;
        report.train_loss.push(loss);
        if step % 250 == 249 || step + 1 == c.iterations {
            let (l, per) = validate(&net, v, h, k)?;
            report.validation_loss.push((step + 1, l));
            if step + 1 == c.iterations {
                report.validation_per_output = per;
            }
        }
        on_step(step, loss);
    }
    report.seconds = started.elapsed().as_secs_f64();
    Ok((net, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_end_where_a_whole_window_and_chunk_fit() {
        assert_eq!(window_ends(30, 10, 10), 9..=20);
        // Step 20's chunk is targets 20..30, the last ones; 19 steps fit one pair, 18 none.
        assert_eq!(window_ends(19, 10, 10), 9..=9);
        assert_eq!(window_ends(18, 10, 10).count(), 0);
    }
}
