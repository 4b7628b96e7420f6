//! The policy's pure core: control states in, policy commands out, no clock and no I/O.
//!
//! [`PolicyRunner`] keeps the model's inputs (read by name from each control state: the slave's
//! angle, velocity and reaction torque, or fewer, as the model's metadata lists them) over the
//! last policy period (the model was trained on the mean over the period ending at each step
//! when its metadata says `input_mean_over_period`, on the newest state otherwise), normalises that input with the ranges in the model's metadata,
//! steps the LSTM with its carried state and denormalises the output into a [`PolicyCommand`]
//! stamped with the newest state's sequence number and stamp, the moment it is for (that stamp
//! plus the model's horizon: control applies it then, see `control::policy_schedule`), the
//! model's identity and kind, and an expiry.
//! The inference process and the virtual-time evaluation both drive it, and both step it on
//! the same states: [`PolicyRunner::steps_on`] names them by sequence number (every policy
//! period's last control state), so the network sees in real time the inputs it was evaluated
//! on, whenever the inference process happens to wake.

use onnx_policy::{OrtPolicy, RuntimeError};
use shared::frames::{ControlState, FrameHeader, PolicyChunk, PolicyCommand};
use shared::units::{all_finite, nanos_from_seconds, Nanos};

/// Why a step gave no command.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// No control state has been observed since the start or the last reset.
    #[error("no control state observed yet")]
    NoInput,
    /// [`PolicyRunner::step_chunk`] on a model that gives one command a step.
    #[error("the model is not chunked (model 3); step it one command at a time")]
    NotChunked,
    /// Assisted autonomy asked of a model that does not give the master's commands.
    #[error(
        "assisted autonomy needs a policy of the master's commands (model 2 or 3), not model {0}"
    )]
    NotMasterCommands(u32),
    /// Control refused a chunk (the virtual-time evaluation's blend).
    #[error("control refused the chunk: {0}")]
    Chunk(String),
    /// The input (mean of the observed states) is not finite.
    #[error("the control states hold a non-finite value")]
    NonFiniteInput,
    /// ONNX Runtime failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The network produced NaN or infinity.
    #[error("output {index} of the model is {value}")]
    NonFiniteOutput {
        /// Index of the output.
        index: usize,
        /// The value.
        value: f32,
    },
}

/// A loaded policy with its input window and command numbering.
pub struct PolicyRunner {
    policy: OrtPolicy,
    identity: u64,
    span: usize,
    /// Control periods per policy period: the runner steps on every `step_every`-th state.
    step_every: u64,
    window: Window,
    /// `header.seq` and `header.stamp_ns` of the newest observed state.
    newest_state: Option<(u64, Nanos)>,
    x: Vec<f32>,
    /// Number of the next command, and of the next chunk (each topic counts its own frames).
    seq: u64,
    chunk_seq: u64,
    expiry_ns: Nanos,
    /// Control ticks after its input from which a chunk counts (see
    /// [`PolicyRunner::set_chunk_start`]).
    chunk_start_ticks: u64,
    /// Model 3: the normalised inputs of its last `window_steps` steps, oldest first.
    history: Vec<f32>,
    /// Steps in `history` so far (before the first, it is padded with the first step's input).
    history_filled: usize,
}

/// How long after its input a chunk counts unless set otherwise (`inference.chunk_start_s`'s
/// default) (s).
pub const DEFAULT_CHUNK_START_S: f64 = 0.02;

fn chunk_start_ticks(seconds: f64, control_period_s: f64) -> u64 {
    (seconds / control_period_s).round().max(0.0) as u64
}

/// Commands in a chunk at most (model 3's `chunk_steps`), as a [`PolicyChunk`] holds.
pub const MAX_CHUNK_STEPS: usize = shared::frames::MAX_CHUNK_STEPS;

/// The inputs of the last `span` control states, in a ring of fixed size (no allocation per
/// state).
#[derive(Debug, Clone)]
struct Window {
    values: Vec<f64>,
    inputs: usize,
    span: usize,
    next: usize,
    filled: usize,
}

impl Window {
    fn new(inputs: usize, span: usize) -> Self {
        Self {
            values: vec![0.0; inputs * span],
            inputs,
            span,
            next: 0,
            filled: 0,
        }
    }

    fn clear(&mut self) {
        self.next = 0;
        self.filled = 0;
    }

