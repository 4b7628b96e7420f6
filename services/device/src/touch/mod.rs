//! The Geomagic Touch backend: two Touch arms through OpenHaptics' HD API, loaded at run time
//! ([`hd`]). At start it opens both devices by their configured names (`hdInitDevice`), enables
//! force output, starts the HD scheduler and schedules one asynchronous callback at the highest
//! priority. The scheduler calls it at 1 kHz; per device it begins a frame, reads
//! `HD_CURRENT_JOINT_ANGLES`, writes `HD_CURRENT_JOINT_TORQUE` and ends the frame, then checks
//! `hdGetError`. The callback only exchanges values with the device loop through atomics (a
//! sequence-locked reading, the newest torque command): it never blocks, allocates or panics.
//! Any HD error latches a fault: zero torque from that frame on, and the device loop reports the
//! error by name. A command older than [`COMMAND_FRAMES`] frames also gives zero torque.
//!
//! Conventions: the HD API reports joint 3 absolutely (it already contains joint 2), which is
//! the convention the controller and the simulator use (README, "Conventions"), so angles pass
//! unchanged ([`to_controller_angles`]); torques go out in mN·m, clamped to the limits the SDK's
//! joint-torque sample uses ([`to_api_torque`]).

pub mod hd;

use crate::{Backend, DeviceError, Reading};
use hd::{codes, HdApi, HdErrorInfo, Hhd, LoadError};
use shared::config::TouchConfig;
use shared::Joint3;
use std::ffi::{c_void, CString};
use std::path::Path;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

/// Torque limits of the SDK's joint-torque sample (mN·m).
pub const SDK_TORQUE_LIMIT_MNM: Joint3 = [200.0, 350.0, 200.0];
/// Frames a torque command stays in use without a newer one.
pub const COMMAND_FRAMES: u64 = 3;
/// Device-loop reads without a new frame from the callback before the backend reports the
/// scheduler as stopped.
pub const READING_TIMEOUT_READS: u32 = 20;

/// The controller's joint angles from the HD API's (rad): the identity, since both use the
/// absolute joint 3.
pub fn to_controller_angles(api: [f64; 3]) -> Joint3 {
    api
}

/// The HD API's joint torques (mN·m) for a motor torque (N·m): converted, clamped to the SDK's
/// limits, and zero where not finite.
pub fn to_api_torque(nm: Joint3) -> [f64; 3] {
    std::array::from_fn(|i| {
        let m = nm[i] * 1000.0;
        if m.is_finite() {
            m.clamp(-SDK_TORQUE_LIMIT_MNM[i], SDK_TORQUE_LIMIT_MNM[i])
        } else {
            0.0
        }
    })
}

/// Why the backend could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TouchError {
    /// The library could not be loaded or is not the HD library.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// `hdInitDevice` refused a name.
    #[error("Touch device {name:?} ({role}) not found: {reason}; set device.touch.{role} to the name Touch Setup shows")]
    DeviceNotFound {
        /// master or slave.
        role: &'static str,
        /// The configured name.
        name: String,
        /// The HD error.
        reason: String,
    },
    /// Another HD call failed during start-up.
    #[error("{call} failed: {reason}")]
    Call {
        /// The call.
        call: &'static str,
        /// The HD error.
        reason: String,
    },
}

/// Disables force output and the devices `opened` (a start-up that failed half-way).
#[allow(unsafe_code)]
fn release(api: &HdApi, opened: &[Hhd]) {
    for &h in opened {
        // SAFETY: handles from hdInitDevice, not yet disabled.
        unsafe {
            (api.make_current_device)(h);
            (api.disable)(codes::HD_FORCE_OUTPUT);
            (api.disable_device)(h);
        }
    }
}

/// What the callback and the device loop share.
struct Exchange {
    api: ApiFns,
    devices: [Hhd; 2],
    /// Odd while the callback writes `angles`.
    reading_seq: AtomicU64,
    angles: [AtomicU64; 6],
    command_seq: AtomicU64,
    torque: [AtomicU64; 6],
    seen_command: AtomicU64,
    frames_without_command: AtomicU64,
    fault: AtomicU32,
    frames: AtomicU64,
}

/// The function pointers the callback needs (copied, so it never touches the backend).
#[derive(Clone, Copy)]
struct ApiFns {
    make_current_device: unsafe extern "C" fn(Hhd),
    begin_frame: unsafe extern "C" fn(Hhd),
    end_frame: unsafe extern "C" fn(Hhd),
    get_doublev: unsafe extern "C" fn(u32, *mut f64),
    set_doublev: unsafe extern "C" fn(u32, *const f64),
    get_error: unsafe extern "C" fn() -> HdErrorInfo,
}

