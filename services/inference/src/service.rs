//! The inference process's loop. Every policy period (absolute deadlines on the monotonic
//! clock) it takes in every control state published since the last step, steps the policy and
//! publishes one expiring [`shared::frames::PolicyCommand`]. Nothing here can make control wait:
//! control reads the newest command without blocking and falls back to safe hold when it
//! expires. Model requests go to the [`Loader`] thread; a model that passed its checks is
//! swapped in at a step boundary with a zero LSTM state, and every outcome is published as a
//! [`ModelStatus`] (again with every health frame, for late readers).

use crate::loader::{Loaded, Loader, Requirements};
use crate::runner::{PolicyRunner, StepError};
use onnx_policy::OrtPolicy;
use shared::clock::Clock;
use shared::config::Config;
use shared::frames::{service_id, FrameHeader, Health};
use shared::ipc::{self, Ipc, IpcError, CONTROL_STATE, HEALTH, MODEL_REQUEST, MODEL_STATUS};
use shared::model_frames::{model_result, ModelStatus};
use shared::shutdown::Shutdown;
use shared::timing::Window;
use shared::units::nanos_from_seconds;
use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Control states the loop can take in per step (three 20 ms periods at 1 kHz).
const STATE_BACKLOG: usize = 64;

/// Values of the inference health frame's `state`.
pub mod inference_state {
    /// Stepping the policy and publishing commands.
    pub const RUNNING: u32 = 1;
    /// No control state arrived in the last period: nothing published.
    pub const NO_INPUT: u32 = 2;
    /// The last step failed (input or output not finite, ONNX Runtime error).
    pub const STEP_FAILED: u32 = 3;
}

/// Describes the inference health state for logs.
pub fn describe_state(state: u32) -> String {
    match state {
        inference_state::RUNNING => "running".into(),
        inference_state::NO_INPUT => "no control states".into(),
        inference_state::STEP_FAILED => "policy step failed".into(),
        other => format!("unknown state {other}"),
    }
}

/// What a run of the loop did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// Commands published.
    pub steps: u64,
    /// Policy periods whose deadline had already passed when the loop got to them.
    pub missed_periods: u64,
    /// Steps that failed.
    pub failed_steps: u64,
    /// Models swapped in.
    pub swaps: u64,
    /// Model requests refused.
    pub rejected: u64,
    /// Compute time of every step (input mean, ONNX Runtime, denormalisation, publishing).
    pub step_time: Window,
}

