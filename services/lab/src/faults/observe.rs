//! The fault matrix's own recorder: a thread with its own iceoryx2 node that records every
//! device sample, torque command, control state and health frame while a case runs, so the
//! verdict does not depend on the logger (which may be the victim). Beside it runs the timing
//! witness (`shared::witness`), so the verdict can tell the host's lateness from the runtime's.

use shared::frames::{ControlState, DeviceSample, Health, LoopProfile, TorqueCommand};
use shared::ipc::{Ipc, COMMAND_TO_DEVICE, CONTROL_STATE, DEVICE_SAMPLE, HEALTH, LOOP_PROFILE};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// What the recorder saw.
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
    /// Loop profiles of device and control.
    pub profiles: Vec<LoopProfile>,
    /// The timing witness of the same run beside the device (its CPU and priority).
    pub witness: shared::witness::Record,
    /// The timing witness beside control (its CPU and priority).
    pub control_witness: shared::witness::Record,
}

impl Seen {
    /// The stamp of service `id`'s first health frame stamped at or after `from`.
    pub fn first_health(&self, id: u32, from: u64) -> Option<u64> {
        self.health
            .iter()
            .filter(|h| h.service == id && h.header.stamp_ns >= from)
            .map(|h| h.header.stamp_ns)
            .min()
    }
}

/// A running recorder, with its timing witness.
#[derive(Debug)]
pub struct Recorder {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Result<Seen, String>>,
    witness: Option<shared::witness::Witness>,
    control_witness: Option<shared::witness::Witness>,
}

impl Recorder {
    /// Starts recording under `prefix`, and two timing witnesses: beside the device (its
    /// period, priority and CPU) and beside control, from
    /// [`shared::witness::Settings::beside_loops`].
    pub fn start(
        prefix: &str,
        (witness, control_witness): (shared::witness::Settings, shared::witness::Settings),
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let prefix = prefix.to_owned();
        let thread = std::thread::spawn(move || -> Result<Seen, String> {
            let ipc = Ipc::open(&prefix, "fault-recorder").map_err(|e| e.to_string())?;
            let e = |e: shared::ipc::IpcError| e.to_string();
            let samples = ipc.recording(DEVICE_SAMPLE).map_err(e)?;
            // What the device got: the hop, not the observers' copy sent just after it (a
            // control killed between the two leaves its last command on the hop only).
            let commands = ipc.recording(COMMAND_TO_DEVICE).map_err(e)?;
            let states = ipc.recording(CONTROL_STATE).map_err(e)?;
            let health = ipc.recording(HEALTH).map_err(e)?;
            let profiles = ipc.recording(LOOP_PROFILE).map_err(e)?;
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
                while let Ok(Some(s)) = profiles.receive() {
                    seen.profiles.push(*s.payload());
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            Ok(seen)
        });
        Self {
            stop,
            thread,
            witness: shared::witness::Witness::start(witness).ok(),
            control_witness: shared::witness::Witness::start(control_witness).ok(),
        }
    }

    /// Stops recording and returns what was seen.
    pub fn finish(self) -> Result<Seen, String> {
        self.stop.store(true, Ordering::Relaxed);
        let witness = self
            .witness
            .ok_or("the device's timing witness did not start")?
            .finish();
        let control_witness = self
            .control_witness
            .ok_or("control's timing witness did not start")?
            .finish();
        let mut seen = self
            .thread
            .join()
            .map_err(|_| "the recorder thread panicked".to_owned())??;
        seen.witness = witness;
        seen.control_witness = control_witness;
        Ok(seen)
    }
}
