//! Training a policy (paper, Sec. IV-C) with candle on the CPU: 2 LSTM layers and a linear
//! layer; each step draws `batch` random demonstrations and a random window of `window_s` from
//! each; Adam on the mean squared error in normalised units. Initial weights (PyTorch's uniform
//! initialisation) and window draws come from one seeded generator, and candle runs on one
//! thread, so the same seed gives the same weights. For `standardize_models` the network trains in
//! standardised units and the loss weighs each output by its own spread ([`crate::scaling`]);
//! the exported weights have the scaling folded in.
//!
//! With correction episodes (weighted sequences, [`crate::dataset`]) every step that counts
//! counts the same, a demonstration's or a correction's (DAgger's aggregation), unless
//! `training.correction_weight` counts a correction's more: a window's episode is drawn in
//! proportion to its counting steps (all of a demonstration's, the marked ones of an assisted
//! run's times the weight), a correction's window among those that overlap a marked span,
//! and the loss weighs each step by its weight (1 on every demonstration step and on a
//! correction's marked steps, 0 on its unmarked ones, the policy's own doing) over the weights'
//! sum. Without corrections the draws and the loss are exactly those of a run before
//! corrections existed, so the same seed gives the same weights.

use crate::dataset::{Dataset, Sequence};
use crate::policy::{LstmLayer, PolicyWeights};
use crate::scaling::Scaling;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{rnn::LSTMState, LSTMConfig, Linear, Module, Optimizer, VarBuilder, VarMap, RNN};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::config::TrainingConfig;
use std::time::Instant;

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// candle reported an error.
    #[error("training failed in candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// The settings cannot work with the data.
    #[error("{0}")]
    Settings(String),
}

/// Losses of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainReport {
    /// Training loss per step (normalised MSE).
    pub train_loss: Vec<f32>,
    /// Validation loss (whole held-out demonstration) at some steps: (step, loss).
    pub validation_loss: Vec<(usize, f32)>,
    /// Hold-last-value baseline's loss on the held-out demonstration.
    pub baseline_loss: f32,
    /// Model 2: MSE on the held-out demonstration of the bilateral prior alone (master = slave
    /// now), the baseline a policy could run without knowing the master.
    pub prior_loss: Option<f32>,
    /// Validation MSE per output after the last step.
    pub validation_per_output: Vec<f32>,
    /// Baseline MSE per output on the held-out demonstration.
    pub baseline_per_output: Vec<f32>,
    /// Wall time of the training loop (s).
    pub seconds: f64,
}

/// The network in candle.
pub struct Net {
    layers: Vec<candle_nn::LSTM>,
    linear: Linear,
    hidden: usize,
    varmap: VarMap,
    skip: Option<(crate::policy::Skip, Tensor, Tensor)>,
    scale: Option<(Scaling, ScaleTensors)>,
}

/// [`Scaling`] as row tensors [1, n]: input mean and 1/std, output std and mean.
struct ScaleTensors {
    input_mean: Tensor,
    input_inv_std: Tensor,
    output_std: Tensor,
    output_mean: Tensor,
}

impl ScaleTensors {
    fn new(s: &Scaling, dev: &Device) -> Result<Self, TrainError> {
        let row = |v: Vec<f32>| -> Result<Tensor, TrainError> {
            let n = v.len();
            Ok(Tensor::from_vec(v, (1, n), dev)?)
        };
        Ok(Self {
            input_mean: row(s.input_mean.clone())?,
            input_inv_std: row(s.input_std.iter().map(|v| 1.0 / v).collect())?,
            output_std: row(s.output_std.clone())?,
            output_mean: row(s.output_mean.clone())?,
        })
    }
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.gen_range(-bound..bound)).collect()
}

