//! The device process's library. A [`Backend`] owns two Touch arms (or their simulation): each
//! tick the device reads both arms' joint angles and then writes both arms' motor torques. The
//! default backend is [`sim::Simulator`], the physics of both arms, the slave's paper, ruler and
//! protractor, and a virtual operator holding the master; [`touch::TouchBackend`] drives two
//! real Geomagic Touch arms through OpenHaptics' HD API.

pub mod app;
pub mod service;
pub mod sim;
pub mod touch;

use shared::frames::SimTruth;
use shared::Joint3;

/// Angles read from both arms at the start of a tick (joint 3 absolute, rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reading {
    /// Master joint angles (rad).
    pub master_angle: Joint3,
    /// Slave joint angles (rad).
    pub slave_angle: Joint3,
}

/// Why a backend could not read or write.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// The backend is not able to run (library missing, device not found, ...).
    #[error("device unavailable: {0}")]
    Unavailable(String),
    /// A fault reported by the hardware during operation.
    #[error("device fault: {0}")]
    Fault(String),
}

/// A pair of Touch arms, read then written once per tick (ros2_control's read/write split).
pub trait Backend {
    /// Reads both arms' joint angles at the start of a tick.
    fn read(&mut self) -> Result<Reading, DeviceError>;
    /// Applies motor torques (N·m) until the next tick; the simulator integrates one period.
    fn write(&mut self, master_torque: Joint3, slave_torque: Joint3) -> Result<(), DeviceError>;

    /// Ground truth of a simulated device, stamped `stamp_ns` as frame `seq`; `None` for
    /// hardware.
    fn truth(&self, _seq: u64, _stamp_ns: u64) -> Option<SimTruth> {
        None
    }

    /// The hardware's latched error code (for the Touch, an HD error), 0 while none; the device
    /// loop reports it in its health state.
    fn fault_code(&self) -> u32 {
        0
    }
}
