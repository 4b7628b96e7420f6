//! Training in standardised units without changing the model file: the trainer feeds the LSTM
//! each input minus its training-set mean over its standard deviation, and the linear layer's
//! output is scaled by the standard deviation of what it has to learn (model 1: the target;
//! model 2: the residual of the target over the bilateral prior) plus that residual's mean.
//! The loss is the MSE of that standardised residual, so every output counts by its own
//! spread rather than by the width of its Table II/III range (a few mrad of master-minus-slave
//! is otherwise invisible beside a 1 rad range). At export both affine maps are folded into
//! the first LSTM layer's input weights and bias and into the linear layer: the ONNX graph, its
//! min-max normalised inputs and outputs and its metadata are exactly those of an unscaled
//! network.

use crate::dataset::Sequence;
use crate::policy::{PolicyWeights, Skip};

/// Smallest standard deviation used (normalised units); a constant signal is left unscaled.
const MIN_STD: f64 = 1e-6;

/// Per-signal mean and standard deviation of the inputs and of the learned output term.
#[derive(Debug, Clone, PartialEq)]
pub struct Scaling {
    /// Mean of each input (normalised units).
    pub input_mean: Vec<f32>,
    /// Standard deviation of each input.
    pub input_std: Vec<f32>,
    /// Mean of each output's learned term (target minus the skip term, if any).
    pub output_mean: Vec<f32>,
    /// Standard deviation of each output's learned term.
    pub output_std: Vec<f32>,
}

fn mean_std(rows: impl Iterator<Item = Vec<f32>>, n: usize) -> (Vec<f32>, Vec<f32>) {
    let (mut sum, mut sq, mut count) = (vec![0.0f64; n], vec![0.0f64; n], 0usize);
    for r in rows {
        for (i, v) in r.iter().enumerate() {
            sum[i] += f64::from(*v);
            sq[i] += f64::from(*v).powi(2);
        }
        count += 1;
    }
    let c = count.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / c).collect();
    let std = sq
        .iter()
        .zip(&mean)
        .map(|(q, m)| {
            let s = (q / c - m * m).max(0.0).sqrt();
            (if s < MIN_STD { 1.0 } else { s }) as f32
        })
        .collect();
    (mean.iter().map(|m| *m as f32).collect(), std)
}

impl Scaling {
    /// The statistics of the training sequences; with `skip`, of the residual target.
    pub fn from_data(train: &[Sequence], skip: Option<&Skip>) -> Self {
        Self::from_chunks(train, skip, 1)
    }

    /// [`Scaling::from_data`] for a chunked policy (model 3): each output's learned term is
    /// pooled over the `chunk` targets from every step on, each less the prior of that step's
    /// input; a chunk of 1 is [`Scaling::from_data`].
    pub fn from_chunks(train: &[Sequence], skip: Option<&Skip>, chunk: usize) -> Self {
        let n_in = train
            .first()
            .and_then(|s| s.inputs.first())
            .map_or(0, Vec::len);
        let n_out = train
            .first()
            .and_then(|s| s.targets.first())
            .map_or(0, Vec::len);
        let inputs = train.iter().flat_map(|s| s.inputs.iter().cloned());
        let (input_mean, input_std) = mean_std(inputs, n_in);
        let residuals = train.iter().flat_map(|s| {
            (0..s.inputs.len()).flat_map(move |t| {
                let prior = skip.map(|k| k.apply(&s.inputs[t]));
                s.targets[t..(t + chunk).min(s.targets.len())]
                    .iter()
                    .map(move |y| match &prior {
                        Some(p) => y.iter().zip(p).map(|(a, b)| a - b).collect(),
                        None => y.clone(),
                    })
            })
        });
        let (output_mean, output_std) = mean_std(residuals, n_out);
        Self {
            input_mean,
            input_std,
            output_mean,
            output_std,
        }
    }

    /// Folds the scaling into `w` (trained in standardised units): afterwards `w` maps
    /// normalised inputs to normalised outputs as the scaled network did.
    pub fn fold(&self, w: &mut PolicyWeights) {
        let n_in = w.input_size;
        if let Some(first) = w.layers.first_mut() {
            for r in 0..first.b_ih.len() {
                let row = &mut first.w_ih[r * n_in..(r + 1) * n_in];
                let mut shift = 0.0f64;
                for (i, v) in row.iter_mut().enumerate() {
                    let s = f64::from(self.input_std[i]);
                    shift += f64::from(*v) * f64::from(self.input_mean[i]) / s;
                    *v = (f64::from(*v) / s) as f32;
                }
                first.b_ih[r] = (f64::from(first.b_ih[r]) - shift) as f32;
            }
        }
        let h = w.hidden_size;
        for o in 0..w.output_size {
            let s = self.output_std[o];
            for v in &mut w.linear_w[o * h..(o + 1) * h] {
                *v *= s;
            }
            w.linear_b[o] = w.linear_b[o] * s + self.output_mean[o];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::PolicyState;

    #[test]
    fn statistics_are_per_signal_and_of_the_residual() {
        let seq = Sequence {
            name: "a".into(),
            inputs: vec![vec![0.0, 0.5], vec![1.0, 0.5]],
            targets: vec![vec![2.0], vec![4.0]],
            current: vec![vec![0.0], vec![0.0]],
            weights: None,
        };
        let s = Scaling::from_data(std::slice::from_ref(&seq), None);
        assert_eq!(s.input_mean, vec![0.5, 0.5]);
        assert_eq!(
            s.input_std,
            vec![0.5, 1.0],
            "a constant input is left unscaled"
        );
        assert_eq!((s.output_mean[0], s.output_std[0]), (3.0, 1.0));
        // Skip y = 2 x0: residuals 2 and 2, constant.
        let skip = Skip {
            weight: vec![2.0, 0.0],
            bias: vec![0.0],
        };
        let r = Scaling::from_data(&[seq], Some(&skip));
        assert_eq!((r.output_mean[0], r.output_std[0]), (2.0, 1.0));
    }

    #[test]
    fn folded_weights_compute_what_the_scaled_network_computes() {
        let w = PolicyWeights::pseudo_random(3, 8, 2, 2, 9);
        let s = Scaling {
            input_mean: vec![0.3, 0.6, 0.1],
            input_std: vec![0.05, 0.2, 2.0],
            output_mean: vec![0.01, -0.4],
            output_std: vec![0.003, 0.5],
        };
        let mut folded = w.clone();
        s.fold(&mut folded);
        let (mut a, mut b) = (PolicyState::zeros(&w), PolicyState::zeros(&folded));
        for t in 0..20 {
            let x: Vec<f32> = (0..3)
                .map(|i| 0.2 + 0.03 * (t * (i + 1)) as f32 % 0.7)
                .collect();
            let z: Vec<f32> = (0..3)
                .map(|i| (x[i] - s.input_mean[i]) / s.input_std[i])
                .collect();
            let scaled: Vec<f32> = a
                .step(&w, &z)
                .iter()
                .enumerate()
                .map(|(o, y)| y * s.output_std[o] + s.output_mean[o])
                .collect();
            let got = b.step(&folded, &x);
            for (p, q) in scaled.iter().zip(&got) {
                assert!((p - q).abs() < 1e-5, "step {t}: {p} vs {q}");
            }
        }
    }
}
