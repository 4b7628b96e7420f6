//! Assisted autonomy's pure parts (`ControlMode::Assist`, `[control.assist]`): the policy's
//! compliant pull on the master, the detector that tells when the operator's hand is correcting
//! the policy, and the policy's authority over the pull, which falls while the operator corrects
//! and rises back after the release, in ramps, so the motors see no step.

use crate::arm_observer::ArmEstimate;
use crate::bilateral_law::ArmCommand;
use shared::config::AssistConfig;
use shared::Joint3;

/// The pull towards the policy's master `command` on the master arm `master` at authority
/// `authority` (0..=1): `α (K (θ* - θ) + B (ω* - ω))` per joint, clamped at `pull_limit_nm`
/// (N·m). A non-finite joint pulls 0.
pub fn pull(
    config: &AssistConfig,
    command: &ArmCommand,
    master: &ArmEstimate,
    authority: f64,
) -> Joint3 {
    let a = authority.clamp(0.0, 1.0);
    std::array::from_fn(|i| {
        let raw = a
            * (config.stiffness_nm_per_rad[i] * (command.angle[i] - master.angle[i])
                + config.damping_nms_per_rad[i] * (command.velocity[i] - master.velocity[i]));
        let limit = config.pull_limit_nm[i];
        if raw.is_finite() {
            raw.clamp(-limit, limit)
        } else {
            0.0
        }
    })
}

/// Whether the operator is correcting the policy, from the hand's force at the stylus: on once
/// it has been above `intervene_force_n` for `intervene_after_s`, off once it has been below
/// `release_force_n` for `release_after_s`; between the two thresholds it keeps its state.
#[derive(Debug, Clone, PartialEq)]
pub struct InterventionDetector {
    on_n: f64,
    off_n: f64,
    /// Smoothing of the force per tick (0..=1; 1 takes each tick's force as it is).
    smoothing: f64,
    filtered: Option<f64>,
    on_ticks: u32,
    off_ticks: u32,
    intervening: bool,
    /// Ticks in a row beyond the threshold that would change the state.
    run: u32,
    interventions: u64,
}

impl InterventionDetector {
    /// A detector at control period `period_s`, not intervening.
    pub fn new(config: &AssistConfig, period_s: f64) -> Self {
        let ticks = |s: f64| ((s / period_s).round() as u32).max(1);
        let smoothing = if config.force_filter_s > 0.0 {
            (period_s / (config.force_filter_s + period_s)).min(1.0)
        } else {
            1.0
        };
        Self {
            on_n: config.intervene_force_n,
            off_n: config.release_force_n,
            smoothing,
            filtered: None,
            on_ticks: ticks(config.intervene_after_s),
            off_ticks: ticks(config.release_after_s),
            intervening: false,
            run: 0,
            interventions: 0,
        }
    }

    /// One tick with the hand's force magnitude at the stylus (N), smoothed over
    /// `force_filter_s` (the reaction observer's estimate carries the encoders' noise); `None`
    /// when it cannot be told (a singular pose, a non-finite estimate), which keeps the state
    /// and restarts the dwell. Returns whether the operator is intervening after this tick.
    pub fn step(&mut self, force_n: Option<f64>) -> bool {
        let Some(raw) = force_n.filter(|f| f.is_finite()) else {
            self.run = 0;
            return self.intervening;
        };
        let f = match self.filtered {
            Some(last) => last + (raw - last) * self.smoothing,
            None => raw,
        };
        self.filtered = Some(f);
        let beyond = if self.intervening {
            f < self.off_n
        } else {
            f > self.on_n
        };
        self.run = if beyond { self.run + 1 } else { 0 };
        let needed = if self.intervening {
            self.off_ticks
        } else {
            self.on_ticks
        };
        if self.run >= needed {
            self.intervening = !self.intervening;
            self.run = 0;
            if self.intervening {
                self.interventions += 1;
            }
        }
        self.intervening
    }

    /// Whether the operator is intervening now.
    pub fn intervening(&self) -> bool {
        self.intervening
    }

    /// Interventions begun since this detector was made.
    pub fn interventions(&self) -> u64 {
        self.interventions
    }

    /// Back to not intervening, the dwell restarted (a new assisted run).
    pub fn reset(&mut self) {
        self.intervening = false;
        self.run = 0;
        self.filtered = None;
    }
}

/// The policy's authority over the pull, 0..=1: falls linearly from 1 to `authority_floor`
/// over `authority_fall_s` while the operator intervenes, rises linearly back to 1 over
/// `authority_rise_s` otherwise; cut to 0 at once when the policy's command is missing or
/// expired (and rising from there).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Authority {
    value: f64,
    floor: f64,
    fall: f64,
    rise: f64,
}

impl Authority {
    /// Full authority, ramps of `config` at control period `period_s`.
    pub fn new(config: &AssistConfig, period_s: f64) -> Self {
        let span = 1.0 - config.authority_floor;
        let per_tick = |s: f64| if s > 0.0 { span * period_s / s } else { 1.0 };
        Self {
            value: 1.0,
            floor: config.authority_floor,
            fall: per_tick(config.authority_fall_s),
            rise: per_tick(config.authority_rise_s),
        }
    }

