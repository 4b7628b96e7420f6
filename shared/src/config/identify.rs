//! `[identify]`: how `bilateral identify` moves an arm to measure its inertia, friction and
//! gravity, and the safe envelope it must stay in. Each joint in turn, the others held at
//! `pose_rad`: slow-to-fast constant-velocity sweeps over `pose ± amplitude_rad` in both
//! directions (friction and gravity; their smooth starts and stops accelerate the joint), then
//! a sinusoidal oscillation about the pose (inertia). Speeds, accelerations and torques are
//! bounded below the Touch's (with the defaults the simulated arms of `bilateral sim identify`
//! need at most 67 % of joint 2's torque limit, gravity being most of it, and under 50 % of
//! joints 1 and 3's, well inside the joint ranges); a measured angle, tip position, speed,
//! tracking error or torque beyond these bounds stops the run without writing anything.

use super::check::{finite, invalid, positive, positive3};
use super::ConfigError;
use crate::units::Joint3;
use serde::{Deserialize, Serialize};

/// The excitation and its envelope.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentifyConfig {
    /// The pose every joint's excitation is centred on (rad, joint 3 absolute). The default
    /// puts the tip at the task's reach (168 mm from the base axis, where joint 1's inertia is
    /// what it is while drawing) and 4 cm above the simulated paper.
    pub pose_rad: Joint3,
    /// Half the span of each joint's sweeps about the pose (rad).
    pub amplitude_rad: Joint3,
    /// Speeds of the constant-velocity sweeps, slowest first; each is swept up and down
    /// (rad/s).
    pub speeds_rad_s: [f64; 3],
    /// Peak acceleration of each joint at the sweeps' smooth starts and stops (rad/s²).
    pub acceleration_rad_s2: Joint3,
    /// Amplitude of each joint's oscillation about the pose (rad).
    pub oscillation_rad: Joint3,
    /// Frequency of the oscillation (Hz).
    pub oscillation_hz: f64,
    /// Full cycles of the oscillation (one more ramps it in and out).
    pub oscillation_cycles: u32,
    /// Pause at each end of a sweep (s).
    pub dwell_s: f64,
    /// Speed of the moves to the pose and between segments (rad/s).
    pub move_speed_rad_s: f64,
    /// How many times each joint's excitation is repeated.
    pub repetitions: u32,
    /// Position gain of the excitation's tracking, `J (Kp e + Kv ė + q̈_ref) + d̂` (1/s²); the
    /// default is the paper's Kp (stiffer gains ring with the observers' 40 rad/s filters).
    pub kp: f64,
    /// Velocity gain of the tracking (1/s).
    pub kv: f64,
    /// Largest torque the excitation may command, as a fraction of `control.torque_limit_nm`;
    /// a joint that needs more for `torque_over_ms` stops the run.
    pub torque_fraction: f64,
    /// How long a joint may ask for more than its torque budget before the run stops (ms).
    pub torque_over_ms: f64,
    /// Largest distance between the reference and the measured angle (rad): an arm that cannot
    /// follow (blocked, held, too weak) stops the run.
    pub max_tracking_error_rad: f64,
    /// Largest joint speed (rad/s), measured.
    pub max_speed_rad_s: f64,
    /// Lowest joint angles; joint 3's on the relative angle θ3 - θ2, as the linkage limits it
    /// (rad).
    pub joint_min_rad: Joint3,
    /// Highest joint angles, as `joint_min_rad` (rad).
    pub joint_max_rad: Joint3,
    /// Lowest x, y, z of either arm's tip in the base frame once it has been inside the box
    /// (m): the default keeps the slave's pencil 1 cm above the simulated paper.
    pub tip_min_m: [f64; 3],
    /// Highest x, y, z of the tip (m).
    pub tip_max_m: [f64; 3],
    /// Cut-off of the zero-phase low-pass the fit applies to angles and torques alike (Hz).
    pub filter_hz: f64,
    /// Samples slower than this are left out of the fit, where the smoothed Coulomb friction
    /// of the model cannot be told from stiction (rad/s).
    pub min_fit_speed_rad_s: f64,
    /// Length of `--verify`'s free motion, all joints at once (s).
    pub verify_seconds: f64,
    /// Time the torque takes to ramp to zero at the end, or after a stop (s).
    pub release_s: f64,
}

