//! The excitation in a real-time loop of its own against the device process (the simulator,
//! the Touch arms, or the stand-in library, whatever `device.backend` says), in control's
//! place: it sleeps on the device's `SAMPLE_READY` event, steps the [`Excitation`] on every
//! sample waiting, in order, publishes each answer on the command hop and wakes the device,
//! exactly as control does. Control must not run at the same time (the caller checks). The
//! loop records every row into a buffer reserved before it starts and never allocates, locks
//! or blocks beyond the bounded event wait; only a stop's message is worded (allocated) once,
//! when the run stops. Progress goes out through atomics for a progress bar in another
//! thread. The fit happens afterwards, on the buffer.

use crate::excitation::{Excitation, Row, Run, Status, StopReason};
use crate::plan::{ArmSet, Plan, PlanError, Program};
use shared::config::Config;
use shared::frames::{FrameHeader, TorqueCommand};
use shared::ipc::{
    self, Ipc, IpcError, COMMAND_READY, COMMAND_TO_DEVICE, LOOP_BACKLOG, SAMPLE_READY,
    SAMPLE_TO_CONTROL,
};
use shared::shutdown::Shutdown;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// How a run's progress is shown: ticks done of ticks expected, updated every tick.
#[derive(Debug, Default)]
pub struct Progress {
    /// Ticks stepped.
    pub done: AtomicU64,
    /// Ticks the run lasts if nothing stops it (0 until planned).
    pub total: AtomicU64,
}

/// Why a live run could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// iceoryx2 could not be opened.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The device sent nothing.
    #[error("no sample from the device within {0:.1} s: is it running under this prefix?")]
    NoDevice(f64),
    /// The plan was refused before anything moved.
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// Longest wait on the sample event before the loop checks its flags (and the device's
/// silence) again.
const IDLE_WAIT: Duration = Duration::from_millis(20);
/// A device silent this long stops the run.
const SILENT_AFTER: Duration = Duration::from_millis(250);
/// How long to wait for the device's first sample.
const FIRST_SAMPLE: Duration = Duration::from_secs(5);

/// Runs `program` for `arms` against the device process under `prefix`: planned from the
/// device's first sample, then stepped on every sample until it ends, stops, or `shutdown`
/// is raised (which stops it as an interruption, held and released).
pub fn run(
    config: &Config,
    prefix: &str,
    arms: ArmSet,
    program: Program,
    progress: &Progress,
    shutdown: &Shutdown,
) -> Result<Run, LiveError> {
    let ipc = Ipc::open(prefix, "identify")?;
    let samples = ipc.buffered(SAMPLE_TO_CONTROL, LOOP_BACKLOG)?;
    let to_device = ipc.publisher(COMMAND_TO_DEVICE)?;
    let command_ready = ipc.notifier(COMMAND_READY)?;
    let sample_ready = ipc.listener(SAMPLE_READY)?;

    // The first sample (the newest, if several wait) says where the arms are.
    let begin = Instant::now();
    let first = loop {
        ipc::wait_for_event(&sample_ready, IDLE_WAIT);
        if let Some(s) = ipc::take_newest(&samples) {
            break s;
        }
        if begin.elapsed() > FIRST_SAMPLE || shutdown.requested() {
            return Err(LiveError::NoDevice(FIRST_SAMPLE.as_secs_f64()));
        }
    };
    let plan = Plan::new(
        config,
        arms,
        program,
        [first.master_angle, first.slave_angle],
    )?;
    let mut excitation = Excitation::new(config, plan.clone(), device::service::describe_status);
    let capacity = excitation.expected_ticks() as usize + 1024;
    let mut rows: Vec<Row> = Vec::with_capacity(capacity);
    progress
        .total
        .store(excitation.expected_ticks(), Ordering::Relaxed);

    let mut last_sample = Instant::now();
    let status = 'run: loop {
        ipc::wait_for_event(&sample_ready, IDLE_WAIT);
        let mut any = false;
        while let Ok(Some(sample)) = samples.receive() {
            let sample = *sample.payload();
            if sample.header.seq <= first.header.seq {
                continue; // the one planned from, or older
            }
            any = true;
            if shutdown.requested() {
                let t = excitation.elapsed_s();
                excitation.stop(StopReason::Interrupted { time_s: t });
            }
            if rows.len() == rows.capacity() {
                let t = excitation.elapsed_s();
                excitation.stop(StopReason::RecordFull { time_s: t });
            }
            let step = excitation.step(&sample);
            let command = TorqueCommand {
                header: FrameHeader::new(step.row.tick, sample.header.stamp_ns),
                sample_seq: sample.header.seq,
                master_torque: step.torque[0],
                slave_torque: step.torque[1],
            };
            let _ = to_device.send_copy(command);
            let _ = command_ready.notify();
            if rows.len() < rows.capacity() {
                rows.push(step.row);
            }
            progress.done.store(excitation.ticks(), Ordering::Relaxed);
            if step.status != Status::Running {
                break 'run step.status;
            }
        }
        let now = Instant::now();
        if any {
            last_sample = now;
        } else if now.duration_since(last_sample) > SILENT_AFTER {
            let t = excitation.elapsed_s();
            excitation.stop(StopReason::Silent {
                ms: now.duration_since(last_sample).as_secs_f64() * 1e3,
                time_s: t,
            });
            // A silent device gets no more samples to step on: the run ends here.
            break 'run Status::Stopped(StopReason::Silent {
                ms: now.duration_since(last_sample).as_secs_f64() * 1e3,
                time_s: t,
            });
        } else if shutdown.requested() && excitation.ticks() == 0 {
            break 'run Status::Stopped(StopReason::Interrupted { time_s: 0.0 });
        }
    };
    Ok(Run { plan, rows, status })
}