    /// One tick; returns the authority for it.
    pub fn step(&mut self, intervening: bool) -> f64 {
        self.value = if intervening {
            if self.value > self.floor {
                (self.value - self.fall).max(self.floor)
            } else {
                // Below the floor after a cut: rises to it.
                (self.value + self.rise).min(self.floor)
            }
        } else {
            (self.value + self.rise).min(1.0)
        };
        self.value
    }

    /// No authority (a stale command): the next ticks rise from 0.
    pub fn cut(&mut self) {
        self.value = 0.0;
    }

    /// The authority now.
    pub fn value(&self) -> f64 {
        self.value
    }
}

/// The share of the slave's command the policy has at `authority`: 0 at `floor` and below (the
/// operator's correction drives the slave alone), rising linearly to 1 at full authority.
pub fn slave_share(authority: f64, floor: f64) -> f64 {
    if floor >= 1.0 {
        return 0.0;
    }
    ((authority - floor) / (1.0 - floor)).clamp(0.0, 1.0)
}

/// The command the slave follows in assist: the measured master's angle, velocity and reaction
/// torque, moved towards the policy's `command` by `share` (0: the master alone, teleoperation;
/// 1: the policy alone, as in autonomous model 2).
pub fn slave_command(master: &ArmCommand, command: &ArmCommand, share: f64) -> ArmCommand {
    let mix = |a: &Joint3, b: &Joint3| -> Joint3 {
        std::array::from_fn(|i| a[i] + (b[i] - a[i]) * share)
    };
    ArmCommand {
        angle: mix(&master.angle, &command.angle),
        velocity: mix(&master.velocity, &command.velocity),
        reaction: mix(&master.reaction, &command.reaction),
    }
}

