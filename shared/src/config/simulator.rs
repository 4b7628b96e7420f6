//! `[simulator]`: the simulated device: both arms (`master`, `slave`), their link lengths and
//! the slave's world (paper, ruler or protractor, contact).

use super::check::{
    finite, finite2, finite3, invalid, non_negative, non_negative3, positive, positive3,
};
use super::normalization::JointRange;
use super::ConfigError;
use crate::units::Joint3;
use serde::{Deserialize, Serialize};

/// Physical parameters of one simulated Touch arm (joint 3 absolute). Defaults are near the
/// controller's nominal model but deliberately not equal, so the observers have work to do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Constant part of the joint inertias, rotors and links (kg·m²).
    pub inertia_kg_m2: Joint3,
    /// Mass whose distance from the base axis is the arm's reach; adds `m·reach²` to joint 1's
    /// inertia (kg).
    pub reach_mass_kg: f64,
    /// Inertial coupling of joints 2 and 3 through the parallel linkage: `c·sin(θ3-θ2)` (kg·m²).
    pub elbow_coupling_kg_m2: f64,
    /// Gravity torque amplitudes: `[0, G2 cos θ2, G3 sin θ3]` (N·m).
    pub gravity_nm: Joint3,
    /// Viscous friction (N·m·s/rad).
    pub viscous_nms_per_rad: Joint3,
    /// Coulomb friction (N·m).
    pub coulomb_nm: Joint3,
    /// Velocity over which Coulomb friction ramps up (rad/s).
    pub coulomb_smoothing_rad_s: f64,
    /// Torque the motors can give; commands beyond are clipped (N·m).
    pub torque_limit_nm: Joint3,
    /// Lower joint limits; joint 3's is on the relative angle θ3-θ2 (rad).
    pub joint_min_rad: Joint3,
    /// Upper joint limits; joint 3's is on the relative angle θ3-θ2 (rad).
    pub joint_max_rad: Joint3,
    /// Stiffness of the mechanical end stops (N·m/rad).
    pub limit_stiffness_nm_per_rad: f64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            inertia_kg_m2: [3.7e-3, 8.7e-3, 3.2e-3],
            reach_mass_kg: 0.02,
            elbow_coupling_kg_m2: 3.0e-4,
            gravity_nm: [0.0, 0.097, 0.093],
            viscous_nms_per_rad: [0.014, 0.011, 0.013],
            coulomb_nm: [0.0032, 0.0034, 0.003],
            coulomb_smoothing_rad_s: 0.01,
            torque_limit_nm: [0.2, 0.35, 0.2],
            joint_min_rad: [-0.98, 0.0, -0.81],
            joint_max_rad: [0.98, 1.75, 1.25],
            limit_stiffness_nm_per_rad: 5.0,
        }
    }
}

/// Lengths of the Touch's links (both arms).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KinematicsConfig {
    /// Shoulder to elbow (m). The Touch: 133.35 mm.
    pub upper_arm_m: f64,
    /// Elbow to gimbal (m). The Touch: 133.35 mm.
    pub forearm_m: f64,
}

impl Default for KinematicsConfig {
    fn default() -> Self {
        Self {
            upper_arm_m: 0.13335,
            forearm_m: 0.13335,
        }
    }
}

/// The edge the pencil is drawn along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum EdgeKind {
    /// A straight ruler at `ruler_angle_deg`.
    #[default]
    Ruler,
    /// A protractor: a circular edge.
    Protractor,
}