    /// The slot the next state's inputs go into; it counts as filled from now.
    fn push(&mut self) -> &mut [f64] {
        let at = self.next * self.inputs;
        self.next = (self.next + 1) % self.span;
        self.filled = (self.filled + 1).min(self.span);
        &mut self.values[at..at + self.inputs]
    }

    /// Mean of input `i` over the filled slots (NaN when empty).
    fn mean(&self, i: usize) -> f64 {
        let sum: f64 = (0..self.filled)
            .map(|slot| {
                let newest_first = (self.next + self.span - 1 - slot) % self.span;
                self.values[newest_first * self.inputs + i]
            })
            .sum();
        sum / self.filled as f64
    }
}

/// Whether a policy stepping every `every` control states steps on the state numbered
/// `state_seq`: the last of each policy period, counted from control's first state (seq 0).
pub fn steps_on(state_seq: u64, every: u64) -> bool {
    (state_seq + 1).is_multiple_of(every.max(1))
}

#[cfg(test)]
#[test]
fn the_first_step_reads_a_whole_period() {
    let named: Vec<u64> = (0..70).filter(|&s| steps_on(s, 20)).collect();
    assert_eq!(named, [19, 39, 59]);
    assert!((0..5).all(|s| steps_on(s, 1)));
    assert!(steps_on(0, 0), "a zero period steps every state");
}

/// Control periods in a policy period (at least one).
/// Values of model 3's input window (none for an LSTM).
fn history_len(meta: &onnx_policy::PolicyMetadata) -> usize {
    meta.chunk.map_or(0, |c| c.window_steps * meta.inputs.len())
}

fn periods_per_step(policy_period_s: f64, control_period_s: f64) -> u64 {
    ((policy_period_s / control_period_s).round() as u64).max(1)
}

/// Control states averaged into one input: a whole policy period's, or the newest.
fn span(mean_over_period: bool, policy_period_s: f64, control_period_s: f64) -> usize {
    if mean_over_period {
        periods_per_step(policy_period_s, control_period_s) as usize
    } else {
        1
    }
}

impl std::fmt::Debug for PolicyRunner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyRunner")
            .field("path", &self.policy.path())
            .field("identity", &format_args!("{:016x}", self.identity))
            .field("span", &self.span)
            .finish_non_exhaustive()
    }
}

impl PolicyRunner {
    /// A runner for `policy` on control states every `control_period_s`; its commands expire
    /// `expiry_s` after the step that made them.
    pub fn new(policy: OrtPolicy, control_period_s: f64, expiry_s: f64) -> Self {
        let meta = policy.metadata();
        let span = span(
            meta.input_mean_over_period,
            meta.policy_period_s,
            control_period_s,
        );
        let identity = policy.identity();
        let inputs = meta.inputs.len();
        let history = vec![0.0; history_len(meta)];
        Self {
            step_every: periods_per_step(meta.policy_period_s, control_period_s),
            policy,
            identity,
            span,
            window: Window::new(inputs, span),
            newest_state: None,
            x: vec![0.0; inputs],
            seq: 0,
            chunk_seq: 0,
            expiry_ns: nanos_from_seconds(expiry_s),
            chunk_start_ticks: chunk_start_ticks(DEFAULT_CHUNK_START_S, control_period_s),
            history,
            history_filled: 0,
        }
    }

    /// Chunks count from `seconds` after their input (`inference.chunk_start_s`): the rows of
    /// a chunk for earlier moments are dropped. Keep it at the moment the evaluation's steps
    /// arrive, so that both blend each chunk from the same tick.
    pub fn set_chunk_start(&mut self, seconds: f64, control_period_s: f64) {
        self.chunk_start_ticks = chunk_start_ticks(seconds, control_period_s);
    }

    /// The model.
    pub fn policy(&self) -> &OrtPolicy {
        &self.policy
    }

    /// The model's identity as carried in its commands.
    pub fn identity(&self) -> u64 {
        self.identity
    }

    /// Control states averaged into one input.
    pub fn span(&self) -> usize {
        self.span
    }

    /// Whether the policy steps on the control state numbered `state_seq`: the last state of
    /// each policy period, counted from control's first (seq 0), so the first step reads states
    /// 0 to `step_every - 1`. The virtual-time evaluation steps on these states, and so does
    /// the inference process, as soon as each arrives.
    pub fn steps_on(&self, state_seq: u64) -> bool {
        steps_on(state_seq, self.step_every)
    }

