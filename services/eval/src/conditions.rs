//! The conditions an evaluation runs under, as named sets, and what each trial draws from
//! them with its seed. `paper` is the paper's lab as this simulator has it: the ruler placed by
//! hand (a millimetre off along its normal, a few along its edge, a degree in angle), friction
//! ×0.8…×1.2, 0.2 mrad of encoder noise, 20 ms of policy latency, point 1 from the operator's
//! own spread. `hard` widens all of it: the ruler (or the protractor's centre) up to 5 mm and
//! 2 degrees off, the paper ±1 mm in height, contact and joint friction ×0.5…×1.5, the slave's
//! inertia and gravity ±10 %, encoder noise up to 1 mrad, 20 ± 5 ms of latency, and point 1
//! twice as spread. The draws come from the trial's seed through their own generator, so no
//! training run (seeds of demonstrations and of the trainer) ever sees them; every trial
//! writes its draws into the evaluation's JSON.

use device::sim::kinematics::Kinematics;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use shared::config::{Config, EdgeKind};
use std::str::FromStr;

/// A named set of conditions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Conditions {
    /// `paper` or `hard`.
    pub name: &'static str,
    /// Paper, edge and slave joint friction are each scaled by a factor drawn in this range.
    pub friction_scale: [f64; 2],
    /// The slave's joint inertias are each scaled by 1 ± up to this.
    pub inertia_spread: f64,
    /// The slave's gravity torques are each scaled by 1 ± up to this.
    pub gravity_spread: f64,
    /// The paper's height is off by up to ± this (m).
    pub paper_height_m: f64,
    /// The ruler is off along its normal by up to ± this (the protractor's centre in x and y) (m).
    pub edge_offset_m: f64,
    /// The ruler is off along its edge by up to ± this (m).
    pub ruler_shift_m: f64,
    /// The ruler's angle is off by up to ± this (deg).
    pub ruler_angle_deg: f64,
    /// Standard deviation of the encoder noise, drawn in this range (rad).
    pub encoder_noise_rad: [f64; 2],
    /// Time from the policy's input (its newest control state) to its command reaching
    /// control (s). Control uses a command at that state's stamp plus the model's horizon (20 ms)
    /// or on arrival, whichever is later.
    pub latency_s: f64,
    /// Each command's latency is off by up to ± this (s).
    pub latency_jitter_s: f64,
    /// Policy commands expire this long after their step (s).
    pub expiry_s: f64,
    /// Point 1 is off its nominal place (the operator's `start_offset_m` from the ruler's
    /// nominal pivot) by up to ± this in x and y (m).
    pub start_jitter_m: f64,
    /// Height of point 1 above the paper, drawn in this range (m).
    pub start_height_m: [f64; 2],
}

impl Conditions {
    /// The paper's conditions.
    pub const PAPER: Conditions = Conditions {
        name: "paper",
        friction_scale: [0.8, 1.2],
        inertia_spread: 0.0,
        gravity_spread: 0.0,
        paper_height_m: 0.0,
        edge_offset_m: 0.001,
        ruler_shift_m: 0.005,
        ruler_angle_deg: 1.0,
        encoder_noise_rad: [0.0002, 0.0002],
        latency_s: 0.02,
        latency_jitter_s: 0.0,
        expiry_s: 0.06,
        start_jitter_m: 0.004,
        start_height_m: [0.001, 0.004],
    };

    /// The hard conditions.
    pub const HARD: Conditions = Conditions {
        name: "hard",
        friction_scale: [0.5, 1.5],
        inertia_spread: 0.1,
        gravity_spread: 0.1,
        paper_height_m: 0.001,
        edge_offset_m: 0.005,
        ruler_shift_m: 0.005,
        ruler_angle_deg: 2.0,
        encoder_noise_rad: [0.0002, 0.001],
        latency_s: 0.02,
        latency_jitter_s: 0.005,
        expiry_s: 0.06,
        start_jitter_m: 0.008,
        start_height_m: [0.001, 0.006],
    };
}

/// A name that is no set of conditions.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown conditions '{0}': paper or hard")]
pub struct UnknownConditions(pub String);

impl FromStr for Conditions {
    type Err = UnknownConditions;

    fn from_str(s: &str) -> Result<Self, UnknownConditions> {
        match s {
            "paper" => Ok(Self::PAPER),
            "hard" => Ok(Self::HARD),
            other => Err(UnknownConditions(other.to_owned())),
        }
    }
}

/// What one trial drew.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Draws {
    /// The ruler's actual inclination (deg).
    pub ruler_angle_deg: f64,
    /// The ruler's actual pivot, or the protractor's centre, (x, y) (m).
    pub edge_position_m: [f64; 2],
    /// The paper's actual height (m).
    pub paper_height_m: f64,
    /// Friction coefficient of pencil on paper.
    pub paper_friction: f64,
    /// Friction coefficient of pencil on the edge.
    pub edge_friction: f64,
    /// Scale of each slave joint's viscous and Coulomb friction.
    pub joint_friction_scale: [f64; 3],
    /// Scale of each slave joint's inertia.
    pub inertia_scale: [f64; 3],
    /// Scale of the slave's gravity torques (joints 2 and 3).
    pub gravity_scale: [f64; 2],
    /// Standard deviation of the encoder noise (rad).
    pub encoder_noise_rad: f64,
    /// Point 1, where both arms start (m).
    pub start_m: [f64; 3],
}