impl Default for IdentifyConfig {
    fn default() -> Self {
        Self {
            pose_rad: [0.0, 0.55, 0.42],
            amplitude_rad: [0.3, 0.25, 0.3],
            speeds_rad_s: [0.2, 0.45, 0.8],
            acceleration_rad_s2: [10.0, 8.0, 10.0],
            oscillation_rad: [0.06, 0.05, 0.06],
            oscillation_hz: 2.0,
            oscillation_cycles: 6,
            dwell_s: 0.25,
            move_speed_rad_s: 0.3,
            repetitions: 1,
            kp: 100.0,
            kv: 20.0,
            torque_fraction: 0.8,
            torque_over_ms: 50.0,
            max_tracking_error_rad: 0.08,
            max_speed_rad_s: 1.5,
            joint_min_rad: [-0.9, 0.05, -0.75],
            joint_max_rad: [0.9, 1.7, 1.2],
            tip_min_m: [0.05, -0.15, -0.085],
            tip_max_m: [0.3, 0.15, 0.05],
            filter_hz: 15.0,
            min_fit_speed_rad_s: 0.05,
            verify_seconds: 8.0,
            release_s: 1.0,
        }
    }
}

impl IdentifyConfig {
    /// Checks every value of `[identify]`; the error names the first bad key.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        for i in 0..3 {
            finite(&format!("identify.pose_rad[{i}]"), self.pose_rad[i])?;
        }
        positive3("identify.amplitude_rad", self.amplitude_rad)?;
        positive3("identify.acceleration_rad_s2", self.acceleration_rad_s2)?;
        positive3("identify.oscillation_rad", self.oscillation_rad)?;
        for i in 0..3 {
            let s = self.speeds_rad_s[i];
            positive(&format!("identify.speeds_rad_s[{i}]"), s)?;
            if s > self.max_speed_rad_s {
                return invalid(
                    &format!("identify.speeds_rad_s[{i}]"),
                    format!(
                        "{s} rad/s is above identify.max_speed_rad_s ({})",
                        self.max_speed_rad_s
                    ),
                );
            }
            if i > 0 && s <= self.speeds_rad_s[i - 1] {
                return invalid(
                    "identify.speeds_rad_s",
                    format!("speeds must rise, got {:?}", self.speeds_rad_s),
                );
            }
            if self.oscillation_rad[i] >= self.amplitude_rad[i] {
                return invalid(
                    &format!("identify.oscillation_rad[{i}]"),
                    format!(
                        "must be less than identify.amplitude_rad[{i}] ({})",
                        self.amplitude_rad[i]
                    ),
                );
            }
            let (lo, hi) = (self.joint_min_rad[i], self.joint_max_rad[i]);
            finite(&format!("identify.joint_min_rad[{i}]"), lo)?;
            finite(&format!("identify.joint_max_rad[{i}]"), hi)?;
            if lo >= hi {
                return invalid(
                    "identify.joint_min_rad",
                    format!(
                        "joint {}: min ({lo}) must be less than joint_max_rad ({hi})",
                        i + 1
                    ),
                );
            }
            let (lo, hi) = (self.tip_min_m[i], self.tip_max_m[i]);
            finite(&format!("identify.tip_min_m[{i}]"), lo)?;
            finite(&format!("identify.tip_max_m[{i}]"), hi)?;
            if lo >= hi {
                return invalid(
                    "identify.tip_min_m",
                    format!(
                        "axis {}: min ({lo}) must be less than tip_max_m ({hi})",
                        ["x", "y", "z"][i]
                    ),
                );
            }
        }
        positive("identify.max_speed_rad_s", self.max_speed_rad_s)?;
        positive("identify.oscillation_hz", self.oscillation_hz)?;
        if self.oscillation_cycles == 0 {
            return invalid("identify.oscillation_cycles", "must be at least 1".into());
        }
        for i in 0..3 {
            let peak = 2.0 * std::f64::consts::PI * self.oscillation_hz * self.oscillation_rad[i];
            if peak > self.max_speed_rad_s {
                return invalid(
                    &format!("identify.oscillation_rad[{i}]"),
                    format!(
                        "the oscillation's peak speed {peak:.2} rad/s is above identify.max_speed_rad_s ({})",
                        self.max_speed_rad_s
                    ),
                );
            }
        }
        positive("identify.dwell_s", self.dwell_s)?;
        positive("identify.move_speed_rad_s", self.move_speed_rad_s)?;
        if self.move_speed_rad_s > self.max_speed_rad_s {
            return invalid(
                "identify.move_speed_rad_s",
                format!(
                    "must not exceed identify.max_speed_rad_s ({})",
                    self.max_speed_rad_s
                ),
            );
        }
        if self.repetitions == 0 || self.repetitions > 20 {
            return invalid(
                "identify.repetitions",
                format!("must be 1..=20, got {}", self.repetitions),
            );
        }
        positive("identify.kp", self.kp)?;
        positive("identify.kv", self.kv)?;
        if !(self.torque_fraction > 0.0 && self.torque_fraction <= 1.0) {
            return invalid(
                "identify.torque_fraction",
                format!("must be within (0, 1], got {}", self.torque_fraction),
            );
        }
        positive("identify.torque_over_ms", self.torque_over_ms)?;
        positive(
            "identify.max_tracking_error_rad",
            self.max_tracking_error_rad,
        )?;
        positive("identify.filter_hz", self.filter_hz)?;
        if self.filter_hz * period_s >= 0.25 {
            return invalid(
                "identify.filter_hz",
                format!(
                    "{} Hz is too close to the sampling rate of {} Hz",
                    self.filter_hz,
                    1.0 / period_s
                ),
            );
        }
        if !(self.min_fit_speed_rad_s.is_finite() && self.min_fit_speed_rad_s >= 0.0)
            || self.min_fit_speed_rad_s >= self.speeds_rad_s[0]
        {
            return invalid(
                "identify.min_fit_speed_rad_s",
                format!(
                    "must be 0 or more and below the slowest sweep ({} rad/s), got {}",
                    self.speeds_rad_s[0], self.min_fit_speed_rad_s
                ),
            );
        }
        positive("identify.verify_seconds", self.verify_seconds)?;
        positive("identify.release_s", self.release_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_their_key() {
        IdentifyConfig::default().validate(0.001).unwrap();
        let bad = |f: fn(&mut IdentifyConfig), key: &str| {
            let mut c = IdentifyConfig::default();
            f(&mut c);
            let e = c.validate(0.001).expect_err(key);
            assert_eq!(e.key(), Some(key), "{e}");
        };
        bad(
            |c| c.speeds_rad_s = [0.5, 0.4, 0.8],
            "identify.speeds_rad_s",
        );
        bad(|c| c.speeds_rad_s[2] = 3.0, "identify.speeds_rad_s[2]");
        bad(
            |c| c.oscillation_rad[1] = 0.3,
            "identify.oscillation_rad[1]",
        );
        bad(|c| c.oscillation_hz = 5.0, "identify.oscillation_rad[0]");
        bad(|c| c.torque_fraction = 1.5, "identify.torque_fraction");
        bad(|c| c.tip_min_m[2] = 0.1, "identify.tip_min_m");
        bad(|c| c.repetitions = 0, "identify.repetitions");
        bad(|c| c.filter_hz = 400.0, "identify.filter_hz");
        bad(
            |c| c.min_fit_speed_rad_s = 0.3,
            "identify.min_fit_speed_rad_s",
        );
    }
}
