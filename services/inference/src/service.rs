//! The inference process's loop. It steps the policy on the states the virtual-time evaluation
//! steps on ([`PolicyRunner::steps_on`]: every policy period's last control state), waking just
//! after each is due (polling every control period until it has come), takes in every control
//! state published since the last wake-up and publishes one expiring
//! [`shared::frames::PolicyCommand`] per step. A wake-up later than a whole policy period steps
//! on the newest such state only, and counts the others as missed periods. A chunked policy
//! (model 3) publishes one [`shared::frames::PolicyChunk`] per step instead, which control
//! blends; a swap may change the kind (model 2 to 3 and back) and the period, as both give
//! master commands. Nothing here can
//! make control wait: control reads the newest command without blocking and falls back to safe
//! hold when it expires. Model requests go to the [`Loader`] thread; a model that passed its
//! checks is swapped in right after a step with a zero LSTM state (so that it reads the whole
//! of the next period), a refusal is answered at once, and every outcome is published as a
//! [`ModelStatus`] (again with every health frame, for late readers).

use crate::loader::{Loaded, Loader, Requirements};
use crate::runner::{PolicyRunner, StepError};
use onnx_policy::OrtPolicy;
use shared::clock::Clock;

use shared::frames::{ControlState, FrameHeader};
use shared::ipc::{self, Ipc, IpcError, CONTROL_STATE, MODEL_REQUEST, MODEL_STATUS};
use shared::loop_report::Counters;
use shared::model_frames::{model_result, ModelStatus};
use shared::service::Context;
use shared::timing::Window;
use shared::units::{nanos_from_seconds, Nanos};
use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Control states the loop can take in per step (three 20 ms periods at 1 kHz).
const STATE_BACKLOG: usize = 64;

/// Values of the inference health frame's `state` (in `shared`, which prints them).
pub use shared::health_state::inference_state;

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

