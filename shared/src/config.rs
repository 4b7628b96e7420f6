//! The one TOML configuration of the runtime. Every key has a default; the defaults of
//! `[control]` and `[normalization]` are the paper's Tables I, II and III (converted to SI), the
//! rest describe the simulated lab (arms, paper, ruler, operator). Unknown keys are refused by
//! serde (`deny_unknown_fields`, the message names the key); values are then checked by
//! [`Config::validate`], whose errors name the key as a dotted path (`control.kp`).

use crate::units::Joint3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The text is not valid TOML for this schema (unknown key, wrong type, ...).
    #[error("invalid config{}: {message}", origin.as_deref().map(|o| format!(" {o}")).unwrap_or_default())]
    Parse {
        /// The file, if the text came from one.
        origin: Option<String>,
        /// toml's message, which names the key and shows the line.
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("invalid config value `{key}`{}: {reason}", origin.as_deref().map(|o| format!(" in {o}")).unwrap_or_default())]
    Invalid {
        /// The file, if the text came from one.
        origin: Option<String>,
        /// Dotted path of the key, e.g. `control.kp` or `normalization.model1.angle_rad`.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The controller: the paper's Table I.
    pub control: ControlConfig,
    /// Min-max normalisation ranges of the policies: the paper's Tables II and III.
    pub normalization: NormalizationConfig,
    /// The simulated device: both arms and the slave's world.
    pub simulator: SimulatorConfig,
    /// The virtual operator holding the master in the simulator.
    pub operator: OperatorConfig,
    /// Settings every process shares.
    pub runtime: RuntimeConfig,
    /// The device process.
    pub device: DeviceConfig,
    /// The logger process.
    pub logger: LoggerConfig,
    /// The inference process.
    pub inference: InferenceConfig,
    /// Data set and training of the policies (paper, Sec. III and IV-C).
    pub training: TrainingConfig,
    /// The zenoh bridge to another machine (`bilateral-bridge`).
    pub bridge: crate::bridge_config::BridgeConfig,
}

/// Data set and training of the policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainingConfig {
    /// Period at which the policy is stepped and the data sampled (s).
    pub policy_period_s: f64,
    /// How far ahead the targets are (s). The paper: 20 ms.
    pub horizon_s: f64,
    /// Start of each demonstration dropped as master/slave synchronisation (s). The paper: 5 s.
    pub drop_first_s: f64,
    /// Sample each input and target as its mean over one policy period (an anti-alias filter
    /// before going from 1 kHz to the policy rate) instead of its value at the period's tick.
    pub average_over_period: bool,
    /// Length of the random windows each step trains on (s). The paper: 2 s.
    pub window_s: f64,
    /// Windows per training step.
    pub batch: usize,
    /// Training steps.
    pub iterations: usize,
    /// Adam learning rate at the first step.
    pub learning_rate: f64,
    /// Learning rate at the last step; it decays linearly from `learning_rate`.
    pub learning_rate_final: f64,
    /// Units per LSTM layer. The paper: 100.
    pub hidden_size: usize,
    /// LSTM layers. The paper: 2.
    pub layers: usize,
    /// Models (1, 2) trained in standardised units: each input, and each output's learned term
    /// (model 2: its residual over the bilateral prior), by its training-set mean and standard
    /// deviation, the loss weighing each output by its own spread; folded into the exported
    /// weights, so the model file and its min-max normalisation are unchanged. Measured: it
    /// lets model 1 learn its small torque references; model 2 did worse in closed loop with it.
    pub standardize_models: Vec<u32>,
    /// Standard deviation of Gaussian noise added to every input the LSTM sees in training
    /// (standardised units if the model is standardised, else normalised units); 0: none. A
    /// regulariser against memorising the few demonstrations (the skip term sees the clean
    /// input); 0.1 did not help model 1 on the held-out demonstration.
    pub input_noise: f64,
    /// Seed of the initial weights and of the window draws.
    pub seed: u64,
    /// Episode held out for validation (file name without `.mcap`); empty: the last in name order.
    pub validation_episode: String,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            policy_period_s: 0.02,
            horizon_s: 0.02,
            drop_first_s: 5.0,
            average_over_period: true,
            window_s: 2.0,
            batch: 16,
            iterations: 2500,
            learning_rate: 1e-3,
            learning_rate_final: 3e-4,
            hidden_size: 100,
            layers: 2,
            standardize_models: vec![1],
            input_noise: 0.0,
            seed: 1,
            validation_episode: String::new(),
        }
    }
}