    /// Control periods per policy step.
    pub fn step_every(&self) -> u64 {
        self.step_every
    }

    /// Puts `policy` in charge from the next step, with a zero LSTM state, keeping the command
    /// numbering and the input window (emptied if the new model reads other inputs or averages
    /// over another span); returns the model it replaces.
    pub fn replace_policy(&mut self, mut policy: OrtPolicy, control_period_s: f64) -> OrtPolicy {
        policy.reset();
        let meta = policy.metadata();
        let span = span(
            meta.input_mean_over_period,
            meta.policy_period_s,
            control_period_s,
        );
        self.step_every = periods_per_step(meta.policy_period_s, control_period_s);
        // A model that reads other inputs, or over another span, starts with an empty window.
        if span != self.span || policy.input_map() != self.policy.input_map() {
            self.span = span;
            self.window = Window::new(meta.inputs.len(), span);
            self.newest_state = None;
        }
        self.x = vec![0.0; meta.inputs.len()];
        self.history = vec![0.0; history_len(meta)];
        self.history_filled = 0;
        self.identity = policy.identity();
        std::mem::replace(&mut self.policy, policy)
    }

    /// Forgets the input window and zeroes the LSTM state (a new episode, a new model, or the
    /// control process restarted). Command numbering continues.
    pub fn reset(&mut self) {
        self.window.clear();
        self.newest_state = None;
        self.history_filled = 0;
        self.policy.reset();
    }

    /// Whether the model is chunked (model 3): step it with [`PolicyRunner::step_chunk`].
    pub fn chunked(&self) -> bool {
        self.policy.metadata().chunk.is_some()
    }

