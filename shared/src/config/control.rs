//! `[control]`: the controller's gains and the nominal model of a Touch arm (paper, Table I).
//! Both arms share that model unless `[control.master]` or `[control.slave]` give an arm its
//! own values (what `bilateral identify` measures): each key there overrides the shared one for
//! that arm only, so a file without those tables means what it meant before they existed.

use super::check::{invalid, non_negative, non_negative3, positive, positive3};
use super::{AssistConfig, ConfigError, EnvelopeConfig, RemoteTeleopConfig};
use crate::units::Joint3;
use serde::{Deserialize, Serialize};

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
    /// Nominal joint inertias J1..J3 (kg·m²), both arms unless their own table gives others.
    /// Table I: 4.0, 8.21, 3.43 ×10⁻³.
    pub inertia_kg_m2: Joint3,
    /// Nominal gravity torque amplitudes: joint 2 `M2 cos θ2`, joint 3 `M3 sin θ3` (N·m).
    /// Table I: M2 = M3 = 95 mN·m; joint 1 (vertical axis) has none.
    pub gravity_nm: Joint3,
    /// Nominal viscous friction D (N·m·s/rad). Table I prints "12 Nms/rad" among milli-units;
    /// 12 N·m·s/rad would exceed the Touch's torque at 0.03 rad/s, so it is read as 12 mN·m·s/rad.
    pub viscous_nms_per_rad: Joint3,
    /// Nominal Coulomb friction (N·m). Not in the paper's table; near the simulator's default
    /// arms (`bilateral identify` measures each arm's, docs/identification.md).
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
    /// A chunked policy's (model 3's) chunks are blended into one master command per tick by
    /// ACT's temporal ensembling: every live chunk covering the tick gives its value there
    /// (interpolated between its policy steps), weighted `exp(-m i)` with `i = 0` the oldest;
    /// this is `m`. 0 is a plain mean; ACT used 0.01.
    pub chunk_ensemble_decay: f64,
    /// The safety envelope of autonomous modes (and of assisted autonomy).
    pub envelope: EnvelopeConfig,
    /// Assisted autonomy: the policy's pull on the master and the intervention detector.
    pub assist: AssistConfig,
    /// Master and slave on two machines: the split law's link timeout and delay compensation.
    pub remote: RemoteTeleopConfig,
    /// The master's own nominal parameters, where they differ from the shared ones above
    /// (`bilateral identify` measures and writes them); a key left out is the shared value.
    #[serde(skip_serializing_if = "ArmNominalConfig::is_empty")]
    pub master: ArmNominalConfig,
    /// The slave's own nominal parameters, as `master`.
    #[serde(skip_serializing_if = "ArmNominalConfig::is_empty")]
    pub slave: ArmNominalConfig,
}

/// One of the two arms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArmRole {
    /// The master, moved by the operator.
    Master,
    /// The slave, holding the pencil.
    Slave,
}

impl ArmRole {
    /// Both arms, master first.
    pub const BOTH: [ArmRole; 2] = [ArmRole::Master, ArmRole::Slave];

    /// `master` or `slave`, as in the config's table names.
    pub fn name(self) -> &'static str {
        match self {
            ArmRole::Master => "master",
            ArmRole::Slave => "slave",
        }
    }

    /// The other arm.
    pub fn other(self) -> ArmRole {
        match self {
            ArmRole::Master => ArmRole::Slave,
            ArmRole::Slave => ArmRole::Master,
        }
    }
}

/// One arm's nominal model, resolved: its own table's keys where given, else the shared ones.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmNominal {
    /// Joint inertias J1..J3 (kg·m²).
    pub inertia_kg_m2: Joint3,
    /// Gravity amplitudes `[0, M2, M3]` (N·m).
    pub gravity_nm: Joint3,
    /// Viscous friction (N·m·s/rad).
    pub viscous_nms_per_rad: Joint3,
    /// Coulomb friction (N·m).
    pub coulomb_nm: Joint3,
}

/// `[control.master]` or `[control.slave]`: one arm's nominal parameters where they differ
/// from `[control]`'s shared ones. Every key is optional; a file without these tables gives
/// both arms the shared values, as before the tables existed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmNominalConfig {
    /// Joint inertias J1..J3 (kg·m²).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inertia_kg_m2: Option<Joint3>,
    /// Gravity amplitudes: joint 2 `M2 cos θ2`, joint 3 `M3 sin θ3` (N·m); joint 1 has none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gravity_nm: Option<Joint3>,
    /// Viscous friction (N·m·s/rad).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub viscous_nms_per_rad: Option<Joint3>,
    /// Coulomb friction (N·m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coulomb_nm: Option<Joint3>,
}

