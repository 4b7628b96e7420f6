//! One teleoperation demonstration in virtual time: the virtual operator moves the master,
//! the controller runs the 4-channel law, the simulator integrates both arms and the slave's
//! contact with paper and ruler.

use crate::metrics::{Metrics, Report};
use crate::{Harness, Tick};
use device::sim::Driver;
use shared::frames::ControlMode;
use shared::Config;

/// Runs a teleoperation demonstration drawn with `seed` for `seconds` of virtual time and calls
/// `on_tick` after every tick. The config's world (ruler angle, edge) is used as it is.
pub fn run(config: &Config, seed: u64, seconds: f64, mut on_tick: impl FnMut(&Tick)) -> Report {
    let driver = Driver::Operator {
        config: config.operator.clone(),
        seed,
    };
    let mut harness = Harness::new(config, driver, ControlMode::Teleoperation);
    let mut metrics = Metrics::new(config);
    let ticks = (seconds / config.control.period_s).round() as u64;
    for _ in 0..ticks {
        let tick = harness.step(None);
        metrics.record(&tick);
        on_tick(&tick);
    }
    let sim = harness.simulator();
    let demo = sim.operator().map(|o| *o.demonstration());
    metrics.report(seed, seconds, sim.drawn_length_m(), demo)
}
