//! The simulated device: two Touch arms, the slave's world and, optionally, a hand on the
//! master: the virtual operator of a demonstration, or the virtual corrector of an assisted run. A pure step function: [`Simulator::read`] gives the quantised angles of the
//! current state, [`Simulator::write`] applies torques for one control period (integrated in
//! `substeps` smaller steps). No clock, no I/O: the device service paces it in real time, the
//! harness in virtual time.

pub mod arm;
pub mod corrector;
pub mod edge;
pub mod kinematics;
pub mod operator;
pub mod world;

use crate::{Backend, DeviceError, Reading};
use arm::Arm;
use corrector::{Corrector, Pencil};
use edge::EdgeCoverage;
use kinematics::Kinematics;
use nalgebra::Vector3;
use operator::{Demonstration, Operator, Phase};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use shared::config::{OperatorConfig, SimulatorConfig};
use shared::frames::{FrameHeader, SimTruth};
use shared::Joint3;
use world::{Contact, World};

/// Offset of the slave from the master at the start of a teleoperation run: the two arms
/// start apart and synchronise during step 1, as in the paper (rad).
pub const SLAVE_START_OFFSET_RAD: Joint3 = [0.04, 0.06, -0.05];

/// Joint angles where an autonomous run starts: `simulator.autonomous_start_rad` if set (an
/// evaluation trial's own pose), else point 1 of the demonstration `seed` draws (as the
/// demonstrations did), or a fixed pose if that point is out of reach.
pub fn start_pose(config: &SimulatorConfig, operator: &OperatorConfig, seed: u64) -> Joint3 {
    if let Some(q) = config.autonomous_start_rad {
        return q;
    }
    let demo = Demonstration::draw(operator, &config.world, seed);
    Kinematics::from(&config.kinematics)
        .inverse(&demo.start)
        .unwrap_or(FALLBACK_POSE)
}

/// The generator of encoder noise of standard deviation `std_rad`, none for 0.
fn encoder_noise(std_rad: f64, seed: u64) -> Option<(Normal<f64>, ChaCha8Rng)> {
    Normal::new(0.0, std_rad)
        .ok()
        .filter(|_| std_rad > 0.0)
        .map(|n| (n, ChaCha8Rng::seed_from_u64(seed)))
}

/// The pose an arm starts at when point 1 is out of reach (rad).
const FALLBACK_POSE: Joint3 = [0.0, 0.25, 0.3];

/// Who moves the master.
#[derive(Debug, Clone)]
pub enum Driver {
    /// The virtual operator performs a demonstration drawn with `seed`; the master starts at
    /// point 1 and the slave a little away from it.
    Operator {
        /// The operator's ranges.
        config: OperatorConfig,
        /// Seed of the demonstration.
        seed: u64,
    },
    /// Nobody holds the master; both arms start at `start` (autonomous runs).
    Nobody {
        /// Initial joint angles of both arms (rad).
        start: Joint3,
    },
    /// The virtual corrector holds the master through an assisted run
    /// ([`corrector::Corrector`]); both arms start at `start`.
    Corrector {
        /// The operator's ranges (the corrector's intended line and grip).
        config: OperatorConfig,
        /// Seed of those draws.
        seed: u64,
        /// Initial joint angles of both arms (rad).
        start: Joint3,
    },
}

/// The simulated Touch pair and the slave's world.
#[derive(Debug, Clone)]
pub struct Simulator {
    master: Arm,
    slave: Arm,
    world: World,
    operator: Option<Operator>,
    corrector: Option<Corrector>,
    quantum: f64,
    noise: Option<(Normal<f64>, ChaCha8Rng)>,
    period_s: f64,
    substeps: u32,
    tick: u64,
    contact: Contact,
    hand_force: Vector3<f64>,
    slave_external: Vector3<f64>,
    master_external: Vector3<f64>,
    coverage: EdgeCoverage,
}

impl Simulator {
    /// A simulator with control period `period_s`.
    pub fn new(config: &SimulatorConfig, period_s: f64, driver: Driver) -> Self {
        let kinematics = Kinematics::from(&config.kinematics);
        let world = World::new(&config.world);
        let (operator, corrector, master_q, slave_q) = match driver {
            Driver::Operator { config: op, seed } => {
                let demo = Demonstration::draw(&op, &config.world, seed);
                let q = kinematics.inverse(&demo.start).unwrap_or(FALLBACK_POSE);
                let mut slave = q;
                for i in 0..3 {
                    slave[i] += SLAVE_START_OFFSET_RAD[i];
                }
                (
                    Some(Operator::new(demo, &op, &config.world)),
                    None,
                    q,
                    slave,
                )
            }
            Driver::Nobody { start } => (None, None, start, start),
            Driver::Corrector {
                config: op,
                seed,
                start,
            } => (
                None,
                Some(Corrector::new(&op, &config.world, seed)),
                start,
                start,
            ),
        };
        let coverage = EdgeCoverage::new(world.edge(), config.world.edge_contact_m);
        Self {
            master: Arm::new(&config.master, kinematics, master_q),
            slave: Arm::new(&config.slave, kinematics, slave_q),
            world,
            operator,
            corrector,
            quantum: config.angle_quantum_rad,
            noise: encoder_noise(config.encoder_noise_rad, config.encoder_noise_seed),
            period_s,
            substeps: config.substeps,
            tick: 0,
            contact: Contact::default(),
            hand_force: Vector3::zeros(),
            slave_external: Vector3::zeros(),
            master_external: Vector3::zeros(),
            coverage,
        }
    }

