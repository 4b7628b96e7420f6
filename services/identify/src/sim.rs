//! Identification on the in-process simulator in virtual time: the same plan, excitation and
//! fit the processes run, against [`device::sim::Simulator`] stepped tick by tick (nobody at
//! the master, both arms starting where the device process's `--nobody` starts them). Also the
//! simulated arms of a seed (drawn as the evaluation's hard conditions draw the slave, here for
//! both arms, each its own), and the simulator's truth in the controller's terms.
//!
//! The truth: the plant's gravity amplitudes, viscous and Coulomb friction are the model's own
//! terms. Joints 2 and 3 have constant inertias in the plant (their coupling
//! `c sin(θ3-θ2)` is off the diagonal and the excitation holds the other joint). Joint 1's
//! inertia is `J1 + m ρ(q)²` with the reach ρ: it changes with the pose, and the controller's
//! constant `J1` can only be right at one reach; the truth here is its value at
//! `identify.pose_rad`, whose reach (168 mm) is the task's: the slave's reach in the
//! demonstrations spans 127-211 mm (25 of them, 0-60 degrees), where the default plant's J1 is
//! 5.7 % below to 7.6 % above its value at the pose.

use crate::excitation::{Excitation, Run, Status};
use crate::plan::{ArmSet, Plan, PlanError, Program};
use device::sim::{Driver, Simulator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::config::{ArmNominal, Config, KinematicsConfig, PlantConfig, SimulatorConfig};
use shared::frames::{device_status, DeviceSample, FrameHeader};
use shared::units::{nanos_from_seconds, saturate};
use shared::Joint3;

/// Runs `program` for `arms` on the simulator of `config` in virtual time.
pub fn run(config: &Config, arms: ArmSet, program: Program) -> Result<Run, PlanError> {
    let period = config.control.period_s;
    let start = device::sim::start_pose(&config.simulator, &config.operator, config.device.seed);
    let mut sim = Simulator::new(&config.simulator, period, Driver::Nobody { start });
    let first = sim.read();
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
    let mut rows = Vec::with_capacity(excitation.expected_ticks() as usize + 16);
    let period_ns = nanos_from_seconds(period);
    let limit = config.control.torque_limit_nm;
    let mut applied = [[0.0; 3]; 2];
    let mut seq = 0u64;
    let status = loop {
        let reading = sim.read();
        let sample = DeviceSample {
            header: FrameHeader::new(seq, seq * period_ns),
            master_angle: reading.master_angle,
            slave_angle: reading.slave_angle,
            applied_master_torque: applied[0],
            applied_slave_torque: applied[1],
            status: if seq == 0 {
                0
            } else {
                device_status::TORQUE_APPLIED
            },
            ..DeviceSample::default()
        };
        let step = excitation.step(&sample);
        rows.push(step.row);
        // As the device does: saturated again before the motors.
        applied = step.torque.map(|t| saturate(t, limit));
        sim.write(applied[0], applied[1]);
        seq += 1;
        if step.status != Status::Running {
            break step.status;
        }
    };
    Ok(Run { plan, rows, status })
}

/// How far simulated arms are drawn from the simulator's defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spreads {
    /// Each joint's inertia (joint 1's reach mass with it) scaled by 1 ± up to this.
    pub inertia: f64,
    /// Each gravity amplitude scaled by 1 ± up to this.
    pub gravity: f64,
    /// Each joint's viscous and Coulomb friction scaled by a factor in this range.
    pub friction: [f64; 2],
}

impl Spreads {
    /// The evaluation's hard conditions (`services/eval/src/conditions.rs`, `HARD`): inertia
    /// and gravity ±10 %, friction ×0.5 to ×1.5.
    pub const HARD: Spreads = Spreads {
        inertia: 0.1,
        gravity: 0.1,
        friction: [0.5, 1.5],
    };
}

/// `base`'s simulator with both arms redrawn from `seed` (each arm its own draws).
pub fn draw_arms(base: &SimulatorConfig, spreads: &Spreads, seed: u64) -> SimulatorConfig {
    // Its own stream ("armsdraw"), apart from the operator's and the evaluation's.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6172_6d73_6472_6177);
    let mut out = base.clone();
    for arm in [&mut out.master, &mut out.slave] {
        let mut within = |lo: f64, hi: f64| rng.gen_range(lo..=hi);
        for i in 0..3 {
            let s = within(1.0 - spreads.inertia, 1.0 + spreads.inertia);
            arm.inertia_kg_m2[i] *= s;
            if i == 0 {
                arm.reach_mass_kg *= s;
            }
            let f = within(spreads.friction[0], spreads.friction[1]);
            arm.viscous_nms_per_rad[i] *= f;
            arm.coulomb_nm[i] *= f;
        }
        for i in 1..3 {
            arm.gravity_nm[i] *= within(1.0 - spreads.gravity, 1.0 + spreads.gravity);
        }
    }
    out
}

/// A simulated arm's truth in the controller's terms at `pose` (see the module's doc on
/// joint 1).
pub fn truth(plant: &PlantConfig, kinematics: &KinematicsConfig, pose: &Joint3) -> ArmNominal {
    let reach = shared::kinematics::reach([kinematics.upper_arm_m, kinematics.forearm_m], pose);
    let mut inertia = plant.inertia_kg_m2;
    inertia[0] += plant.reach_mass_kg * reach * reach;
    ArmNominal {
        inertia_kg_m2: inertia,
        gravity_nm: plant.gravity_nm,
        viscous_nms_per_rad: plant.viscous_nms_per_rad,
        coulomb_nm: plant.coulomb_nm,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawn_arms_repeat_for_a_seed_stay_in_their_ranges_and_differ_from_each_other() {
        let base = SimulatorConfig::default();
        let a = draw_arms(&base, &Spreads::HARD, 3);
        assert_eq!(a, draw_arms(&base, &Spreads::HARD, 3));
        assert_ne!(a, draw_arms(&base, &Spreads::HARD, 4));
        assert_ne!(a.master.inertia_kg_m2, a.slave.inertia_kg_m2);
        for (drawn, nominal) in [(&a.master, &base.master), (&a.slave, &base.slave)] {
            for i in 0..3 {
                let s = drawn.inertia_kg_m2[i] / nominal.inertia_kg_m2[i];
                assert!((0.9..=1.1).contains(&s), "{s}");
                let f = drawn.coulomb_nm[i] / nominal.coulomb_nm[i];
                assert!((0.5..=1.5).contains(&f), "{f}");
                let v = drawn.viscous_nms_per_rad[i] / nominal.viscous_nms_per_rad[i];
                assert!((f - v).abs() < 1e-12, "one friction factor per joint");
            }
            assert_eq!(drawn.gravity_nm[0], 0.0);
        }
        a.validate().unwrap();
    }
}