impl ArmNominalConfig {
    /// Whether no key is set (the arm uses the shared values).
    pub fn is_empty(&self) -> bool {
        self == &Self::default()
    }

    /// Every key set to `nominal`'s value.
    pub fn from_nominal(nominal: &ArmNominal) -> Self {
        Self {
            inertia_kg_m2: Some(nominal.inertia_kg_m2),
            gravity_nm: Some(nominal.gravity_nm),
            viscous_nms_per_rad: Some(nominal.viscous_nms_per_rad),
            coulomb_nm: Some(nominal.coulomb_nm),
        }
    }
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
            chunk_ensemble_decay: 0.01,
            envelope: EnvelopeConfig::default(),
            assist: AssistConfig::default(),
            remote: RemoteTeleopConfig::default(),
            master: ArmNominalConfig::default(),
            slave: ArmNominalConfig::default(),
        }
    }
}

impl ControlConfig {
    /// The nominal model of `arm`: its own table's keys (`[control.master]`,
    /// `[control.slave]`) where given, the shared `[control]` ones otherwise.
    pub fn nominal(&self, arm: ArmRole) -> ArmNominal {
        let own = self.arm_table(arm);
        ArmNominal {
            inertia_kg_m2: own.inertia_kg_m2.unwrap_or(self.inertia_kg_m2),
            gravity_nm: own.gravity_nm.unwrap_or(self.gravity_nm),
            viscous_nms_per_rad: own.viscous_nms_per_rad.unwrap_or(self.viscous_nms_per_rad),
            coulomb_nm: own.coulomb_nm.unwrap_or(self.coulomb_nm),
        }
    }

    /// The table of `arm`'s own parameters.
    pub fn arm_table(&self, arm: ArmRole) -> &ArmNominalConfig {
        match arm {
            ArmRole::Master => &self.master,
            ArmRole::Slave => &self.slave,
        }
    }

    /// The table of `arm`'s own parameters, to change.
    pub fn arm_table_mut(&mut self, arm: ArmRole) -> &mut ArmNominalConfig {
        match arm {
            ArmRole::Master => &mut self.master,
            ArmRole::Slave => &mut self.slave,
        }
    }

    /// Checks every value of `[control]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("control.period_s", self.period_s)?;
        positive("control.cutoff_rad_s", self.cutoff_rad_s)?;
        positive("control.kp", self.kp)?;
        positive("control.kv", self.kv)?;
        non_negative("control.kf", self.kf)?;
        positive3("control.inertia_kg_m2", self.inertia_kg_m2)?;
        non_negative3("control.gravity_nm", self.gravity_nm)?;
        non_negative3("control.viscous_nms_per_rad", self.viscous_nms_per_rad)?;
        non_negative3("control.coulomb_nm", self.coulomb_nm)?;
        for arm in ArmRole::BOTH {
            let own = self.arm_table(arm);
            let key = |name: &str| format!("control.{}.{name}", arm.name());
            if let Some(v) = own.inertia_kg_m2 {
                positive3(&key("inertia_kg_m2"), v)?;
            }
            if let Some(v) = own.gravity_nm {
                non_negative3(&key("gravity_nm"), v)?;
            }
            if let Some(v) = own.viscous_nms_per_rad {
                non_negative3(&key("viscous_nms_per_rad"), v)?;
            }
            if let Some(v) = own.coulomb_nm {
                non_negative3(&key("coulomb_nm"), v)?;
            }
        }
        positive3("control.torque_limit_nm", self.torque_limit_nm)?;
        if !(self.mode_blend_s.is_finite() && (0.0..=2.0).contains(&self.mode_blend_s)) {
            return invalid(
                "control.mode_blend_s",
                format!("must be within 0..=2 s, got {}", self.mode_blend_s),
            );
        }
        if !(self.chunk_ensemble_decay.is_finite()
            && (0.0..=10.0).contains(&self.chunk_ensemble_decay))
        {
            return invalid(
                "control.chunk_ensemble_decay",
                format!("must be within 0..=10, got {}", self.chunk_ensemble_decay),
            );
        }
        self.envelope.validate()?;
        self.assist.validate(&self.torque_limit_nm)?;
        self.remote.validate(self.period_s)?;
        if self.cutoff_rad_s * self.period_s >= 1.0 {
            return invalid(
                "control.cutoff_rad_s",
                format!(
                    "cut-off {} rad/s is too high for a period of {} s",
                    self.cutoff_rad_s, self.period_s
                ),
            );
        }
        Ok(())
    }
}