impl Net {
    /// A network with PyTorch's initialisation drawn from `rng`.
    pub fn new(
        input: usize,
        hidden: usize,
        layers: usize,
        output: usize,
        skip: Option<crate::policy::Skip>,
        scaling: Option<Scaling>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, TrainError> {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let k = 1.0 / (hidden as f32).sqrt();
        let mut insert = |name: String, shape: Vec<usize>| -> Result<(), TrainError> {
            let n = shape.iter().product();
            let t = Tensor::from_vec(uniform(rng, n, k), shape, &dev)?;
            varmap
                .data()
                .lock()
                .expect("varmap")
                .insert(name, Var::from_tensor(&t)?);
            Ok(())
        };
        for l in 0..layers {
            let n_in = if l == 0 { input } else { hidden };
            insert(format!("lstm{l}.weight_ih_l{l}"), vec![4 * hidden, n_in])?;
            insert(format!("lstm{l}.weight_hh_l{l}"), vec![4 * hidden, hidden])?;
            insert(format!("lstm{l}.bias_ih_l{l}"), vec![4 * hidden])?;
            insert(format!("lstm{l}.bias_hh_l{l}"), vec![4 * hidden])?;
        }
        insert("linear.weight".into(), vec![output, hidden])?;
        insert("linear.bias".into(), vec![output])?;
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let mut lstms = Vec::new();
        for l in 0..layers {
            let n_in = if l == 0 { input } else { hidden };
            let cfg = LSTMConfig {
                layer_idx: l,
                ..LSTMConfig::default()
            };
            lstms.push(candle_nn::lstm(
                n_in,
                hidden,
                cfg,
                vb.pp(format!("lstm{l}")),
            )?);
        }
        let linear = candle_nn::linear(hidden, output, vb.pp("linear"))?;
        let skip = match skip {
            Some(s) => {
                let w = Tensor::from_vec(s.weight.clone(), (output, input), &dev)?
                    .t()?
                    .contiguous()?;
                let b = Tensor::from_vec(s.bias.clone(), output, &dev)?;
                Some((s, w, b))
            }
            None => None,
        };
        let scale = match scaling {
            Some(s) => {
                let t = ScaleTensors::new(&s, &dev)?;
                Some((s, t))
            }
            None => None,
        };
        Ok(Self {
            layers: lstms,
            linear,
            hidden,
            varmap,
            skip,
            scale,
        })
    }

    /// Runs the network over `steps` inputs of shape [batch, input]; returns outputs per step.
    pub fn forward(&self, steps: &[Tensor]) -> Result<Vec<Tensor>, TrainError> {
        self.forward_noisy(steps, None)
    }

    /// [`Net::forward`] with `noise` (one tensor per step, the inputs' shape) added to what the
    /// LSTM sees, after any standardisation; the skip term sees the clean input.
    fn forward_noisy(
        &self,
        steps: &[Tensor],
        noise: Option<&[Tensor]>,
    ) -> Result<Vec<Tensor>, TrainError> {
        let batch = steps.first().map(|t| t.dim(0)).transpose()?.unwrap_or(1);
        let mut states: Vec<LSTMState> = self
            .layers
            .iter()
            .map(|l| l.zero_state(batch))
            .collect::<Result<_, _>>()?;
        let mut out = Vec::with_capacity(steps.len());
        for (k, x) in steps.iter().enumerate() {
            let mut input = match &self.scale {
                Some((_, s)) => x
                    .broadcast_sub(&s.input_mean)?
                    .broadcast_mul(&s.input_inv_std)?,
                None => x.clone(),
            };
            if let Some(n) = noise.and_then(|n| n.get(k)) {
                input = (input + n)?;
            }
            for (layer, state) in self.layers.iter().zip(states.iter_mut()) {
                *state = layer.step(&input, state)?;
                input = state.h.clone();
            }
            let mut y = self.linear.forward(&input)?;
            if let Some((_, s)) = &self.scale {
                y = y
                    .broadcast_mul(&s.output_std)?
                    .broadcast_add(&s.output_mean)?;
            }
            out.push(match &self.skip {
                Some((_, w, b)) => (y + x.matmul(w)?.broadcast_add(b)?)?,
                None => y,
            });
        }
        Ok(out)
    }

    /// Outputs over a whole sequence from zero state, batch 1.
    pub fn predict(&self, seq: &Sequence) -> Result<Vec<Vec<f32>>, TrainError> {
        let steps = seq
            .inputs
            .iter()
            .map(|x| Tensor::from_vec(x.clone(), (1, x.len()), &Device::Cpu))
            .collect::<Result<Vec<_>, _>>()?;
        self.forward(&steps)?
            .into_iter()
            .map(|y| Ok(y.squeeze(0)?.to_vec1::<f32>()?))
            .collect()
    }

    /// The weights as plain data, any standardisation folded in.
    pub fn weights(&self) -> Result<PolicyWeights, TrainError> {
        let data = self.varmap.data().lock().expect("varmap");
        let get = |name: &str| -> Result<Vec<f32>, TrainError> {
            let v = data
                .get(name)
                .ok_or_else(|| TrainError::Settings(format!("no variable {name}")))?;
            Ok(v.as_tensor().flatten_all()?.to_vec1::<f32>()?)
        };
        let mut layers = Vec::new();
        for l in 0..self.layers.len() {
            layers.push(LstmLayer {
                w_ih: get(&format!("lstm{l}.weight_ih_l{l}"))?,
                w_hh: get(&format!("lstm{l}.weight_hh_l{l}"))?,
                b_ih: get(&format!("lstm{l}.bias_ih_l{l}"))?,
                b_hh: get(&format!("lstm{l}.bias_hh_l{l}"))?,
            });
        }
        let linear_w = get("linear.weight")?;
        let linear_b = get("linear.bias")?;
        let mut w = PolicyWeights {
            input_size: layers[0].w_ih.len() / (4 * self.hidden),
            hidden_size: self.hidden,
            output_size: linear_b.len(),
            layers,
            linear_w,
            linear_b,
            skip: self.skip.as_ref().map(|s| s.0.clone()),
        };
        if let Some((s, _)) = &self.scale {
            s.fold(&mut w);
        }
        Ok(w)
    }
}

/// Mean squared error between predictions and targets of a sequence.
pub fn mse(pred: &[Vec<f32>], target: &[Vec<f32>]) -> f32 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (p, t) in pred.iter().zip(target) {
        for (a, b) in p.iter().zip(t) {
            sum += f64::from(a - b).powi(2);
            n += 1;
        }
    }
    (sum / n.max(1) as f64) as f32
}