/// Settings every process shares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// iceoryx2 `global.prefix` of every shared-memory file: deployments with different
    /// prefixes never see each other.
    pub prefix: String,
    /// Period of each service's health frame (s).
    pub health_period_s: f64,
    /// SCHED_FIFO priority the device and control processes ask for (1-99), with their memory
    /// locked; 0 asks for nothing. Refusal is reported, not fatal.
    pub realtime_priority: u8,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            prefix: "bilateral_".into(),
            health_period_s: 0.1,
            realtime_priority: 0,
        }
    }
}

/// The device process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceConfig {
    /// Ticks without a fresh torque command after which the device applies zero torque.
    pub command_timeout_ticks: u32,
    /// How far into each tick the device waits for control's command for this tick's sample
    /// before applying the newest it has (fraction of the period).
    pub command_wait_fraction: f64,
    /// Seed of the simulated operator's demonstration.
    pub seed: u64,
    /// Which arms: `simulator` (the default) or `touch` (two Geomagic Touch through OpenHaptics).
    pub backend: DeviceBackend,
    /// The Touch backend's library and device names.
    pub touch: TouchConfig,
}

impl Default for DeviceConfig {
    fn default() -> Self {
        Self {
            command_timeout_ticks: 3,
            command_wait_fraction: 0.7,
            seed: 1,
            backend: DeviceBackend::Simulator,
            touch: TouchConfig::default(),
        }
    }
}

/// Which arms the device process drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceBackend {
    /// The physics simulator of both arms and the slave's world.
    Simulator,
    /// Two Geomagic Touch arms through OpenHaptics' HD API.
    Touch,
}

/// Two Geomagic Touch arms through OpenHaptics' HD API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TouchConfig {
    /// The HD library, loaded at run time: a file name is looked up by the dynamic linker
    /// (`LD_LIBRARY_PATH`, /usr/lib), a path is used as it is.
    pub library: String,
    /// The master's device name, as Touch Setup shows it.
    pub master: String,
    /// The slave's device name.
    pub slave: String,
}

impl Default for TouchConfig {
    fn default() -> Self {
        Self {
            library: "libHD.so".into(),
            master: "Master".into(),
            slave: "Slave".into(),
        }
    }
}

/// The logger process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggerConfig {
    /// Directory of the episode files.
    pub episode_dir: String,
    /// Uncompressed size at which an MCAP chunk is closed and written (bytes).
    pub chunk_size_bytes: u64,
    /// Longest time a received frame waits in memory before its chunk is written (s).
    pub flush_period_s: f64,
    /// zstd compression level of the chunks.
    pub zstd_level: u32,
}

impl Default for LoggerConfig {
    fn default() -> Self {
        Self {
            episode_dir: "episodes".into(),
            chunk_size_bytes: 256 * 1024,
            flush_period_s: 0.25,
            zstd_level: 3,
        }
    }
}

/// The inference process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InferenceConfig {
    /// ONNX policy loaded at start; empty: none until `bilateral model load` (relative paths
    /// are taken from the working directory).
    pub model: String,
    /// ONNX Runtime shared library; empty: `$BILATERAL_ONNXRUNTIME`, else the copy
    /// `deploy/fetch-onnxruntime.sh` fetched into `target/onnxruntime/`.
    pub onnxruntime_library: String,
    /// Time after its step at which a policy command expires and control stops using it (s).
    /// Three policy periods by default: one late step is bridged, a stalled process is not.
    pub expiry_s: f64,
}

impl Default for InferenceConfig {
    fn default() -> Self {
        Self {
            model: String::new(),
            onnxruntime_library: String::new(),
            expiry_s: 0.06,
        }
    }
}

impl InferenceConfig {
    /// The configured ONNX Runtime library, if one is set.
    pub fn library(&self) -> Option<&Path> {
        (!self.onnxruntime_library.is_empty()).then(|| Path::new(&self.onnxruntime_library))
    }
}