/// The trial's world under `conditions` for nominal inclination `angle_deg` (the ruler; the
/// protractor ignores it) and `seed`: the configuration the trial runs (its world, the slave's
/// plant, the encoder noise and the start pose, `simulator.autonomous_start_rad`: everything the
/// device process needs to run the same trial), its start pose (joint angles) and what it drew.
pub fn draw(
    base: &Config,
    conditions: &Conditions,
    angle_deg: f64,
    seed: u64,
) -> (Config, [f64; 3], Draws) {
    // Its own stream ("evaldraw"), apart from the demonstrations' and the trainer's.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6576_616c_6472_6177);
    let mut within = |r: [f64; 2]| {
        if r[1] > r[0] {
            rng.gen_range(r[0]..=r[1])
        } else {
            r[0]
        }
    };
    let mut config = base.clone();
    let nominal_pivot = base.simulator.world.ruler_pivot_m;
    let w = &mut config.simulator.world;
    let c = conditions;
    let offset = within([-c.edge_offset_m, c.edge_offset_m]);
    let shift = within([-c.ruler_shift_m, c.ruler_shift_m]);
    let tilt = within([-c.ruler_angle_deg, c.ruler_angle_deg]);
    let centre_y = within([-c.edge_offset_m, c.edge_offset_m]);
    let edge_position_m = match w.edge {
        EdgeKind::Ruler => {
            w.ruler_angle_deg = angle_deg + tilt;
            let a = w.ruler_angle_deg.to_radians();
            let (normal, tangent) = ([a.cos(), a.sin()], [a.sin(), -a.cos()]);
            for i in 0..2 {
                w.ruler_pivot_m[i] += offset * normal[i] + shift * tangent[i];
            }
            w.ruler_pivot_m
        }
        EdgeKind::Protractor => {
            w.protractor_center_m[0] += offset;
            w.protractor_center_m[1] += centre_y;
            w.protractor_center_m
        }
    };
    let nominal_paper = w.paper_height_m;
    w.paper_height_m += within([-c.paper_height_m, c.paper_height_m]);
    w.paper_friction *= within(c.friction_scale);
    w.edge_friction *= within(c.friction_scale);
    let slave = &mut config.simulator.slave;
    let mut joint_friction_scale = [1.0; 3];
    let mut inertia_scale = [1.0; 3];
    for i in 0..3 {
        joint_friction_scale[i] = within(c.friction_scale);
        slave.viscous_nms_per_rad[i] *= joint_friction_scale[i];
        slave.coulomb_nm[i] *= joint_friction_scale[i];
        inertia_scale[i] = within([1.0 - c.inertia_spread, 1.0 + c.inertia_spread]);
        slave.inertia_kg_m2[i] *= inertia_scale[i];
    }
    let mut gravity_scale = [1.0; 2];
    for (k, g) in gravity_scale.iter_mut().enumerate() {
        *g = within([1.0 - c.gravity_spread, 1.0 + c.gravity_spread]);
        slave.gravity_nm[k + 1] *= *g;
    }
    let encoder_noise_rad = within(c.encoder_noise_rad);
    // The trial's noise, from its seed, added by the simulator whoever runs it (the harness
    // here, the device process in a run through the processes).
    config.simulator.encoder_noise_rad = encoder_noise_rad;
    config.simulator.encoder_noise_seed = seed;
    let op = &base.operator;
    let start = Vector3::new(
        nominal_pivot[0] + op.start_offset_m[0] + within([-c.start_jitter_m, c.start_jitter_m]),
        nominal_pivot[1] + op.start_offset_m[1] + within([-c.start_jitter_m, c.start_jitter_m]),
        nominal_paper + within(c.start_height_m),
    );
    let pose = Kinematics::from(&config.simulator.kinematics)
        .inverse(&start)
        .unwrap_or([0.0, 0.25, 0.3]);
    config.simulator.autonomous_start_rad = Some(pose);
    let w = &config.simulator.world;
    let draws = Draws {
        ruler_angle_deg: w.ruler_angle_deg,
        edge_position_m,
        paper_height_m: w.paper_height_m,
        paper_friction: w.paper_friction,
        edge_friction: w.edge_friction,
        joint_friction_scale,
        inertia_scale,
        gravity_scale,
        encoder_noise_rad,
        start_m: [start.x, start.y, start.z],
    };
    (config, pose, draws)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_repeat_for_a_seed_and_stay_in_their_ranges() {
        let base = Config::default();
        for c in [Conditions::PAPER, Conditions::HARD] {
            let (a, qa, da) = draw(&base, &c, 15.0, 1000);
            let (b, qb, db) = draw(&base, &c, 15.0, 1000);
            assert_eq!((a, qa, da), (b, qb, db));
            let (_, _, other) = draw(&base, &c, 15.0, 1001);
            assert_ne!(da, other);
            assert!((da.ruler_angle_deg - 15.0).abs() <= c.ruler_angle_deg);
            let w = &base.simulator.world;
            assert!((da.paper_height_m - w.paper_height_m).abs() <= c.paper_height_m + 1e-15);
            for s in da.joint_friction_scale {
                assert!(s >= c.friction_scale[0] && s <= c.friction_scale[1]);
            }
            let height = da.start_m[2] - w.paper_height_m;
            assert!(height >= c.start_height_m[0] && height <= c.start_height_m[1]);
        }
    }

    #[test]
    fn conditions_are_named() {
        assert_eq!("hard".parse::<Conditions>().unwrap(), Conditions::HARD);
        let e = "easy".parse::<Conditions>().unwrap_err();
        assert_eq!(e, UnknownConditions("easy".into()));
        assert!(e.to_string().contains("paper or hard"), "{e}");
    }
}