    /// Ticks simulated so far.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Simulated time (s).
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.period_s
    }

    /// The virtual operator, if one holds the master.
    pub fn operator(&self) -> Option<&Operator> {
        self.operator.as_ref()
    }

    /// The virtual corrector, if it holds the master.
    pub fn corrector(&self) -> Option<&Corrector> {
        self.corrector.as_ref()
    }

    /// The operator's current step, if there is an operator.
    pub fn phase(&self) -> Option<Phase> {
        self.operator.as_ref().map(Operator::phase)
    }

    /// The slave's world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The master arm.
    pub fn master(&self) -> &Arm {
        &self.master
    }

    /// The slave arm.
    pub fn slave(&self) -> &Arm {
        &self.slave
    }

    /// Length of trace drawn along the edge so far (m).
    pub fn drawn_length_m(&self) -> f64 {
        self.coverage.length_m()
    }

    /// The encoders' reading of both arms: true angles quantised, with the configured noise
    /// (`simulator.encoder_noise_rad`) added, master's joints then slave's.
    pub fn read(&mut self) -> Reading {
        let mut reading = Reading {
            master_angle: self.quantise(self.master.state.q),
            slave_angle: self.quantise(self.slave.state.q),
        };
        if let Some((normal, rng)) = &mut self.noise {
            for q in reading
                .master_angle
                .iter_mut()
                .chain(reading.slave_angle.iter_mut())
            {
                *q += normal.sample(rng);
            }
        }
        reading
    }

    fn quantise(&self, q: Joint3) -> Joint3 {
        if self.quantum > 0.0 {
            q.map(|x| (x / self.quantum).round() * self.quantum)
        } else {
            q
        }
    }

    /// Applies motor torque commands for one period: the operator updates its hand, then the
    /// physics runs `substeps` steps. Commands are clipped at the motors' limits (a non-finite
    /// command gives zero torque, as a motor driver would refuse it).
    pub fn write(&mut self, master_command: Joint3, slave_command: Joint3) {
        let master_torque = self.master.motor_torque(master_command);
        let slave_torque = self.slave.motor_torque(slave_command);
        let kin = *self.master.kinematics();
        let t_next = (self.tick + 1) as f64 * self.period_s;
        if let Some(op) = self.operator.as_mut() {
            let (x, v) = tip_state(&kin, &self.master);
            op.update(t_next, self.period_s, &x, &v);
        }
        if let Some(c) = self.corrector.as_mut() {
            let (x, _) = tip_state(&kin, &self.master);
            let pencil = Pencil {
                tip: kin.tip(&self.slave.state.q),
                marking: self.contact.paper_normal > self.world.config().trace_force_n,
            };
            c.update(t_next, self.period_s, &pencil, &x);
        }
        let dt = self.period_s / self.substeps as f64;
        for _ in 0..self.substeps {
            let (xm, vm) = tip_state(&kin, &self.master);
            self.hand_force = match (&self.operator, &self.corrector) {
                (Some(op), _) => op.hand_force(&xm, &vm),
                (None, Some(c)) => c.hand_force(&xm, &vm),
                (None, None) => Vector3::zeros(),
            };
            self.master_external = kin.jacobian(&self.master.state.q).transpose() * self.hand_force;
            let (xs, vs) = tip_state(&kin, &self.slave);
            self.contact = self.world.contact(&xs, &vs);
            self.slave_external =
                kin.jacobian(&self.slave.state.q).transpose() * self.contact.force;
            self.master
                .integrate(&master_torque, &self.master_external, dt);
            self.slave
                .integrate(&slave_torque, &self.slave_external, dt);
        }
        self.tick += 1;
        let tip = kin.tip(&self.slave.state.q);
        let frame = self.world.locate(&tip);
        let marking = self.contact.paper_normal > self.world.config().trace_force_n;
        self.coverage.record(&frame, marking);
    }

    /// Ground truth of the current state, stamped `stamp_ns`, as frame number `seq`.
    pub fn truth(&self, seq: u64, stamp_ns: u64) -> SimTruth {
        let kin = self.master.kinematics();
        let trace_force = self.world.config().trace_force_n;
        SimTruth {
            header: FrameHeader::new(seq, stamp_ns),
            pencil_tip: kin.tip(&self.slave.state.q).into(),
            master_tip: kin.tip(&self.master.state.q).into(),
            contact_force: self.contact.force.into(),
            operator_force: self.hand_force.into(),
            master_angle: self.master.state.q,
            slave_angle: self.slave.state.q,
            slave_external_torque: self.slave_external.into(),
            master_external_torque: self.master_external.into(),
            pencil_on_paper: u32::from(self.contact.paper_normal > trace_force),
            touching_edge: u32::from(self.contact.edge_normal > trace_force),
        }
    }
}