/// The HD scheduler's callback: one frame of both devices.
#[allow(unsafe_code)]
extern "C" fn servo(data: *mut c_void) -> u32 {
    // SAFETY: `data` is the `Exchange` the backend boxed and keeps alive until after
    // `hdUnschedule` and `hdStopScheduler` returned.
    let x = unsafe { &*(data as *const Exchange) };
    let frame = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| servo_frame(x)));
    if frame.is_err() {
        x.fault.store(codes::HD_DEVICE_FAULT, Ordering::Release);
    }
    codes::HD_CALLBACK_CONTINUE
}

#[allow(unsafe_code)]
fn servo_frame(x: &Exchange) {
    let seq = x.command_seq.load(Ordering::Acquire);
    let stale = if seq != x.seen_command.swap(seq, Ordering::AcqRel) {
        x.frames_without_command.store(0, Ordering::Relaxed);
        false
    } else {
        x.frames_without_command.fetch_add(1, Ordering::Relaxed) + 1 >= COMMAND_FRAMES
    };
    let faulted = x.fault.load(Ordering::Acquire) != codes::HD_SUCCESS;
    let mut angles = [0.0f64; 6];
    for (d, &h) in x.devices.iter().enumerate() {
        let mut q = [0.0f64; 3];
        let out: [f64; 3] = if stale || faulted {
            [0.0; 3]
        } else {
            let nm = std::array::from_fn(|i| {
                f64::from_bits(x.torque[3 * d + i].load(Ordering::Relaxed))
            });
            to_api_torque(nm)
        };
        // SAFETY: the HD functions are called with valid handles from hdInitDevice and
        // pointers to 3 doubles, inside the scheduler thread as the API requires.
        unsafe {
            (x.api.make_current_device)(h);
            (x.api.begin_frame)(h);
            (x.api.get_doublev)(codes::HD_CURRENT_JOINT_ANGLES, q.as_mut_ptr());
            (x.api.set_doublev)(codes::HD_CURRENT_JOINT_TORQUE, out.as_ptr());
            (x.api.end_frame)(h);
            let e = (x.api.get_error)();
            if e.error_code != codes::HD_SUCCESS {
                x.fault.store(e.error_code, Ordering::Release);
            }
        }
        let q = to_controller_angles(q);
        angles[3 * d..3 * d + 3].copy_from_slice(&q);
    }
    x.reading_seq.fetch_add(1, Ordering::AcqRel);
    for (slot, v) in x.angles.iter().zip(angles) {
        slot.store(v.to_bits(), Ordering::Relaxed);
    }
    x.reading_seq.fetch_add(1, Ordering::AcqRel);
    x.frames.fetch_add(1, Ordering::Relaxed);
}

/// Two Touch arms through the HD API.
pub struct TouchBackend {
    api: HdApi,
    exchange: Box<Exchange>,
    scheduled: Option<hd::HdSchedulerHandle>,
    last_frames: u64,
    reads_without_frame: u32,
}

impl std::fmt::Debug for TouchBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TouchBackend")
            .field("library", &self.api.path)
            .field("devices", &self.exchange.devices)
            .finish_non_exhaustive()
    }
}

impl TouchBackend {
    /// Loads the library, opens both devices, enables force output, starts the scheduler and
    /// schedules the servo callback.
    #[allow(unsafe_code)]
    pub fn open(config: &TouchConfig) -> Result<Self, TouchError> {
        let api = HdApi::load(Path::new(&config.library))?;
        let error = |api: &HdApi| -> Option<String> {
            // SAFETY: hdGetError takes no arguments and returns the oldest pending error.
            let e = unsafe { (api.get_error)() };
            (e.error_code != codes::HD_SUCCESS).then(|| api.describe(e.error_code))
        };
        let mut devices = [0; 2];
        for (d, (role, name)) in [("master", &config.master), ("slave", &config.slave)]
            .into_iter()
            .enumerate()
        {
            let c = CString::new(name.as_str()).map_err(|_| TouchError::DeviceNotFound {
                role,
                name: name.clone(),
                reason: "the name contains a NUL byte".into(),
            })?;
            // SAFETY: hdInitDevice reads the NUL-terminated name.
            let h = unsafe { (api.init_device)(c.as_ptr()) };
            if let Some(reason) = error(&api)
                .or_else(|| (h == codes::HD_INVALID_HANDLE).then(|| "invalid handle".to_owned()))
            {
                release(&api, &devices[..d]);
                return Err(TouchError::DeviceNotFound {
                    role,
                    name: name.clone(),
                    reason,
                });
            }
            devices[d] = h;
            // SAFETY: a valid handle from hdInitDevice.
            unsafe {
                (api.make_current_device)(h);
                (api.enable)(codes::HD_FORCE_OUTPUT);
            }
            if let Some(reason) = error(&api) {
                release(&api, &devices[..=d]);
                return Err(TouchError::Call {
                    call: "hdEnable(HD_FORCE_OUTPUT)",
                    reason,
                });
            }
        }
        let fns = ApiFns {
            make_current_device: api.make_current_device,
            begin_frame: api.begin_frame,
            end_frame: api.end_frame,
            get_doublev: api.get_doublev,
            set_doublev: api.set_doublev,
            get_error: api.get_error,
        };
        let exchange = Box::new(Exchange {
            api: fns,
            devices,
            reading_seq: AtomicU64::new(0),
            angles: Default::default(),
            command_seq: AtomicU64::new(0),
            torque: Default::default(),
            seen_command: AtomicU64::new(0),
            frames_without_command: AtomicU64::new(COMMAND_FRAMES),
            fault: AtomicU32::new(codes::HD_SUCCESS),
            frames: AtomicU64::new(0),
        });
        let mut backend = Self {
            api,
            exchange,
            scheduled: None,
            last_frames: 0,
            reads_without_frame: 0,
        };
        // SAFETY: the callback's data is the boxed exchange, alive until Drop has unscheduled
        // the callback and stopped the scheduler.
        unsafe {
            (backend.api.start_scheduler)();
            if let Some(reason) = error(&backend.api) {
                return Err(TouchError::Call {
                    call: "hdStartScheduler",
                    reason,
                });
            }
            let data = &*backend.exchange as *const Exchange as *mut c_void;
            let handle =
                (backend.api.schedule_asynchronous)(servo, data, codes::HD_MAX_SCHEDULER_PRIORITY);
            backend.scheduled = Some(handle);
            if let Some(reason) = error(&backend.api) {
                return Err(TouchError::Call {
                    call: "hdScheduleAsynchronous",
                    reason,
                });
            }
        }
        Ok(backend)
    }