/// The slave's world: paper on a pedestal, a ruler or a protractor, contact parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Whether the pedestal with paper and edge is there; without it the slave moves in free
    /// air (a lab's check of free-motion tracking).
    pub pedestal: bool,
    /// Height of the paper's surface in the base frame, z up (m).
    pub paper_height_m: f64,
    /// Which edge is on the paper.
    pub edge: EdgeKind,
    /// Inclination of the ruler (degrees): 0 is parallel to the pedestal's front (the edge runs
    /// along -y); positive turns it towards the base's forward direction.
    pub ruler_angle_deg: f64,
    /// A point of the ruler's edge about which it is inclined, (x, y) in the base frame (m).
    pub ruler_pivot_m: [f64; 2],
    /// Where the ruler's edge begins and ends, as distances from the pivot along the drawing
    /// direction (m): a 15 cm ruler reaching 3 cm behind the pivot.
    pub ruler_extent_m: [f64; 2],
    /// Depth of the ruler's body behind its edge (m).
    pub ruler_width_m: f64,
    /// Centre of the protractor's arc, (x, y) (m).
    pub protractor_center_m: [f64; 2],
    /// Radius of the protractor's arc (m).
    pub protractor_radius_m: f64,
    /// Penalty stiffness of the paper and pedestal (N/m).
    pub paper_stiffness_n_per_m: f64,
    /// Contact damping of the paper (N·s/m).
    pub paper_damping_n_s_per_m: f64,
    /// Friction coefficient of pencil on paper.
    pub paper_friction: f64,
    /// Penalty stiffness of the ruler or protractor edge (N/m).
    pub edge_stiffness_n_per_m: f64,
    /// Contact damping of the edge (N·s/m).
    pub edge_damping_n_s_per_m: f64,
    /// Friction coefficient of pencil on the edge.
    pub edge_friction: f64,
    /// Sliding speed over which Coulomb friction ramps up (m/s).
    pub friction_smoothing_m_s: f64,
    /// Height of the ruler or protractor above the paper (m).
    pub edge_height_m: f64,
    /// Normal force above which the pencil leaves a trace (N).
    pub trace_force_n: f64,
    /// A pencil mark farther than this from the edge is a stray mark, not part of the line (m).
    pub edge_tolerance_m: f64,
    /// Trace counts as drawn along the edge only where the pencil touches it: at most this far
    /// outside its face (m).
    pub edge_contact_m: f64,
    /// Length along the edge that counts as a success (m). The paper: 2 cm.
    pub success_length_m: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            pedestal: true,
            paper_height_m: -0.095,
            edge: EdgeKind::Ruler,
            ruler_angle_deg: 0.0,
            ruler_pivot_m: [0.16, 0.0],
            ruler_extent_m: [-0.03, 0.12],
            ruler_width_m: 0.03,
            protractor_center_m: [0.195, -0.02],
            protractor_radius_m: 0.035,
            paper_stiffness_n_per_m: 3000.0,
            paper_damping_n_s_per_m: 15.0,
            paper_friction: 0.25,
            edge_stiffness_n_per_m: 3000.0,
            edge_damping_n_s_per_m: 15.0,
            edge_friction: 0.15,
            friction_smoothing_m_s: 0.002,
            edge_height_m: 0.004,
            trace_force_n: 0.05,
            edge_tolerance_m: 0.002,
            edge_contact_m: 0.0005,
            success_length_m: 0.02,
        }
    }
}

/// The simulated device: two arms and the slave's world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulatorConfig {
    /// Integration steps inside each control period (stiff contact needs several).
    pub substeps: u32,
    /// Angle quantisation of the encoders (rad). About 0.05 mm at the tip, the Touch's
    /// nominal resolution.
    pub angle_quantum_rad: f64,
    /// Standard deviation of Gaussian noise added to every angle read, after the quantisation
    /// (rad); 0, none, by default. The evaluation draws it per trial (`hard`: 0.2-1 mrad).
    pub encoder_noise_rad: f64,
    /// Seed of that noise's generator.
    pub encoder_noise_seed: u64,
    /// Where both arms start when nobody holds the master (rad, joint 3 absolute); by default
    /// (absent) point 1 of the demonstration `device.seed` draws. An evaluation trial's own
    /// start pose, when the processes run it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub autonomous_start_rad: Option<Joint3>,
    /// Link lengths of both arms.
    pub kinematics: KinematicsConfig,
    /// The master arm.
    pub master: PlantConfig,
    /// The slave arm (a different unit: slightly different parameters).
    pub slave: PlantConfig,
    /// The slave's world.
    pub world: WorldConfig,
}

impl Default for SimulatorConfig {
    fn default() -> Self {
        let slave = PlantConfig {
            inertia_kg_m2: [3.8e-3, 8.9e-3, 3.3e-3],
            gravity_nm: [0.0, 0.098, 0.092],
            coulomb_nm: [0.0034, 0.0031, 0.0033],
            ..PlantConfig::default()
        };
        Self {
            substeps: 10,
            angle_quantum_rad: 4.0e-4,
            encoder_noise_rad: 0.0,
            encoder_noise_seed: 0,
            autonomous_start_rad: None,
            kinematics: KinematicsConfig::default(),
            master: PlantConfig::default(),
            slave,
            world: WorldConfig::default(),
        }
    }
}

