//! The fault matrix's own witness: a thread with its own iceoryx2 node that records every
//! device sample, torque command, control state and health frame while a case runs, so the
//! verdict does not depend on the logger (which may be the victim).

use shared::frames::{ControlState, DeviceSample, Health, TorqueCommand};
use shared::ipc::{Ipc, CONTROL_STATE, DEVICE_SAMPLE, HEALTH, TORQUE_COMMAND};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// What the witness saw.
#[derive(Debug, Default, Clone)]
pub struct Seen {
    /// Device samples, in arrival order.
    pub samples: Vec<DeviceSample>,
    /// Torque commands.
    pub commands: Vec<TorqueCommand>,
    /// Control states.
    pub states: Vec<ControlState>,
    /// Health frames of every service.
    pub health: Vec<Health>,
}

/// A running witness.
#[derive(Debug)]
pub struct Witness {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Result<Seen, String>>,
}

impl Witness {
    /// Starts recording under `prefix`.
    pub fn start(prefix: &str) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let prefix = prefix.to_owned();
        let thread = std::thread::spawn(move || -> Result<Seen, String> {
            let ipc = Ipc::open(&prefix, "fault-witness").map_err(|e| e.to_string())?;
            let e = |e: shared::ipc::IpcError| e.to_string();
            let samples = ipc.recording(DEVICE_SAMPLE).map_err(e)?;
            let commands = ipc.recording(TORQUE_COMMAND).map_err(e)?;
            let states = ipc.recording(CONTROL_STATE).map_err(e)?;
            let health = ipc.recording(HEALTH).map_err(e)?;
            let mut seen = Seen::default();
            while !flag.load(Ordering::Relaxed) {
                while let Ok(Some(s)) = samples.receive() {
                    seen.samples.push(*s.payload());
                }
                while let Ok(Some(s)) = commands.receive() {
                    seen.commands.push(*s.payload());
                }
                while let Ok(Some(s)) = states.receive() {
                    seen.states.push(*s.payload());
                }
                while let Ok(Some(s)) = health.receive() {
                    seen.health.push(*s.payload());
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            Ok(seen)
        });
        Self { stop, thread }
    }

    /// Stops recording and returns what was seen.
    pub fn finish(self) -> Result<Seen, String> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .join()
            .map_err(|_| "the witness thread panicked".to_owned())?
    }
}