/// Runs the loop with `policy` until the context's shutdown is raised.
pub fn run(ctx: &mut Context, policy: OrtPolicy, clock: &dyn Clock) -> Result<Summary, IpcError> {
    let ipc = Ipc::open(ctx.prefix(), "inference")?;
    let config = &ctx.config.clone();
    let shutdown = ctx.shutdown.clone();
    let states = ipc.buffered(CONTROL_STATE, STATE_BACKLOG)?;
    let commands = ipc.publisher(ipc::POLICY_COMMAND)?;
    let chunks = ipc.publisher(ipc::POLICY_CHUNK)?;
    let requests = ipc.buffered(MODEL_REQUEST, 8)?;
    let status_pub = ipc.publisher(MODEL_STATUS)?;

    let control_period = config.control.period_s;
    let meta = policy.metadata().clone();
    let required = Requirements {
        commands: shared::frames::model_kind::commands_of(meta.model_kind).unwrap_or(u32::MAX),
        control_period_s: control_period,
    };
    let library = config.inference.library().map(PathBuf::from);
    let loader = Loader::spawn(library, required).map_err(|e| IpcError::Open {
        what: "start the model loader thread",
        name: "inference-loader".into(),
        reason: e.to_string(),
    })?;
    let mut runner = PolicyRunner::new(policy, control_period, config.inference.expiry_s);
    runner.set_chunk_start(config.inference.chunk_start_s, control_period);
    let mut status = running_status(&runner, clock.now());
    let _ = status_pub.send_copy(status);
    tracing::info!(
        "inference: model {} ({:016x}), kind {}, every {} s",
        runner.policy().path().display(),
        runner.identity(),
        meta.model_kind,
        meta.policy_period_s
    );

    let tick = nanos_from_seconds(control_period);
    let mut report = ctx.report(&ipc, ctx.health_every(1), clock.now())?;
    let mut summary = Summary::default();
    let mut state_now = inference_state::NO_INPUT;
    let mut last_state_seq: Option<u64> = None;
    let mut last_state_at = clock.now();
    let mut batch = [ControlState::default(); STATE_BACKLOG];
    let mut wake = clock.now() + tick;
    // A finished request not yet answered.
    let mut ready: Option<Loaded> = None;
    // Answers it: swaps the model in or keeps the running one, and publishes the outcome.
    macro_rules! answer_ready {
        () => {
            if let Some(done) = ready.take() {
                let seq = status.header.seq + 1;
                status = answer(
                    &mut runner,
                    &loader,
                    done,
                    &status,
                    control_period,
                    clock.now(),
                );
                status.header = FrameHeader::new(seq, clock.now());
                match status.result {
                    model_result::LOADED => summary.swaps += 1,
                    _ => summary.rejected += 1,
                }
                let _ = status_pub.send_copy(status);
            }
        };
    }

    while !shutdown.requested() {
        clock.sleep_until(wake);
        let now = clock.now();
        report.lateness.record(now.saturating_sub(wake));

        while let Ok(Some(r)) = requests.receive() {
            let r = *r.payload();
            loader.request(r.request_id, PathBuf::from(r.path()));
        }
        // A refusal is answered at once; a model that passed waits for the end of a policy
        // period, so that it reads the whole of the next one (as a replay swapping between
        // two steps does).
        if ready.is_none() {
            ready = loader.finished();
        }
        if ready.as_ref().is_some_and(|d| d.result.is_err()) {
            answer_ready!();
        }

        // Every state since the last wake-up, in order.
        let mut n = 0;
        while let Ok(Some(received)) = states.receive() {
            if n < batch.len() {
                batch[n] = *received.payload();
                n += 1;
            }
        }
        if n > 0 {
            last_state_at = now;
        }
        let plan = plan_steps(runner.step_every(), &batch[..n]);
        summary.missed_periods += plan.skipped;
        for s in &batch[..n] {
            if last_state_seq.is_some_and(|last| s.header.seq <= last) {
                // Control restarted: its observers start afresh, so does the policy.
                runner.reset();
            }
            last_state_seq = Some(s.header.seq);
            runner.observe(s);
            if plan.step_on != Some(s.header.seq) {
                continue;
            }
            let start = clock.now();
            let stepped = if runner.chunked() {
                runner.step_chunk(start).map(|chunk| {
                    let _ = chunks.send_copy(chunk);
                })
            } else {
                runner.step(start).map(|command| {
                    let _ = commands.send_copy(command);
                })
            };
            match stepped {
                Ok(()) => {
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
            report.compute.record(took);
            summary.step_time.record(took);
            answer_ready!();
        }
        let policy_period = tick * runner.step_every();
        if now.saturating_sub(last_state_at) > policy_period {
            state_now = inference_state::NO_INPUT;
            // No period is ending: swap now.
            answer_ready!();
        }
        wake = next_wake(runner.step_every(), &batch[..n], tick, clock.now());

        if report.due(now) {
            report.publish(
                now,
                Counters {
                    state: state_now,
                    ticks: summary.steps,
                    missed_ticks: summary.missed_periods,
                    faults: summary.failed_steps + summary.rejected,
                },
            );
            // Again with every health frame: a late reader (`bilateral model show`) gets the
            // topic's history only when the publisher sends.
            let _ = status_pub.send_copy(status);
        }
    }
    Ok(summary)
}

/// Which state of a batch the policy steps on, and the policy periods the batch lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct StepPlan {
    /// `header.seq` of the state to step on: the newest of the batch that
    /// [`PolicyRunner::steps_on`] names.
    step_on: Option<u64>,
    /// Other states of the batch it names: a wake-up later than a whole policy period skips
    /// their steps (the newest input wins, as a late command would be of no use).
    skipped: u64,
}

/// The plan for `batch`, at a step every `every` control states.
fn plan_steps(every: u64, batch: &[ControlState]) -> StepPlan {
    let mut named = batch
        .iter()
        .filter(|s| crate::runner::steps_on(s.header.seq, every));
    let count = named.clone().count() as u64;
    StepPlan {
        step_on: named.next_back().map(|s| s.header.seq),
        skipped: count.saturating_sub(1),
    }
}

/// When to wake next: half a control period after the stamp of the next state the policy steps
/// on, counted from the newest state received (control publishes a state within a fraction of
/// a period of its sample's stamp); when none came this time, or that moment has passed, one
/// control period from now. Never later than a policy period and a control period from now.
fn next_wake(every: u64, batch: &[ControlState], tick: Nanos, now: Nanos) -> Nanos {
    let poll = now + tick;
    let Some(newest) = batch.last() else {
        return poll;
    };
    let to_next = match every - 1 - newest.header.seq % every {
        0 => every,
        n => n,
    };
    let expected = newest.header.stamp_ns + to_next * tick + tick / 2;
    if expected > now {
        expected.min(now + (every + 1) * tick)
    } else {
        poll
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn states(seqs: std::ops::Range<u64>) -> Vec<ControlState> {
        seqs.map(|seq| {
            let mut s = ControlState::default();
            s.header.seq = seq;
            s.header.stamp_ns = 5_000_000_000 + seq * 1_000_000;
            s
        })
        .collect()
    }

    #[test]
    fn a_batch_steps_on_its_newest_period_end_and_counts_the_others_as_missed() {
        // One state a wake-up: only the period's last state (seq 19, 39, ...) is stepped on.
        assert_eq!(plan_steps(20, &states(18..19)).step_on, None);
        assert_eq!(
            plan_steps(20, &states(19..20)),
            StepPlan {
                step_on: Some(19),
                skipped: 0
            }
        );
        // A few ms late: still that state, nothing lost.
        assert_eq!(plan_steps(20, &states(15..24)).step_on, Some(19));
        assert_eq!(plan_steps(20, &states(15..24)).skipped, 0);
        // Later than a policy period: the newest wins, the older one is missed.
        assert_eq!(
            plan_steps(20, &states(15..45)),
            StepPlan {
                step_on: Some(39),
                skipped: 1
            }
        );
        assert_eq!(plan_steps(20, &[]).step_on, None);
        // A model stepping every tick steps on every state: the newest of a batch.
        assert_eq!(
            plan_steps(1, &states(3..6)),
            StepPlan {
                step_on: Some(5),
                skipped: 2
            }
        );
    }

    #[test]
    fn it_wakes_just_after_the_next_period_end_is_stamped() {
        let tick = 1_000_000;
        let batch = states(19..20); // stamped 5.019 s, stepped on
        let now = 5_019_300_000;
        // The next is seq 39, stamped 20 ms later; half a period after it.
        assert_eq!(next_wake(20, &batch, tick, now), 5_039_500_000);
        // From a state in the middle of a period: its end, seq 39 again.
        assert_eq!(
            next_wake(20, &states(20..31), tick, 5_030_200_000),
            5_039_500_000
        );
        // Nothing came: poll a control period from now.
        assert_eq!(next_wake(20, &[], tick, now), now + tick);
        // The expected moment has passed (a late state): poll.
        assert_eq!(
            next_wake(20, &states(38..39), tick, 5_040_000_000),
            5_041_000_000
        );
        // Stamps of another clock far ahead: never later than a policy period from now.
        assert_eq!(next_wake(20, &batch, tick, 1_000), 1_000 + 21 * tick);
    }
}