impl SimulatorConfig {
    /// Checks every value of `[simulator]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.substeps == 0 || self.substeps > 1000 {
            return invalid(
                "simulator.substeps",
                format!("must be 1..=1000, got {}", self.substeps),
            );
        }
        non_negative("simulator.angle_quantum_rad", self.angle_quantum_rad)?;
        if !(self.encoder_noise_rad.is_finite() && (0.0..=0.1).contains(&self.encoder_noise_rad)) {
            return invalid(
                "simulator.encoder_noise_rad",
                format!("must be within 0..=0.1 rad, got {}", self.encoder_noise_rad),
            );
        }
        if let Some(q) = self.autonomous_start_rad {
            finite3("simulator.autonomous_start_rad", q)?;
        }
        positive(
            "simulator.kinematics.upper_arm_m",
            self.kinematics.upper_arm_m,
        )?;
        positive("simulator.kinematics.forearm_m", self.kinematics.forearm_m)?;
        self.master.validate("simulator.master")?;
        self.slave.validate("simulator.slave")?;
        self.world.validate("simulator.world")
    }
}

impl PlantConfig {
    /// Checks one arm's parameters; `key` is the arm's table (`simulator.master`).
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        positive3(&format!("{key}.inertia_kg_m2"), self.inertia_kg_m2)?;
        non_negative(&format!("{key}.reach_mass_kg"), self.reach_mass_kg)?;
        finite(
            &format!("{key}.elbow_coupling_kg_m2"),
            self.elbow_coupling_kg_m2,
        )?;
        non_negative3(&format!("{key}.gravity_nm"), self.gravity_nm)?;
        non_negative3(
            &format!("{key}.viscous_nms_per_rad"),
            self.viscous_nms_per_rad,
        )?;
        non_negative3(&format!("{key}.coulomb_nm"), self.coulomb_nm)?;
        positive(
            &format!("{key}.coulomb_smoothing_rad_s"),
            self.coulomb_smoothing_rad_s,
        )?;
        positive3(&format!("{key}.torque_limit_nm"), self.torque_limit_nm)?;
        JointRange::new(self.joint_min_rad, self.joint_max_rad)
            .validate(&format!("{key}.joint_min_rad/joint_max_rad"))?;
        non_negative(
            &format!("{key}.limit_stiffness_nm_per_rad"),
            self.limit_stiffness_nm_per_rad,
        )
    }
}

impl WorldConfig {
    /// Checks the slave's world; `key` is its table (`simulator.world`).
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        let k = |name: &str| format!("{key}.{name}");
        finite(&k("paper_height_m"), self.paper_height_m)?;
        if !(self.ruler_angle_deg.is_finite() && (-90.0..=90.0).contains(&self.ruler_angle_deg)) {
            return invalid(
                &k("ruler_angle_deg"),
                format!(
                    "must be within -90..=90 degrees, got {}",
                    self.ruler_angle_deg
                ),
            );
        }
        finite2(&k("ruler_pivot_m"), self.ruler_pivot_m)?;
        finite2(&k("protractor_center_m"), self.protractor_center_m)?;
        positive(&k("protractor_radius_m"), self.protractor_radius_m)?;
        positive(&k("paper_stiffness_n_per_m"), self.paper_stiffness_n_per_m)?;
        non_negative(&k("paper_damping_n_s_per_m"), self.paper_damping_n_s_per_m)?;
        non_negative(&k("paper_friction"), self.paper_friction)?;
        positive(&k("edge_stiffness_n_per_m"), self.edge_stiffness_n_per_m)?;
        non_negative(&k("edge_damping_n_s_per_m"), self.edge_damping_n_s_per_m)?;
        non_negative(&k("edge_friction"), self.edge_friction)?;
        positive(&k("friction_smoothing_m_s"), self.friction_smoothing_m_s)?;
        positive(&k("edge_height_m"), self.edge_height_m)?;
        non_negative(&k("trace_force_n"), self.trace_force_n)?;
        positive(&k("edge_tolerance_m"), self.edge_tolerance_m)?;
        non_negative(&k("edge_contact_m"), self.edge_contact_m)?;
        positive(&k("ruler_width_m"), self.ruler_width_m)?;
        let [a0, a1] = self.ruler_extent_m;
        if !(a0.is_finite() && a1.is_finite() && a0 < a1) {
            return invalid(
                &k("ruler_extent_m"),
                format!("the ruler must begin before it ends, got [{a0}, {a1}]"),
            );
        }
        positive(&k("success_length_m"), self.success_length_m)
    }
}