/// The hand's force at the master's stylus (N), magnitude, from the master's reaction torque
/// (the torque the arm exerts on the hand, opposite to the hand's): `|J⁻ᵀ τ|`; `None` at a
/// singular pose.
pub fn hand_force_n(links: [f64; 2], master: &ArmEstimate) -> Option<f64> {
    shared::kinematics::tip_force(links, &master.angle, &master.reaction)
        .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detector() -> InterventionDetector {
        // 1 N on after 20 ms, 0.4 N off after 300 ms, at 1 kHz.
        let config = AssistConfig {
            intervene_force_n: 1.0,
            release_force_n: 0.4,
            force_filter_s: 0.0,
            ..AssistConfig::default()
        };
        InterventionDetector::new(&config, 0.001)
    }

    fn feed(d: &mut InterventionDetector, force: f64, ticks: usize) -> Vec<bool> {
        (0..ticks).map(|_| d.step(Some(force))).collect()
    }

    #[test]
    fn an_intervention_needs_the_force_above_its_threshold_for_the_dwell() {
        let mut d = detector();
        // Below the threshold, however long: nothing.
        assert!(feed(&mut d, 0.99, 1000).iter().all(|on| !on));
        // Above it for 19 ticks, then a dip: the dwell restarts.
        assert!(feed(&mut d, 1.5, 19).iter().all(|on| !on));
        assert!(!d.step(Some(0.9)));
        let on = feed(&mut d, 1.5, 20);
        assert_eq!(on.iter().position(|x| *x), Some(19), "on at the 20th tick");
        assert_eq!(d.interventions(), 1);
    }

    #[test]
    fn between_the_thresholds_it_keeps_its_state_and_the_release_needs_its_dwell() {
        let mut d = detector();
        feed(&mut d, 2.0, 20);
        assert!(d.intervening());
        // 0.4..1 N: the hysteresis band keeps it on.
        assert!(feed(&mut d, 0.6, 2000).iter().all(|on| *on));
        // Below 0.4 N for 299 ticks, then a push: still on, dwell restarted.
        assert!(feed(&mut d, 0.1, 299).iter().all(|on| *on));
        assert!(d.step(Some(0.5)));
        let on = feed(&mut d, 0.1, 300);
        assert_eq!(
            on.iter().position(|x| !x),
            Some(299),
            "off at the 300th tick"
        );
        // And the band keeps it off.
        assert!(feed(&mut d, 0.9, 1000).iter().all(|on| !on));
        assert_eq!(d.interventions(), 1);
    }

    #[test]
    fn the_force_is_smoothed_so_that_noise_around_the_release_does_not_hold_an_intervention() {
        let config = AssistConfig {
            force_filter_s: 0.03,
            ..AssistConfig::default()
        };
        let mut d = InterventionDetector::new(&config, 0.001);
        // A firm push: on.
        assert!((0..200).any(|_| d.step(Some(2.0))));
        // Let go, with noise between 0 and twice the release threshold around a mean below it:
        // smoothed, the force stays under the threshold and the release comes.
        let off = config.release_force_n;
        let noisy = (0..2000).map(|k| if k % 2 == 0 { 1.6 * off } else { 0.0 });
        assert!(noisy.map(|f| d.step(Some(f))).any(|on| !on));
    }

    #[test]
    fn a_force_that_cannot_be_told_changes_nothing_and_restarts_the_dwell() {
        let mut d = detector();
        feed(&mut d, 2.0, 19);
        assert!(!d.step(None));
        assert!(!d.step(Some(f64::NAN)));
        assert_eq!(feed(&mut d, 2.0, 20).iter().position(|x| *x), Some(19));
    }

    #[test]
    fn authority_ramps_to_its_floor_and_back_without_a_step_and_a_cut_is_at_once() {
        let cfg = AssistConfig::default();
        let mut a = Authority::new(&cfg, 0.001);
        let mut last = a.value();
        let mut largest = 0.0f64;
        let mut lowest = 1.0f64;
        for k in 0..2000 {
            let v = a.step((100..400).contains(&k));
            largest = largest.max((v - last).abs());
            lowest = lowest.min(v);
            last = v;
        }
        // 1 to 0.25 in 200 ms, back in 500 ms: at most 0.75/200 a tick.
        assert!((largest - 0.00375).abs() < 1e-12, "{largest}");
        assert!((lowest - 0.25).abs() < 1e-12, "{lowest}");
        assert_eq!(a.value(), 1.0);
        a.cut();
        assert_eq!(a.value(), 0.0);
        assert!((a.step(false) - 0.0015).abs() < 1e-12);
        // Cut while intervening: it rises to the floor, not beyond.
        a.cut();
        for _ in 0..1000 {
            a.step(true);
        }
        assert!((a.value() - 0.25).abs() < 1e-12);
    }

    #[test]
    fn the_pull_is_a_spring_damper_with_the_hands_torque_clamped_and_scaled() {
        let cfg = AssistConfig::default();
        let master = ArmEstimate {
            angle: [0.0, 0.3, 0.3],
            ..ArmEstimate::default()
        };
        let cmd = ArmCommand {
            angle: [0.01, 0.3, 1.3],
            velocity: [0.0, 1.0, 0.0],
            reaction: [0.0, 0.0, 0.05],
        };
        let p = pull(&cfg, &cmd, &master, 1.0);
        assert!((p[0] - 0.02).abs() < 1e-12, "2 N·m/rad over 10 mrad");
        assert!((p[1] - 0.05).abs() < 1e-12, "0.05 N·m·s/rad at 1 rad/s");
        assert_eq!(p[2], 0.1, "clamped at the pull limit");
        let half = pull(&cfg, &cmd, &master, 0.5);
        assert!((half[0] - 0.01).abs() < 1e-12);
        assert_eq!(pull(&cfg, &cmd, &master, 0.0), [0.0; 3]);
        // The reaction torque is not pulled on.
        let still = ArmCommand {
            angle: master.angle,
            velocity: [0.0; 3],
            reaction: [0.0, 0.02, 0.0],
        };
        assert_eq!(pull(&cfg, &still, &master, 1.0), [0.0; 3]);
        let bad = ArmCommand {
            angle: [f64::NAN; 3],
            ..still
        };
        assert_eq!(pull(&cfg, &bad, &master, 1.0), [0.0; 3]);
    }

    #[test]
    fn the_slave_follows_the_master_at_the_floor_and_the_policy_at_full_authority() {
        assert_eq!(slave_share(0.25, 0.25), 0.0);
        assert_eq!(slave_share(0.1, 0.25), 0.0);
        assert_eq!(slave_share(1.0, 0.25), 1.0);
        assert!((slave_share(0.625, 0.25) - 0.5).abs() < 1e-12);
        let master = ArmCommand {
            angle: [0.0, 0.2, 0.4],
            velocity: [0.0; 3],
            reaction: [0.0, 0.1, 0.0],
        };
        let policy = ArmCommand {
            angle: [0.1, 0.2, 0.2],
            velocity: [1.0, 0.0, 0.0],
            reaction: [0.0, -0.1, 0.0],
        };
        assert_eq!(slave_command(&master, &policy, 0.0), master);
        assert_eq!(slave_command(&master, &policy, 1.0), policy);
        let half = slave_command(&master, &policy, 0.5);
        assert!((half.angle[2] - 0.3).abs() < 1e-12 && half.reaction[1].abs() < 1e-12);
    }

    #[test]
    fn the_hands_force_is_read_at_the_stylus() {
        let links = [0.13335, 0.13335];
        let q = [0.1, 0.4, 0.6];
        let j = shared::kinematics::jacobian(links, &q);
        let f = [0.0, 0.0, -1.2];
        let tau: Joint3 = std::array::from_fn(|c| (0..3).map(|r| j[r][c] * f[r]).sum());
        let master = ArmEstimate {
            angle: q,
            reaction: tau,
            ..ArmEstimate::default()
        };
        assert!((hand_force_n(links, &master).unwrap() - 1.2).abs() < 1e-9);
    }
}