/// Controller gains and the nominal model of a Touch arm (paper, Table I).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Control period (s). The paper runs at 1 kHz.
    pub period_s: f64,
    /// Cut-off g of the pseudo-derivative and of both observers (rad/s). Table I: 40.
    pub cutoff_rad_s: f64,
    /// Position feedback gain Kp (1/s²). Table I: 100.
    pub kp: f64,
    /// Velocity feedback gain Kv (1/s). Table I: 20.
    pub kv: f64,
    /// Force feedback gain Kf (dimensionless). Table I: 1.0.
    pub kf: f64,
    /// Nominal joint inertias J1..J3 (kg·m²). Table I: 4.0, 8.21, 3.43 ×10⁻³.
    pub inertia_kg_m2: Joint3,
    /// Nominal gravity torque amplitudes: joint 2 `M2 cos θ2`, joint 3 `M3 sin θ3` (N·m).
    /// Table I: M2 = M3 = 95 mN·m; joint 1 (vertical axis) has none.
    pub gravity_nm: Joint3,
    /// Nominal viscous friction D (N·m·s/rad). Table I prints "12 Nms/rad" among milli-units;
    /// 12 N·m·s/rad would exceed the Touch's torque at 0.03 rad/s, so it is read as 12 mN·m·s/rad.
    pub viscous_nms_per_rad: Joint3,
    /// Nominal Coulomb friction (N·m). Not in the paper's table; identified on the simulator.
    pub coulomb_nm: Joint3,
    /// Motor torque limits, both arms (N·m). The OpenHaptics joint-torque sample clamps the
    /// Touch to 200, 350, 200 mN·m.
    pub torque_limit_nm: Joint3,
    /// Compensate disturbances with the disturbance observer (the paper does).
    pub disturbance_observer: bool,
    /// Use the gravity model: removed from the reaction force estimate, and fed forward when
    /// the disturbance observer is off.
    pub gravity_compensation: bool,
    /// Use the friction model in the same two places.
    pub friction_compensation: bool,
    /// When the mode in effect changes (teleoperation, autonomous, hold), the torque
    /// references blend linearly from the old mode's to the new one's over this time, so the
    /// motors see no jump (s); 0 switches at once.
    pub mode_blend_s: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            period_s: 0.001,
            cutoff_rad_s: 40.0,
            kp: 100.0,
            kv: 20.0,
            kf: 1.0,
            inertia_kg_m2: [4.0e-3, 8.21e-3, 3.43e-3],
            gravity_nm: [0.0, 0.095, 0.095],
            viscous_nms_per_rad: [0.012, 0.012, 0.012],
            coulomb_nm: [0.003, 0.003, 0.003],
            torque_limit_nm: [0.2, 0.35, 0.2],
            disturbance_observer: true,
            gravity_compensation: true,
            friction_compensation: true,
            mode_blend_s: 0.1,
        }
    }
}

/// A per-joint min-max range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointRange {
    /// Lower end per joint.
    pub min: Joint3,
    /// Upper end per joint.
    pub max: Joint3,
}

impl JointRange {
    const fn new(min: Joint3, max: Joint3) -> Self {
        Self { min, max }
    }
}

/// Ranges of model 1 (Table II): slave inputs and slave torque reference outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Model1Ranges {
    /// Slave angle (rad).
    pub angle_rad: JointRange,
    /// Slave angular velocity (rad/s).
    pub velocity_rad_s: JointRange,
    /// Slave reaction torque (N·m).
    pub reaction_torque_nm: JointRange,
    /// Slave torque reference, the model's output (N·m).
    pub torque_reference_nm: JointRange,
}

impl Default for Model1Ranges {
    fn default() -> Self {
        Self {
            angle_rad: JointRange::new([-0.5, 0.1, 0.1], [0.5, 0.4, 0.5]),
            velocity_rad_s: JointRange::new([-0.35, -0.20, -0.05], [0.05, 0.05, 0.35]),
            reaction_torque_nm: JointRange::new([-0.25, -0.6, -0.1], [0.05, 0.05, 0.1]),
            torque_reference_nm: JointRange::new([-0.02, -0.025, -0.015], [0.02, 0.025, 0.015]),
        }
    }
}

/// Ranges of model 2 (Table III), used for its slave inputs and its master outputs alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Model2Ranges {
    /// Angle (rad).
    pub angle_rad: JointRange,
    /// Angular velocity (rad/s).
    pub velocity_rad_s: JointRange,
    /// Reaction torque (N·m).
    pub reaction_torque_nm: JointRange,
}

