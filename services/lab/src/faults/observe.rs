//! The fault matrix's own recorder: a thread with its own iceoryx2 node that records every
//! device sample, torque command, control state and health frame while a case runs, so the
//! verdict does not depend on the logger (which may be the victim). Beside it runs the timing
//! witness (`shared::witness`), so the verdict can tell the host's lateness from the runtime's.

use shared::frames::{ControlState, DeviceSample, Health, LoopProfile, TorqueCommand};
use shared::ipc::{
    Ipc, IpcError, COMMAND_TO_DEVICE, CONTROL_STATE, DEVICE_SAMPLE, HEALTH, LOOP_PROFILE,
};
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
    thread: JoinHandle<Result<Seen, IpcError>>,
    witness: std::io::Result<shared::witness::Witness>,
    control_witness: std::io::Result<shared::witness::Witness>,
}

/// Why a recorder saw nothing usable.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// Its subscribers could not be opened.
    #[error("the fault recorder: {0}")]
    Ipc(#[from] IpcError),
    /// A witness thread did not start.
    #[error("{which} timing witness did not start: {source}")]
    Witness {
        /// Whose (`the device's`, `control's`).
        which: &'static str,
        /// Why.
        source: std::io::Error,
    },
    /// The recording thread panicked.
    #[error("the recorder thread panicked")]
    Panicked,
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
        let thread = std::thread::spawn(move || -> Result<Seen, IpcError> {
            let ipc = Ipc::open(&prefix, "fault-recorder")?;
            let samples = ipc.recording(DEVICE_SAMPLE)?;
            // What the device got: the hop, not the observers' copy sent just after it (a
            // control killed between the two leaves its last command on the hop only).
            let commands = ipc.recording(COMMAND_TO_DEVICE)?;
            let states = ipc.recording(CONTROL_STATE)?;
            let health = ipc.recording(HEALTH)?;
            let profiles = ipc.recording(LOOP_PROFILE)?;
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
            witness: shared::witness::Witness::start(witness),
            control_witness: shared::witness::Witness::start(control_witness),
        }
    }

    /// Stops recording and returns what was seen.
    pub fn finish(self) -> Result<Seen, RecorderError> {
        self.stop.store(true, Ordering::Relaxed);
        let witness = |w: std::io::Result<shared::witness::Witness>, which| {
            w.map(shared::witness::Witness::finish)
                .map_err(|source| RecorderError::Witness { which, source })
        };
        let device_witness = witness(self.witness, "the device's");
        let control_witness = witness(self.control_witness, "control's");
        let mut seen = self.thread.join().map_err(|_| RecorderError::Panicked)??;
        let (witness, control_witness) = (device_witness?, control_witness?);
        seen.witness = witness;
        seen.control_witness = control_witness;
        Ok(seen)
    }
}