fn tip_state(kin: &Kinematics, arm: &Arm) -> (Vector3<f64>, Vector3<f64>) {
    let q = &arm.state.q;
    (kin.tip(q), kin.jacobian(q) * Vector3::from(arm.state.qd))
}

impl Backend for Simulator {
    fn read(&mut self) -> Result<Reading, DeviceError> {
        Ok(Simulator::read(self))
    }

    fn write(&mut self, master_torque: Joint3, slave_torque: Joint3) -> Result<(), DeviceError> {
        Simulator::write(self, master_torque, slave_torque);
        Ok(())
    }

    fn truth(&self, seq: u64, stamp_ns: u64) -> Option<SimTruth> {
        Some(Simulator::truth(self, seq, stamp_ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_are_quantised() {
        let cfg = SimulatorConfig::default();
        let mut sim = Simulator::new(
            &cfg,
            0.001,
            Driver::Nobody {
                start: [0.01234, 0.25, 0.3],
            },
        );
        let r = sim.read();
        let steps = r.master_angle[0] / cfg.angle_quantum_rad;
        assert!((steps - steps.round()).abs() < 1e-9);
        assert!((r.master_angle[0] - 0.01234).abs() <= cfg.angle_quantum_rad / 2.0);
    }

    #[test]
    fn the_configured_encoder_noise_repeats_for_its_seed_and_has_its_spread() {
        let start = [0.0, 0.25, 0.3];
        let noisy = |std: f64, seed: u64| {
            let cfg = SimulatorConfig {
                encoder_noise_rad: std,
                encoder_noise_seed: seed,
                ..SimulatorConfig::default()
            };
            let mut sim = Simulator::new(&cfg, 0.001, Driver::Nobody { start });
            let quiet =
                Simulator::new(&SimulatorConfig::default(), 0.001, Driver::Nobody { start }).read();
            (0..2000)
                .map(|_| sim.read().master_angle[1] - quiet.master_angle[1])
                .collect::<Vec<f64>>()
        };
        assert_eq!(noisy(1e-3, 7), noisy(1e-3, 7));
        assert_ne!(noisy(1e-3, 7), noisy(1e-3, 8));
        assert!(noisy(0.0, 7).iter().all(|d| *d == 0.0));
        let d = noisy(1e-3, 7);
        let std = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        assert!((std - 1e-3).abs() < 1e-4, "spread {std}");
    }

    #[test]
    fn an_autonomous_start_pose_in_the_config_is_where_nobodys_run_starts() {
        let mut cfg = SimulatorConfig::default();
        let op = OperatorConfig::default();
        let demo = start_pose(&cfg, &op, 3);
        cfg.autonomous_start_rad = Some([0.1, 0.4, 0.5]);
        assert_eq!(start_pose(&cfg, &op, 3), [0.1, 0.4, 0.5]);
        assert_ne!(demo, [0.1, 0.4, 0.5]);
    }

    #[test]
    fn an_unpowered_arm_falls_under_gravity() {
        let cfg = SimulatorConfig::default();
        let mut sim = Simulator::new(
            &cfg,
            0.001,
            Driver::Nobody {
                start: [0.0, 0.8, 0.8],
            },
        );
        for _ in 0..200 {
            sim.write([0.0; 3], [0.0; 3]);
        }
        assert!(sim.slave().state.q[1] < 0.7, "{:?}", sim.slave().state.q);
    }

    #[test]
    fn nan_commands_apply_no_torque() {
        let cfg = SimulatorConfig::default();
        let mut a = Simulator::new(
            &cfg,
            0.001,
            Driver::Nobody {
                start: [0.0, 0.3, 0.3],
            },
        );
        let mut b = a.clone();
        a.write([f64::NAN; 3], [f64::NAN; 3]);
        b.write([0.0; 3], [0.0; 3]);
        assert_eq!(a.slave().state.q, b.slave().state.q);
    }
}