impl Default for Model2Ranges {
    fn default() -> Self {
        Self {
            angle_rad: JointRange::new([-0.5, 0.1, 0.1], [0.5, 0.4, 0.5]),
            velocity_rad_s: JointRange::new([-0.35, -0.20, -0.05], [0.05, 0.05, 0.35]),
            reaction_torque_nm: JointRange::new([-0.25, -0.6, -0.1], [0.25, 0.6, 0.1]),
        }
    }
}

/// Normalisation ranges of both policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct NormalizationConfig {
    /// Table II.
    pub model1: Model1Ranges,
    /// Table III.
    pub model2: Model2Ranges,
}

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
    /// A trace within this distance of the edge counts as drawn along it (m).
    pub edge_tolerance_m: f64,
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
            kinematics: KinematicsConfig::default(),
            master: PlantConfig::default(),
            slave,
            world: WorldConfig::default(),
        }
    }
}

/// The virtual operator: a hand with task-space impedance performing the paper's three steps.
/// Pairs `[low, high]` are ranges from which each demonstration draws its value by seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
    /// Step 1: how long the hand holds at point 1 while master and slave synchronise (s).
    pub hold_s: [f64; 2],
    /// Point 1 relative to the ruler's pivot, (x, y) (m), before the per-demonstration offset.
    pub start_offset_m: [f64; 2],
    /// Largest per-demonstration shift of point 1 in x and y (m).
    pub start_jitter_m: f64,
    /// Height of point 1 above the paper (m).
    pub start_height_m: [f64; 2],
    /// Step 2: time scale of the move from point 1 (s); the pencil is down on the paper after
    /// 40 % of it, and the hand starts to feel for the ruler after half of it.
    pub approach_s: [f64; 2],
    /// Step 2: speed of the forward move (+x, whatever the ruler's inclination) towards the
    /// ruler until the hand feels it (m/s).
    pub approach_speed_m_s: [f64; 2],
    /// Step 3: sliding speed along the edge (m/s).
    pub speed_m_s: [f64; 2],
    /// Step 3: length the hand intends to draw along the edge (m).
    pub line_length_m: [f64; 2],
    /// Force pressing the pencil down on the paper (N).
    pub press_down_n: [f64; 2],
    /// Force pressing the pencil against the edge (N).
    pub press_edge_n: [f64; 2],
    /// Hand stiffness (N/m).
    pub stiffness_n_per_m: [f64; 2],
    /// Hand damping (N·s/m).
    pub damping_n_s_per_m: f64,
    /// Amplitude of the hand's tremor (m).
    pub tremor_m: [f64; 2],
    /// Felt force against the ruler at which the hand knows it has reached it (N).
    pub contact_threshold_n: f64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            hold_s: [5.0, 5.4],
            start_offset_m: [-0.02, -0.004],
            start_jitter_m: 0.004,
            start_height_m: [0.001, 0.004],
            approach_s: [1.0, 1.5],
            approach_speed_m_s: [0.015, 0.025],
            speed_m_s: [0.012, 0.02],
            line_length_m: [0.04, 0.05],
            press_down_n: [0.6, 1.0],
            press_edge_n: [0.4, 0.7],
            stiffness_n_per_m: [300.0, 450.0],
            damping_n_s_per_m: 6.0,
            tremor_m: [0.00003, 0.0001],
            contact_threshold_n: 0.2,
        }
    }
}

