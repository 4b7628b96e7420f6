//! The in-process harness: the same simulator and controller cores the services run, composed
//! in one loop in virtual time. Deterministic for a seed (no thread, no wall clock inside the
//! loop) and as fast as the CPU allows. [`Harness`] steps the loop one tick at a time;
//! [`remote::SplitHarness`] runs master and slave as two sides joined by a delayed link;
//! [`teleop::run`] performs one teleoperation demonstration and [`metrics::Metrics`] measures it.

pub mod metrics;
pub mod record;
pub mod remote;
pub mod teleop;

pub use metrics::Report;
pub use teleop::run;

use control::chunk_blend::{Chunk, ChunkError, PolicyFeed};
use control::Controller;
use device::sim::operator::Phase;
use device::sim::{Driver, Simulator};
use shared::clock::{Clock, VirtualClock};
use shared::frames::{
    device_status, ControlMode, ControlState, DeviceSample, FrameHeader, PolicyCommand, SimTruth,
    TorqueCommand,
};
use shared::units::nanos_from_seconds;
use shared::Config;

/// Everything known about one tick, for CSV output and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// Virtual time at the end of the tick (s).
    pub time_s: f64,
    /// The device sample the tick started from.
    pub sample: DeviceSample,
    /// The torque command the controller produced.
    pub command: TorqueCommand,
    /// The controller's state after the tick.
    pub state: ControlState,
    /// The simulator's ground truth after the torques of the tick were applied.
    pub truth: SimTruth,
    /// The operator's step (`Hold` when nobody holds the master).
    pub phase: Phase,
}

/// The device sample of tick `seq` at `now`: the simulator's `reading` and the torques applied
/// since the previous tick (none before the first).
fn device_sample(
    seq: u64,
    now: u64,
    reading: &device::Reading,
    applied: &TorqueCommand,
) -> DeviceSample {
    DeviceSample {
        header: FrameHeader::new(seq, now),
        master_angle: reading.master_angle,
        slave_angle: reading.slave_angle,
        applied_master_torque: applied.master_torque,
        applied_slave_torque: applied.slave_torque,
        status: if seq == 0 {
            0
        } else {
            device_status::TORQUE_APPLIED
        },
        ..DeviceSample::default()
    }
}

/// Simulator and controller in virtual time.
#[derive(Debug, Clone)]
pub struct Harness {
    sim: Simulator,
    controller: Controller,
    clock: VirtualClock,
    period_ns: u64,
    seq: u64,
    applied: TorqueCommand,
    policies: PolicyFeed,
}

impl Harness {
    /// A harness on `config` with the master moved by `driver`, the controller in `mode`.
    pub fn new(config: &Config, driver: Driver, mode: ControlMode) -> Self {
        let period = config.control.period_s;
        let mut controller = Controller::new(&config.control);
        controller.set_mode(mode);
        Self {
            sim: Simulator::new(&config.simulator, period, driver),
            controller,
            clock: VirtualClock::new(),
            period_ns: nanos_from_seconds(period),
            seq: 0,
            applied: TorqueCommand::default(),
            policies: PolicyFeed::new(
                nanos_from_seconds(period),
                config.control.chunk_ensemble_decay,
            ),
        }
    }

    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// The controller (to change its mode between ticks).
    pub fn controller_mut(&mut self) -> &mut Controller {
        &mut self.controller
    }

    /// Virtual time now (ns).
    pub fn now_ns(&self) -> u64 {
        self.clock.now()
    }

    /// Hands a policy command to control, as its arrival from the inference process: it is used
    /// at its moment by [`Harness::step_with_policies`], as the control process would.
    pub fn offer_policy(&mut self, command: PolicyCommand) {
        self.policies.offer_command(command);
    }

    /// Hands a chunk of a chunked policy (model 3) to control, as its arrival: the ticks it
    /// covers use the blend of the live chunks ([`PolicyFeed`]'s rule). Refused, changing
    /// nothing, if the chunk is malformed.
    pub fn offer_chunk(&mut self, chunk: Chunk) -> Result<(), ChunkError> {
        self.policies.offer_chunk(chunk, self.seq)
    }

    /// One tick with the command the control process would use now among those offered
    /// ([`PolicyFeed`]: the single command due, or the blend of the live chunks); returns the
    /// tick and the command it used.
    pub fn step_with_policies(&mut self) -> (Tick, Option<PolicyCommand>) {
        let now = self.clock.now();
        let policy = self.policies.at(self.seq, now);
        (self.step(policy.as_ref()), policy)
    }

    /// One tick: read the device, run the controller with `policy` (a test's fixed command;
    /// runs of a policy use [`Harness::step_with_policies`]), apply the torques for one period,
    /// advance the virtual clock.
    pub fn step(&mut self, policy: Option<&PolicyCommand>) -> Tick {
        let seq = self.seq;
        self.seq += 1;
        let now = self.clock.now();
        let reading = self.sim.read();
        let sample = device_sample(seq, now, &reading, &self.applied);
        let out = self.controller.step(&sample, policy, now);
        self.sim
            .write(out.command.master_torque, out.command.slave_torque);
        self.applied = out.command;
        self.clock.advance(self.period_ns);
        Tick {
            time_s: self.sim.time_s(),
            sample,
            command: out.command,
            state: out.state,
            truth: self.sim.truth(seq, self.clock.now()),
            phase: self.sim.phase().unwrap_or(Phase::Hold),
        }
    }
}