    /// The latched HD error code (`HD_SUCCESS` while none).
    pub fn fault(&self) -> u32 {
        self.exchange.fault.load(Ordering::Acquire)
    }

    /// Frames the callback has run.
    pub fn frames(&self) -> u64 {
        self.exchange.frames.load(Ordering::Relaxed)
    }
}

impl Backend for TouchBackend {
    fn read(&mut self) -> Result<Reading, DeviceError> {
        let fault = self.fault();
        if fault != codes::HD_SUCCESS {
            return Err(DeviceError::Fault(self.api.describe(fault)));
        }
        let frames = self.frames();
        if frames == self.last_frames {
            self.reads_without_frame += 1;
            if self.reads_without_frame >= READING_TIMEOUT_READS {
                return Err(DeviceError::Fault(
                    "the HD scheduler stopped calling the servo callback".into(),
                ));
            }
        } else {
            self.reads_without_frame = 0;
            self.last_frames = frames;
        }
        let x = &self.exchange;
        loop {
            let before = x.reading_seq.load(Ordering::Acquire);
            if before % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let a: [f64; 6] =
                std::array::from_fn(|i| f64::from_bits(x.angles[i].load(Ordering::Relaxed)));
            if x.reading_seq.load(Ordering::Acquire) == before {
                return Ok(Reading {
                    master_angle: [a[0], a[1], a[2]],
                    slave_angle: [a[3], a[4], a[5]],
                });
            }
        }
    }

    fn write(&mut self, master_torque: Joint3, slave_torque: Joint3) -> Result<(), DeviceError> {
        let x = &self.exchange;
        for (slot, v) in x
            .torque
            .iter()
            .zip(master_torque.iter().chain(&slave_torque))
        {
            slot.store(v.to_bits(), Ordering::Relaxed);
        }
        x.command_seq.fetch_add(1, Ordering::Release);
        match self.fault() {
            codes::HD_SUCCESS => Ok(()),
            code => Err(DeviceError::Fault(self.api.describe(code))),
        }
    }

    fn fault_code(&self) -> u32 {
        self.fault()
    }
}

impl Drop for TouchBackend {
    #[allow(unsafe_code)]
    fn drop(&mut self) {
        // SAFETY: the handles are from hdInitDevice; after hdStopScheduler returns the callback
        // no longer runs, so the exchange may be freed afterwards.
        unsafe {
            if let Some(h) = self.scheduled.take() {
                (self.api.unschedule)(h);
            }
            (self.api.stop_scheduler)();
            for &h in &self.exchange.devices {
                (self.api.make_current_device)(h);
                (self.api.disable)(codes::HD_FORCE_OUTPUT);
                (self.api.disable_device)(h);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torques_go_out_in_millinewton_metres_clamped() {
        assert_eq!(to_api_torque([0.1, -0.2, 0.05]), [100.0, -200.0, 50.0]);
        assert_eq!(to_api_torque([0.5, 0.5, -0.5]), [200.0, 350.0, -200.0]);
        assert_eq!(
            to_api_torque([f64::NAN, f64::INFINITY, 0.0]),
            [0.0, 0.0, 0.0]
        );
    }

    #[test]
    fn joint_angles_pass_unchanged() {
        assert_eq!(to_controller_angles([0.1, 0.2, 0.9]), [0.1, 0.2, 0.9]);
    }
}
