//! One teleoperation demonstration in virtual time: the virtual operator moves the master,
//! the controller runs the 4-channel law, the simulator integrates both arms and the slave's
//! contact with paper and ruler.

use crate::metrics::{Metrics, Report};
use control::Controller;
use device::sim::operator::Phase;
use device::sim::{Driver, Simulator};
use shared::clock::{Clock, VirtualClock};
use shared::frames::{ControlMode, ControlState, DeviceSample, FrameHeader, SimTruth};
use shared::units::nanos_from_seconds;
use shared::Config;

/// Everything known about one tick, for CSV output and tests.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    /// Virtual time of the tick (s).
    pub time_s: f64,
    /// The controller's state after the tick.
    pub state: ControlState,
    /// The simulator's ground truth after the torques of the tick were applied.
    pub truth: SimTruth,
    /// The operator's step.
    pub phase: Phase,
}

/// Runs a teleoperation demonstration drawn with `seed` for `seconds` of virtual time and calls
/// `on_tick` after every tick. The config's world (ruler angle, edge) is used as it is.
pub fn run(config: &Config, seed: u64, seconds: f64, mut on_tick: impl FnMut(&Tick)) -> Report {
    let period = config.control.period_s;
    let period_ns = nanos_from_seconds(period);
    let clock = VirtualClock::new();
    let driver = Driver::Operator {
        config: config.operator.clone(),
        seed,
    };
    let mut sim = Simulator::new(&config.simulator, period, driver);
    let mut controller = Controller::new(&config.control);
    controller.set_mode(ControlMode::Teleoperation);
    let mut metrics = Metrics::new(config);
    let ticks = (seconds / period).round() as u64;
    for seq in 0..ticks {
        let now = clock.now();
        let reading = sim.read();
        let sample = DeviceSample {
            header: FrameHeader::new(seq, now),
            master_angle: reading.master_angle,
            slave_angle: reading.slave_angle,
            ..DeviceSample::default()
        };
        let out = controller.step(&sample, None, now);
        sim.write(out.command.master_torque, out.command.slave_torque);
        clock.advance(period_ns);
        let tick = Tick {
            time_s: sim.time_s(),
            state: out.state,
            truth: sim.truth(seq, clock.now()),
            phase: sim.phase().unwrap_or(Phase::Hold),
        };
        metrics.record(&tick);
        on_tick(&tick);
    }
    let demo = sim.operator().map(|o| *o.demonstration());
    metrics.report(seed, seconds, sim.drawn_length_m(), demo)
}