/// Mean squared error per output.
pub fn mse_per_output(pred: &[Vec<f32>], target: &[Vec<f32>]) -> Vec<f32> {
    let n_out = target.first().map_or(0, Vec::len);
    (0..n_out)
        .map(|o| {
            let sum: f64 = pred
                .iter()
                .zip(target)
                .map(|(p, t)| f64::from(p[o] - t[o]).powi(2))
                .sum();
            (sum / target.len().max(1) as f64) as f32
        })
        .collect()
}

/// Trains on `data` with `settings`; `on_step(step, loss)` is called after every step.
pub fn train(
    data: &Dataset,
    settings: &TrainingConfig,
    mut on_step: impl FnMut(usize, f32),
) -> Result<(Net, TrainReport), TrainError> {
    let window = (settings.window_s / settings.policy_period_s).round() as usize;
    if let Some(short) = data.train.iter().find(|s| s.inputs.len() < window + 1) {
        return Err(TrainError::Settings(format!(
            "episode {} has {} steps, shorter than a {window}-step window",
            short.name,
            short.inputs.len()
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let n_in = data.inputs.len();
    let n_out = data.outputs.len();
    let skip = crate::policy::Skip::bilateral_prior(&data.inputs, &data.outputs);
    let prior_loss = skip.as_ref().map(|s| {
        let pred: Vec<Vec<f32>> = data.validation.inputs.iter().map(|x| s.apply(x)).collect();
        mse(&pred, &data.validation.targets)
    });
    // The standardisation comes from the demonstrations alone, so corrections do not move it.
    let demonstrations: Vec<Sequence> = data
        .train
        .iter()
        .filter(|s| s.weights.is_none())
        .cloned()
        .collect();
    let scaling = settings
        .standardize_models
        .contains(&(data.kind as u32))
        .then(|| Scaling::from_data(&demonstrations, skip.as_ref()));
    // A correction episode's window starts that overlap a marked step.
    let mut starts: Vec<Option<Vec<usize>>> = Vec::with_capacity(data.train.len());
    for s in &data.train {
        starts.push(match &s.weights {
            None => None,
            Some(w) => {
                let valid: Vec<usize> = (0..=s.inputs.len() - window)
                    .filter(|&st| w[st..st + window].iter().any(|x| *x > 0.0))
                    .collect();
                if valid.is_empty() {
                    return Err(TrainError::Settings(format!(
                        "correction episode {} has no marked step in any {window}-step window",
                        s.name
                    )));
                }
                Some(valid)
            }
        });
    }
    let weighted = starts.iter().any(Option::is_some);
    // With corrections, an episode is drawn in proportion to its counting steps, a
    // correction's counted `correction_weight` times.
    let cumulative: Vec<usize> = data
        .train
        .iter()
        .scan(0, |sum, s| {
            let w = if s.weights.is_some() {
                settings.correction_weight
            } else {
                1.0
            };
            *sum += (s.weighted_steps() as f64 * w).round() as usize;
            Some(*sum)
        })
        .collect();
    let total = cumulative.last().copied().unwrap_or(0);
    if weighted && total == 0 {
        return Err(TrainError::Settings("no step counts in the data".into()));
    }
    let net = Net::new(
        n_in,
        settings.hidden_size,
        settings.layers,
        n_out,
        skip,
        scaling,
        &mut rng,
    )?;
    let params = candle_nn::ParamsAdamW {
        lr: settings.learning_rate,
        weight_decay: 0.0,
        ..Default::default()
    };
    let mut opt = candle_nn::AdamW::new(net.varmap.all_vars(), params)?;
    let dev = Device::Cpu;
    let mut report = TrainReport {
        baseline_loss: mse(&data.validation.current, &data.validation.targets),
        baseline_per_output: mse_per_output(&data.validation.current, &data.validation.targets),
        prior_loss,
        ..TrainReport::default()
    };
    let started = Instant::now();
    let b = settings.batch;
    let normal = rand_distr::Normal::new(0.0f32, settings.input_noise.max(0.0) as f32)
        .map_err(|e| TrainError::Settings(format!("training.input_noise: {e}")))?;
    for step in 0..settings.iterations {
        let progress = step as f64 / settings.iterations.max(2).saturating_sub(1) as f64;
        opt.set_learning_rate(
            settings.learning_rate
                + (settings.learning_rate_final - settings.learning_rate) * progress,
        );
        // Draw the windows: a random demonstration and a random start for each.
        let picks: Vec<(usize, usize)> = (0..b)
            .map(|_| {
                let s = if weighted {
                    let k = rng.gen_range(0..total);
                    cumulative.partition_point(|&c| c <= k)
                } else {
                    rng.gen_range(0..data.train.len())
                };
                let start = match &starts[s] {
                    None => rng.gen_range(0..=data.train[s].inputs.len() - window),
                    Some(valid) => valid[rng.gen_range(0..valid.len())],
                };
                (s, start)
            })
            .collect();
        let mut xs = Vec::with_capacity(window);
        let mut noise = Vec::with_capacity(window);
        let mut ys = Vec::with_capacity(window * b * n_out);
        let mut ws = Vec::with_capacity(if weighted { window * b } else { 0 });
        for t in 0..window {
            let mut x = Vec::with_capacity(b * n_in);
            for &(s, start) in &picks {
                x.extend_from_slice(&data.train[s].inputs[start + t]);
            }
            xs.push(Tensor::from_vec(x, (b, n_in), &dev)?);
            if settings.input_noise > 0.0 {
                let n: Vec<f32> = (0..b * n_in).map(|_| rng.sample(normal)).collect();
                noise.push(Tensor::from_vec(n, (b, n_in), &dev)?);
            }
            for &(s, start) in &picks {
                ys.extend_from_slice(&data.train[s].targets[start + t]);
                if weighted {
                    ws.push(data.train[s].weights.as_ref().map_or(1.0, |w| w[start + t]));
                }
            }
        }
        let target = Tensor::from_vec(ys, (window, b, n_out), &dev)?;
        let noisy = (!noise.is_empty()).then_some(noise.as_slice());
        let pred = Tensor::stack(&net.forward_noisy(&xs, noisy)?, 0)?;
        let loss = if weighted {
            // Each step's squared error times its weight, over the weights' sum.
            let total: f32 = ws.iter().sum();
            let w = Tensor::from_vec(ws, (window, b, 1), &dev)?;
            let norm = f64::from(total.max(f32::MIN_POSITIVE)) * n_out as f64;
            let err = (&pred - &target)?;
            let plain = (err.sqr()?.broadcast_mul(&w)?.sum_all()? / norm)?;
            match &net.scale {
                Some((_, s)) => {
                    let z = err.broadcast_div(&s.output_std)?;
                    opt.backward_step(&(z.sqr()?.broadcast_mul(&w)?.sum_all()? / norm)?)?;
                }
                None => opt.backward_step(&plain)?,
            }
            plain.to_scalar::<f32>()?
        } else {
            let plain = candle_nn::loss::mse(&pred, &target)?;
            match &net.scale {
                Some((_, s)) => {
                    let z = (&pred - &target)?.broadcast_div(&s.output_std)?;
                    opt.backward_step(&z.sqr()?.mean_all()?)?;
                }
                None => opt.backward_step(&plain)?,
            }
            plain.to_scalar::<f32>()?
        };
        report.train_loss.push(loss);
        if step % 100 == 99 || step + 1 == settings.iterations {
            let pred = net.predict(&data.validation)?;
            report
                .validation_loss
                .push((step + 1, mse(&pred, &data.validation.targets)));
            if step + 1 == settings.iterations {
                report.validation_per_output = mse_per_output(&pred, &data.validation.targets);
            }
        }
        on_step(step, loss);
    }
    report.seconds = started.elapsed().as_secs_f64();
    Ok((net, report))
}