/// Runs the loop under `prefix` with `policy` until `shutdown` is raised.
pub fn run(
    config: &Config,
    policy: OrtPolicy,
    prefix: &str,
    clock: &dyn Clock,
    shutdown: &Shutdown,
) -> Result<Summary, IpcError> {
    let ipc = Ipc::open(prefix, "inference")?;
    let states = ipc.buffered(CONTROL_STATE, STATE_BACKLOG)?;
    let commands = ipc.publisher(ipc::POLICY_COMMAND)?;
    let requests = ipc.buffered(MODEL_REQUEST, 8)?;
    let status_pub = ipc.publisher(MODEL_STATUS)?;
    let health = ipc.publisher(HEALTH)?;

    let control_period = config.control.period_s;
    let meta = policy.metadata().clone();
    let required = Requirements {
        model_kind: meta.model_kind,
        policy_period_s: meta.policy_period_s,
    };
    let library = config.inference.library().map(PathBuf::from);
    let loader = Loader::spawn(library, required).map_err(|e| IpcError::Open {
        what: "start the model loader thread",
        name: "inference-loader".into(),
        reason: e.to_string(),
    })?;
    let mut runner = PolicyRunner::new(policy, control_period, config.inference.expiry_s);
    let mut status = running_status(&runner, clock.now());
    let _ = status_pub.send_copy(status);
    tracing::info!(
        "inference: model {} ({:016x}), kind {}, every {} s",
        runner.policy().path().display(),
        runner.identity(),
        meta.model_kind,
        meta.policy_period_s
    );

    let period = nanos_from_seconds(meta.policy_period_s);
    let health_every = nanos_from_seconds(config.runtime.health_period_s);
    let mut summary = Summary::default();
    let mut compute = Window::new();
    let mut lateness = Window::new();
    let mut state_now = inference_state::NO_INPUT;
    let mut last_state_seq: Option<u64> = None;
    let mut health_seq = 0u64;
    let mut next_health = clock.now() + health_every;
    let mut deadline = clock.now() + period;

    while !shutdown.requested() {
        clock.sleep_until(deadline);
        let now = clock.now();
        lateness.record(now.saturating_sub(deadline));
        deadline += period;
        if deadline <= now {
            let behind = (now - deadline) / period + 1;
            summary.missed_periods += behind;
            deadline += behind * period;
        }

        while let Ok(Some(r)) = requests.receive() {
            let r = *r.payload();
            loader.request(r.request_id, PathBuf::from(r.path()));
        }
        if let Some(done) = loader.finished() {
            let seq = status.header.seq + 1;
            status = answer(&mut runner, &loader, done, &status, control_period, now);
            status.header = FrameHeader::new(seq, now);
            match status.result {
                model_result::LOADED => summary.swaps += 1,
                _ => summary.rejected += 1,
            }
            let _ = status_pub.send_copy(status);
        }

        let mut fresh = false;
        while let Ok(Some(received)) = states.receive() {
            let s = *received.payload();
            drop(received);
            if last_state_seq.is_some_and(|last| s.header.seq <= last) {
                // Control restarted: its observers start afresh, so does the policy.
                runner.reset();
            }
            last_state_seq = Some(s.header.seq);
            runner.observe(&s);
            fresh = true;
        }

        if fresh {
            let start = clock.now();
            match runner.step(start) {
                Ok(command) => {
                    let _ = commands.send_copy(command);
                    summary.steps += 1;
                    state_now = inference_state::RUNNING;
                }
                Err(e) => {
                    summary.failed_steps += 1;
                    if state_now != inference_state::STEP_FAILED {
                        tracing::warn!("inference: step failed, LSTM state reset: {e}");
                    }
                    if !matches!(e, StepError::NoInput | StepError::NonFiniteInput) {
                        runner.reset();
                    }
                    state_now = inference_state::STEP_FAILED;
                }
            }
            let took = clock.now() - start;
            compute.record(took);
            summary.step_time.record(took);
        } else {
            state_now = inference_state::NO_INPUT;
        }

        if now >= next_health {
            let frame = Health {
                header: FrameHeader::new(health_seq, now),
                service: service_id::INFERENCE,
                state: state_now,
                ticks: summary.steps,
                missed_ticks: summary.missed_periods,
                faults: summary.failed_steps + summary.rejected,
                compute: compute.stats(),
                lateness: lateness.stats(),
                ..Health::default()
            };
            let _ = health.send_copy(frame);
            // Again with every health frame: a late reader (`bilateral model show`) gets the
            // topic's history only when the publisher sends.
            let _ = status_pub.send_copy(status);
            health_seq += 1;
            next_health = now + health_every;
            compute.reset();
            lateness.reset();
        }
    }
    Ok(summary)
}

/// Swaps in a model that passed, or reports why it did not; the status to publish.
fn answer(
    runner: &mut PolicyRunner,
    loader: &Loader,
    done: Loaded,
    previous: &ModelStatus,
    control_period: f64,
    now: u64,
) -> ModelStatus {
    match done.result {
        Ok(policy) => {
            let old = runner.replace_policy(policy, control_period);
            let old_identity = old.identity();
            loader.dispose(old);
            tracing::info!(
                "inference: swapped model {:016x} for {} ({:016x}), checked in {:.1} ms (request {})",
                old_identity,
                done.path.display(),
                runner.identity(),
                done.took.as_secs_f64() * 1e3,
                done.request_id
            );
            let mut status = running_status(runner, now);
            status.request_id = done.request_id;
            status.result = model_result::LOADED;
            status
        }
        Err(e) => {
            tracing::warn!(
                "inference: refused {} (request {}): {e}; model {:016x} keeps running",
                done.path.display(),
                done.request_id,
                runner.identity()
            );
            // The running model is unchanged; only the request's outcome is new.
            let mut status = *previous;
            status.request_id = done.request_id;
            status.result = model_result::REJECTED;
            status.set_reason(&e.to_string());
            status
        }
    }
}

fn running_status(runner: &PolicyRunner, now: u64) -> ModelStatus {
    let mut s = ModelStatus {
        header: FrameHeader::new(0, now),
        model_hash: runner.identity(),
        since_ns: now,
        since_unix_ms: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or(Duration::ZERO)
            .as_millis() as u64,
        model_kind: runner.policy().metadata().model_kind,
        ..ModelStatus::default()
    };
    s.set_path(&runner.policy().path().display().to_string());
    s
}
