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
    /// The arms kept moving before the run.
    #[error("the arms did not come to rest within {0:.0} s before the excitation (is someone holding the master?)")]
    NotAtRest(f64),
    /// Asked to stop before the run began.
    #[error("interrupted before the excitation began")]
    Interrupted,
}

/// Samples an arm must have been still for before the plan is made (ticks).
const REST_TICKS: usize = 300;
/// "Still": every joint of both arms within this range over [`REST_TICKS`] (rad).
const REST_RANGE_RAD: f64 = 0.002;
/// Longest wait for the arms to come to rest.
const REST_TIMEOUT: Duration = Duration::from_secs(15);

/// Whether both arms have been still over the last [`REST_TICKS`] samples: the range of each
/// joint since the last sample outside the band.
#[derive(Debug, Default)]
struct Stillness {
    low: [[f64; 3]; 2],
    high: [[f64; 3]; 2],
    count: usize,
}

impl Stillness {
    fn add(&mut self, s: &shared::frames::DeviceSample) {
        let q = [s.master_angle, s.slave_angle];
        if self.count == 0 {
            self.low = q;
            self.high = q;
        }
        let mut moved = false;
        for a in 0..2 {
            for i in 0..3 {
                self.low[a][i] = self.low[a][i].min(q[a][i]);
                self.high[a][i] = self.high[a][i].max(q[a][i]);
                moved |= self.high[a][i] - self.low[a][i] > REST_RANGE_RAD || !q[a][i].is_finite();
            }
        }
        if moved {
            self.low = q;
            self.high = q;
            self.count = 1;
        } else {
            self.count += 1;
        }
    }

    fn at_rest(&self) -> bool {
        self.count >= REST_TICKS
    }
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

    // The arms start unpowered (the device applies zero torque without commands): they may
    // still be falling to their rest, or be held. The plan starts from where they are once
    // they have been still for a while.
    let begin = Instant::now();
    let mut still = Stillness::default();
    let first = loop {
        ipc::wait_for_event(&sample_ready, IDLE_WAIT);
        let mut newest = None;
        while let Ok(Some(s)) = samples.receive() {
            let s = *s.payload();
            still.add(&s);
            newest = Some(s);
        }
        if newest.is_none() && begin.elapsed() > FIRST_SAMPLE {
            return Err(LiveError::NoDevice(FIRST_SAMPLE.as_secs_f64()));
        }
        if let Some(s) = newest.filter(|_| still.at_rest()) {
            break s;
        }
        if begin.elapsed() > REST_TIMEOUT {
            return Err(LiveError::NotAtRest(REST_TIMEOUT.as_secs_f64()));
        }
        if shutdown.requested() {
            return Err(LiveError::Interrupted);
        }
    };
    let plan = Plan::new(
        config,
        arms,
        program,
        [first.master_angle, first.slave_angle],
    )?;
    let mut excitation = Excitation::new(
        config,
        plan.clone(),
        shared::health_state::DeviceStatus::describe,
    );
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