impl Config {
    /// Reads, parses and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, Some(&path.display().to_string()))
    }

    /// Parses and validates TOML text; `origin` names the file in errors.
    pub fn parse(text: &str, origin: Option<&str>) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.map(str::to_owned),
            message: e.to_string(),
        })?;
        config.validate().map_err(|e| match e {
            ConfigError::Invalid { key, reason, .. } => ConfigError::Invalid {
                origin: origin.map(str::to_owned),
                key,
                reason,
            },
            other => other,
        })?;
        Ok(config)
    }

    /// The configuration as TOML text (every key, with its value).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the config always serialises")
    }

    /// Checks every value against its allowed range; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let c = &self.control;
        positive("control.period_s", c.period_s)?;
        positive("control.cutoff_rad_s", c.cutoff_rad_s)?;
        positive("control.kp", c.kp)?;
        positive("control.kv", c.kv)?;
        non_negative("control.kf", c.kf)?;
        positive3("control.inertia_kg_m2", c.inertia_kg_m2)?;
        non_negative3("control.gravity_nm", c.gravity_nm)?;
        non_negative3("control.viscous_nms_per_rad", c.viscous_nms_per_rad)?;
        non_negative3("control.coulomb_nm", c.coulomb_nm)?;
        positive3("control.torque_limit_nm", c.torque_limit_nm)?;
        if !(c.mode_blend_s.is_finite() && (0.0..=2.0).contains(&c.mode_blend_s)) {
            return invalid(
                "control.mode_blend_s",
                format!("must be within 0..=2 s, got {}", c.mode_blend_s),
            );
        }
        if c.cutoff_rad_s * c.period_s >= 1.0 {
            return invalid(
                "control.cutoff_rad_s",
                format!(
                    "cut-off {} rad/s is too high for a period of {} s",
                    c.cutoff_rad_s, c.period_s
                ),
            );
        }

        let n1 = &self.normalization.model1;
        range("normalization.model1.angle_rad", &n1.angle_rad)?;
        range("normalization.model1.velocity_rad_s", &n1.velocity_rad_s)?;
        range(
            "normalization.model1.reaction_torque_nm",
            &n1.reaction_torque_nm,
        )?;
        range(
            "normalization.model1.torque_reference_nm",
            &n1.torque_reference_nm,
        )?;
        let n2 = &self.normalization.model2;
        range("normalization.model2.angle_rad", &n2.angle_rad)?;
        range("normalization.model2.velocity_rad_s", &n2.velocity_rad_s)?;
        range(
            "normalization.model2.reaction_torque_nm",
            &n2.reaction_torque_nm,
        )?;

        let s = &self.simulator;
        if s.substeps == 0 || s.substeps > 1000 {
            return invalid(
                "simulator.substeps",
                format!("must be 1..=1000, got {}", s.substeps),
            );
        }
        non_negative("simulator.angle_quantum_rad", s.angle_quantum_rad)?;
        positive("simulator.kinematics.upper_arm_m", s.kinematics.upper_arm_m)?;
        positive("simulator.kinematics.forearm_m", s.kinematics.forearm_m)?;
        plant("simulator.master", &s.master)?;
        plant("simulator.slave", &s.slave)?;
        let w = &s.world;
        finite("simulator.world.paper_height_m", w.paper_height_m)?;
        if !(w.ruler_angle_deg.is_finite() && (-90.0..=90.0).contains(&w.ruler_angle_deg)) {
            return invalid(
                "simulator.world.ruler_angle_deg",
                format!("must be within -90..=90 degrees, got {}", w.ruler_angle_deg),
            );
        }
        finite(
            "simulator.world.ruler_pivot_m",
            w.ruler_pivot_m[0] + w.ruler_pivot_m[1],
        )?;
        finite(
            "simulator.world.protractor_center_m",
            w.protractor_center_m[0] + w.protractor_center_m[1],
        )?;
        positive("simulator.world.protractor_radius_m", w.protractor_radius_m)?;
        positive(
            "simulator.world.paper_stiffness_n_per_m",
            w.paper_stiffness_n_per_m,
        )?;
        non_negative(
            "simulator.world.paper_damping_n_s_per_m",
            w.paper_damping_n_s_per_m,
        )?;
        non_negative("simulator.world.paper_friction", w.paper_friction)?;
        positive(
            "simulator.world.edge_stiffness_n_per_m",
            w.edge_stiffness_n_per_m,
        )?;
        non_negative(
            "simulator.world.edge_damping_n_s_per_m",
            w.edge_damping_n_s_per_m,
        )?;
        non_negative("simulator.world.edge_friction", w.edge_friction)?;
        positive(
            "simulator.world.friction_smoothing_m_s",
            w.friction_smoothing_m_s,
        )?;
        positive("simulator.world.edge_height_m", w.edge_height_m)?;
        non_negative("simulator.world.trace_force_n", w.trace_force_n)?;
        positive("simulator.world.edge_tolerance_m", w.edge_tolerance_m)?;
        positive("simulator.world.success_length_m", w.success_length_m)?;

        let o = &self.operator;
        pair("operator.hold_s", o.hold_s, false)?;
        finite(
            "operator.start_offset_m",
            o.start_offset_m[0] + o.start_offset_m[1],
        )?;
        non_negative("operator.start_jitter_m", o.start_jitter_m)?;
        pair("operator.start_height_m", o.start_height_m, false)?;
        pair("operator.approach_s", o.approach_s, true)?;
        pair("operator.approach_speed_m_s", o.approach_speed_m_s, true)?;
        pair("operator.speed_m_s", o.speed_m_s, true)?;
        pair("operator.line_length_m", o.line_length_m, true)?;
        pair("operator.press_down_n", o.press_down_n, false)?;
        pair("operator.press_edge_n", o.press_edge_n, false)?;
        pair("operator.stiffness_n_per_m", o.stiffness_n_per_m, true)?;
        non_negative("operator.damping_n_s_per_m", o.damping_n_s_per_m)?;
        pair("operator.tremor_m", o.tremor_m, false)?;
        positive("operator.contact_threshold_n", o.contact_threshold_n)?;

        let r = &self.runtime;
        let prefix_ok = !r.prefix.is_empty()
            && r.prefix.len() <= 64
            && r.prefix
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !prefix_ok {
            return invalid(
                "runtime.prefix",
                format!(
                    "must be 1-64 letters, digits, '_' or '-', got {:?}",
                    r.prefix
                ),
            );
        }
        positive("runtime.health_period_s", r.health_period_s)?;
        if r.realtime_priority > 99 {
            return invalid(
                "runtime.realtime_priority",
                format!("must be 0-99, got {}", r.realtime_priority),
            );
        }
        let d = &self.device;
        if d.command_timeout_ticks == 0 {
            return invalid(
                "device.command_timeout_ticks",
                "must be at least 1, got 0".into(),
            );
        }
        if !(d.command_wait_fraction > 0.0 && d.command_wait_fraction < 1.0) {
            return invalid(
                "device.command_wait_fraction",
                format!("must be between 0 and 1, got {}", d.command_wait_fraction),
            );
        }
        let t = &d.touch;
        for (key, v) in [
            ("device.touch.library", &t.library),
            ("device.touch.master", &t.master),
            ("device.touch.slave", &t.slave),
        ] {
            if v.is_empty() {
                return invalid(key, "must not be empty".into());
            }
        }
        if t.master == t.slave {
            return invalid(
                "device.touch.slave",
                format!("must differ from device.touch.master ({:?})", t.master),
            );
        }
        let l = &self.logger;
        if l.episode_dir.is_empty() {
            return invalid("logger.episode_dir", "must not be empty".into());
        }
        if l.chunk_size_bytes < 1024 {
            return invalid(
                "logger.chunk_size_bytes",
                format!("must be at least 1024, got {}", l.chunk_size_bytes),
            );
        }
        positive("logger.flush_period_s", l.flush_period_s)?;
        let i = &self.inference;
        if !(i.expiry_s.is_finite() && i.expiry_s > 0.0 && i.expiry_s <= 1.0) {
            return invalid(
                "inference.expiry_s",
                format!("must be above 0 and at most 1 s, got {}", i.expiry_s),
            );
        }
        let t = &self.training;
        positive("training.policy_period_s", t.policy_period_s)?;
        positive("training.horizon_s", t.horizon_s)?;
        non_negative("training.drop_first_s", t.drop_first_s)?;
        positive("training.window_s", t.window_s)?;
        positive("training.learning_rate", t.learning_rate)?;
        positive("training.learning_rate_final", t.learning_rate_final)?;
        non_negative("training.input_noise", t.input_noise)?;
        if let Some(m) = t.standardize_models.iter().find(|m| !(1..=2).contains(*m)) {
            return invalid(
                "training.standardize_models",
                format!("{m} is not a model (1 or 2)"),
            );
        }
        for (key, v) in [
            ("training.batch", t.batch),
            ("training.iterations", t.iterations),
            ("training.hidden_size", t.hidden_size),
            ("training.layers", t.layers),
        ] {
            if v == 0 {
                return invalid(key, "must be at least 1, got 0".into());
            }
        }
        for (key, v) in [
            ("training.policy_period_s", t.policy_period_s),
            ("training.horizon_s", t.horizon_s),
        ] {
            let ticks = v / self.control.period_s;
            if (ticks - ticks.round()).abs() > 1e-9 {
                return invalid(
                    key,
                    format!(
                        "must be a whole number of control periods ({} s), got {v}",
                        self.control.period_s
                    ),
                );
            }
        }
        if !(1..=19).contains(&l.zstd_level) {
            return invalid(
                "logger.zstd_level",
                format!("must be 1..=19, got {}", l.zstd_level),
            );
        }
        self.bridge.validate()
    }
}