    /// One step of a chunked policy at `now_ns`: the step's input (as [`PolicyRunner::step`]
    /// makes it) joins the window of the last `window_steps` steps (padded with the first
    /// step's input until that many were taken), and the network's chunk is returned in SI
    /// units, its first command for the tick one policy period after the newest state's, or
    /// from the chunk start on ([`PolicyRunner::set_chunk_start`]), the earlier rows dropped.
    /// Errors as [`PolicyRunner::step`] does; a model that is not chunked is refused.
    pub fn step_chunk(&mut self, now_ns: Nanos) -> Result<PolicyChunk, StepError> {
        let (state_seq, state_stamp_ns) = self.newest_state.ok_or(StepError::NoInput)?;
        let meta = self.policy.metadata();
        let Some(shape) = meta.chunk else {
            return Err(StepError::NotChunked);
        };
        let n = meta.inputs.len();
        for (i, signal) in meta.inputs.iter().enumerate() {
            self.x[i] = signal.normalise(self.window.mean(i)) as f32;
        }
        if !self.x.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteInput);
        }
        if self.history_filled == 0 {
            for row in self.history.chunks_mut(n) {
                row.copy_from_slice(&self.x);
            }
        } else {
            self.history.copy_within(n.., 0);
            let at = self.history.len() - n;
            self.history[at..].copy_from_slice(&self.x);
        }
        self.history_filled = (self.history_filled + 1).min(shape.window_steps);
        let kind = meta.model_kind;
        let len = shape.chunk_steps.min(MAX_CHUNK_STEPS);
        let mut buffer = [0.0f32; MAX_CHUNK_STEPS * 9];
        let out = {
            let out = self.policy.step(&self.history)?;
            let n = out.len().min(buffer.len());
            buffer[..n].copy_from_slice(&out[..n]);
            &buffer[..n]
        };
        if let Some(index) = out.iter().position(|v| !v.is_finite()) {
            return Err(StepError::NonFiniteOutput {
                index,
                value: out[index],
            });
        }
        let outputs = &self.policy.metadata().outputs;
        let m = outputs.len();
        // Row k is for (k + 1) policy periods after the input; the chunk starts at the first
        // row at or after the chunk start (the last row at least).
        let every = self.step_every;
        let skip = (self.chunk_start_ticks.div_ceil(every).max(1) - 1)
            .min((len as u64).saturating_sub(1)) as usize;
        let len = len - skip;
        let mut values = [[0.0; 9]; MAX_CHUNK_STEPS];
        for (k, row) in values.iter_mut().take(len).enumerate() {
            for (j, signal) in outputs.iter().enumerate().take(9) {
                row[j] = signal.denormalise(f64::from(out[(k + skip) * m + j]));
            }
        }
        let chunk = PolicyChunk {
            header: FrameHeader::new(self.chunk_seq, now_ns),
            state_seq,
            state_stamp_ns,
            first_tick: state_seq + (skip as u64 + 1) * every,
            step_ticks: self.step_every,
            expiry_ns: now_ns.saturating_add(self.expiry_ns),
            model_hash: self.identity,
            model_kind: kind,
            len: len as u32,
            values,
        };
        self.chunk_seq += 1;
        Ok(chunk)
    }

    /// Takes in one control state (call it for every state, in order).
    pub fn observe(&mut self, state: &ControlState) {
        let slot = self.window.push();
        self.policy.input_map().read(state, slot);
        self.newest_state = Some((state.header.seq, state.header.stamp_ns));
    }

    /// The normalised input of the last step, as the network received it.
    pub fn last_input(&self) -> &[f32] {
        &self.x
    }

    /// `header.seq` of the newest observed state.
    pub fn newest_state(&self) -> Option<u64> {
        self.newest_state.map(|(seq, _)| seq)
    }

    /// One policy step at `now_ns` on the states observed so far (the mean of the last period's,
    /// or the newest): the command to publish. A refused input leaves the LSTM state as it was;
    /// after a failed or non-finite network step the caller should [`PolicyRunner::reset`].
    pub fn step(&mut self, now_ns: Nanos) -> Result<PolicyCommand, StepError> {
        let (state_seq, state_stamp_ns) = self.newest_state.ok_or(StepError::NoInput)?;
        let meta = self.policy.metadata();
        let horizon_ns = nanos_from_seconds(meta.horizon_s);
        for (i, signal) in meta.inputs.iter().enumerate() {
            self.x[i] = signal.normalise(self.window.mean(i)) as f32;
        }
        if !self.x.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteInput);
        }
        let kind = meta.model_kind;
        let mut y = [0.0f32; 9];
        let out = self.policy.step(&self.x)?;
        let n = out.len().min(9);
        y[..n].copy_from_slice(&out[..n]);
        if let Some(index) = y[..n].iter().position(|v| !v.is_finite()) {
            return Err(StepError::NonFiniteOutput {
                index,
                value: y[index],
            });
        }
        let mut values = [0.0; 9];
        for ((v, y), signal) in values
            .iter_mut()
            .zip(&y[..n])
            .zip(&self.policy.metadata().outputs)
        {
            *v = signal.denormalise(f64::from(*y));
        }
        debug_assert!(all_finite(&values));
        let command = PolicyCommand {
            header: FrameHeader::new(self.seq, now_ns),
            state_seq,
            state_stamp_ns,
            due_ns: state_stamp_ns.saturating_add(horizon_ns),
            expiry_ns: now_ns.saturating_add(self.expiry_ns),
            model_hash: self.identity,
            model_kind: kind,
            reserved: 0,
            values,
        };
        self.seq += 1;
        Ok(command)
    }
}

#[cfg(test)]
mod chunk_start_tests {
    use super::*;

    #[test]
    fn a_chunk_starts_at_the_chunk_start_with_the_earlier_rows_dropped() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/model3.onnx");
        let open = || OrtPolicy::open(&path, None).unwrap_or_else(|e| panic!("{e}"));
        let (mut all, mut late) = (
            PolicyRunner::new(open(), 0.001, 0.06),
            PolicyRunner::new(open(), 0.001, 0.06),
        );
        // From one period on: every row; from 20 ms (the default): row 0 dropped.
        all.set_chunk_start(0.01, 0.001);
        let mut state = ControlState::default();
        for seq in 0..10 {
            state.header.seq = seq;
            state.header.stamp_ns = seq * 1_000_000;
            state.slave.angle = [0.01 * seq as f64, 0.3, 0.3];
            all.observe(&state);
            late.observe(&state);
        }
        let (a, b) = (all.step_chunk(0).unwrap(), late.step_chunk(0).unwrap());
        assert_eq!((a.first_tick, a.len), (19, 10));
        assert_eq!((b.first_tick, b.len), (29, 9));
        assert_eq!(a.step_ticks, 10);
        assert_eq!(&a.values[1..10], &b.values[..9]);
        assert_eq!(b.values[9], [0.0; 9], "zeros past len");
        // Never past the last row.
        all.set_chunk_start(0.5, 0.001);
        all.reset();
        all.observe(&state);
        let c = all.step_chunk(0).unwrap();
        assert_eq!((c.first_tick, c.len), (9 + 100, 1));
    }
}