fn invalid<T>(key: &str, reason: String) -> Result<T, ConfigError> {
    Err(ConfigError::Invalid {
        origin: None,
        key: key.to_owned(),
        reason,
    })
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        invalid(key, format!("must be a finite number, got {v}"))
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        invalid(key, format!("must be greater than 0, got {v}"))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        invalid(key, format!("must be 0 or greater, got {v}"))
    }
}

fn positive3(key: &str, v: Joint3) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        positive(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

fn non_negative3(key: &str, v: Joint3) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        non_negative(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

fn range(key: &str, r: &JointRange) -> Result<(), ConfigError> {
    for i in 0..3 {
        let (lo, hi) = (r.min[i], r.max[i]);
        if !(lo.is_finite() && hi.is_finite()) {
            return invalid(key, format!("joint {}: min and max must be finite", i + 1));
        }
        if lo >= hi {
            return invalid(
                key,
                format!("joint {}: min ({lo}) must be less than max ({hi})", i + 1),
            );
        }
    }
    Ok(())
}

fn pair(key: &str, p: [f64; 2], strictly_positive: bool) -> Result<(), ConfigError> {
    if strictly_positive {
        positive(&format!("{key}[0]"), p[0])?;
    } else {
        non_negative(&format!("{key}[0]"), p[0])?;
    }
    finite(&format!("{key}[1]"), p[1])?;
    if p[0] > p[1] {
        return invalid(
            key,
            format!("low ({}) must not exceed high ({})", p[0], p[1]),
        );
    }
    Ok(())
}

fn plant(key: &str, p: &PlantConfig) -> Result<(), ConfigError> {
    positive3(&format!("{key}.inertia_kg_m2"), p.inertia_kg_m2)?;
    non_negative(&format!("{key}.reach_mass_kg"), p.reach_mass_kg)?;
    finite(
        &format!("{key}.elbow_coupling_kg_m2"),
        p.elbow_coupling_kg_m2,
    )?;
    non_negative3(&format!("{key}.gravity_nm"), p.gravity_nm)?;
    non_negative3(&format!("{key}.viscous_nms_per_rad"), p.viscous_nms_per_rad)?;
    non_negative3(&format!("{key}.coulomb_nm"), p.coulomb_nm)?;
    positive(
        &format!("{key}.coulomb_smoothing_rad_s"),
        p.coulomb_smoothing_rad_s,
    )?;
    positive3(&format!("{key}.torque_limit_nm"), p.torque_limit_nm)?;
    range(
        &format!("{key}.joint_min_rad/joint_max_rad"),
        &JointRange::new(p.joint_min_rad, p.joint_max_rad),
    )?;
    non_negative(
        &format!("{key}.limit_stiffness_nm_per_rad"),
        p.limit_stiffness_nm_per_rad,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_tables() {
        let c = Config::default();
        assert_eq!(c.control.cutoff_rad_s, 40.0);
        assert_eq!(
            (c.control.kp, c.control.kv, c.control.kf),
            (100.0, 20.0, 1.0)
        );
        assert_eq!(c.control.inertia_kg_m2, [4.0e-3, 8.21e-3, 3.43e-3]);
        assert_eq!(c.control.gravity_nm, [0.0, 0.095, 0.095]);
        assert_eq!(
            c.normalization.model1.reaction_torque_nm.min,
            [-0.25, -0.6, -0.1]
        );
        assert_eq!(
            c.normalization.model2.reaction_torque_nm.max,
            [0.25, 0.6, 0.1]
        );
        c.validate().expect("defaults are valid");
    }

    #[test]
    fn empty_text_gives_the_defaults_and_round_trips() {
        let c = Config::parse("", None).unwrap();
        assert_eq!(c, Config::default());
        let again = Config::parse(&c.to_toml(), None).unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn a_partial_table_keeps_the_other_defaults() {
        let c = Config::parse("[control]\nkp = 150.0\n", None).unwrap();
        assert_eq!(c.control.kp, 150.0);
        assert_eq!(c.control.kv, 20.0);
    }
}
