//! The controller of both arms: one [`Controller::step`] per device sample, no clock, no I/O,
//! no allocation. Modes (see [`ControlMode`]):
//!
//! - teleoperation: the 4-channel law between master and slave;
//! - autonomous, model 1: the policy's torque reference drives the slave;
//! - autonomous, model 2: the policy's master angle/velocity/torque replace the master in the
//!   slave's law;
//! - assist: the slave follows the policy's master command (model 2 or 3) as in autonomous model
//!   2, blended with the measured master by the policy's authority; the master runs its half of
//!   the 4-channel law plus a compliant pull towards the policy's command ([`crate::assist`]),
//!   so the operator feels the policy and what the slave touches, and corrects by pushing back:
//!   the detected correction lowers the authority (the slave follows the master, as in
//!   teleoperation) and flags the tick `OPERATOR_INTERVENED`. Without a fresh command the pull
//!   stops at once (flag `POLICY_STALE`) and the arms are in plain teleoperation;
//! - safe hold: both arms hold the pose they had when it began.
//!
//! In autonomous modes the master follows the slave (position control only), so it shows what
//! the robot does and teleoperation can resume without a jump. An autonomous mode whose policy
//! command is missing, expired, of the wrong kind or not finite holds the slave for that tick
//! (flag `POLICY_STALE`). A non-finite measurement resets the observers, outputs zero torque and
//! latches safe hold until a mode is requested again. Every motor torque leaving `step` is
//! finite and within the configured limits. Whenever the mode in effect changes, the torque
//! references blend from the old mode's to the new one's over `mode_blend_s` (bumpless
//! transfer), and so they do when another model's commands take over in the same mode (a
//! model swap); only a non-finite measurement cuts to zero at once.
//!
//! The safety envelope (`control.envelope`) bounds autonomous modes and assist whatever the
//! policy outputs:
//! when the slave's pencil tip leaves the configured box or a slave joint moves faster than its
//! bound, the controller latches safe hold at the pose of that tick (blended like any change of
//! mode), flags every tick of that hold `ENVELOPE_STOP` and counts the stop
//! ([`Controller::safety_stops`]); requesting a mode again ends the latch.

use crate::arm_observer::{ArmEstimate, ArmObserver};
use crate::assist::{self, Authority, InterventionDetector};
use crate::bilateral_law::{self, ArmCommand, Gains};
use crate::nominal_model::NominalModel;
use shared::config::{ArmRole, AssistConfig, ControlConfig, EnvelopeConfig};
use shared::frames::{
    control_flags, model_kind, ArmState, ControlMode, ControlState, DeviceSample, FrameHeader,
    PolicyCommand, TorqueCommand,
};
use shared::units::all_finite;
use shared::{Joint3, SCHEMA_VERSION};

/// What one tick produces: the state to publish and the torques to send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// The controller's full state after the tick.
    pub state: ControlState,
    /// Motor torques for the device.
    pub command: TorqueCommand,
}

/// Both arms' observers and the law, in one of four modes.
#[derive(Debug, Clone)]
pub struct Controller {
    gains: Gains,
    slave_gains: Gains,
    torque_limit: Joint3,
    use_disturbance_observer: bool,
    master: ArmObserver,
    slave: ArmObserver,
    requested: ControlMode,
    hold: Option<(Joint3, Joint3)>,
    seq: u64,
    master_blend: Bumpless,
    slave_blend: Bumpless,
    envelope: EnvelopeConfig,
    envelope_stopped: bool,
    safety_stops: u64,
    assist: AssistState,
}

/// Assist's own state: the pull's settings, the intervention detector, the policy's authority
/// and the model whose commands pull (a swap restarts the authority from 0).
#[derive(Debug, Clone)]
struct AssistState {
    config: AssistConfig,
    links: [f64; 2],
    detector: InterventionDetector,
    authority: Authority,
    model: Option<u64>,
}

/// Bumpless transfer of one arm's torque reference: when the mode in effect (any `u64` key:
/// the controller's holds the mode and the policy model's identity) changes, the reference moves linearly from the last one given out to the new mode's over a
/// fixed number of ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bumpless {
    ticks: u32,
    mode: Option<u64>,
    last: Joint3,
    blend: Option<(Joint3, u32)>,
}

impl Bumpless {
    /// A blend over `seconds` at `period` (s); 0 switches at once.
    pub(crate) fn new(seconds: f64, period: f64) -> Self {
        Self {
            ticks: (seconds / period).round() as u32,
            mode: None,
            last: [0.0; 3],
            blend: None,
        }
    }

    /// Forgets the blend and the last reference: the next tick in `mode` starts from zero.
    pub(crate) fn cut_to_zero(&mut self, mode: u64) {
        self.mode = Some(mode);
        self.last = [0.0; 3];
        self.blend = None;
    }

    /// The reference to give out this tick in `mode`, whose own reference is `target`.
    pub(crate) fn apply(&mut self, mode: u64, target: Joint3) -> Joint3 {
        if self.mode.is_some_and(|m| m != mode) && self.ticks > 0 {
            self.blend = Some((self.last, 0));
        }
        self.mode = Some(mode);
        let out = match &mut self.blend {
            Some((from, done)) => {
                *done += 1;
                let a = f64::from(*done) / f64::from(self.ticks);
                let out: Joint3 = std::array::from_fn(|i| from[i] + (target[i] - from[i]) * a);
                if *done >= self.ticks {
                    self.blend = None;
                }
                out
            }
            None => target,
        };
        self.last = out;
        out
    }
}

/// What keeps an arm nominal: the disturbance estimate, or without the disturbance observer
/// the modelled gravity and friction (N·m).
pub(crate) fn compensation(
    model: &NominalModel,
    use_disturbance_observer: bool,
    est: &ArmEstimate,
) -> Joint3 {
    std::array::from_fn(|i| {
        if use_disturbance_observer {
            est.disturbance[i]
        } else {
            model.gravity_torque(&est.angle, i) + model.friction_torque(est.velocity[i], i)
        }
    })
}

/// `raw` saturated at `limit`; a non-finite joint gives 0. `true` if a joint was clipped or not
/// finite.
pub(crate) fn saturate(raw: Joint3, limit: &Joint3) -> (Joint3, bool) {
    let mut out = [0.0; 3];
    let mut clipped = false;
    for i in 0..3 {
        out[i] = if raw[i].is_finite() {
            raw[i].clamp(-limit[i], limit[i])
        } else {
            0.0
        };
        clipped |= out[i] != raw[i];
    }
    (out, clipped)
}

/// An arm's motor torque: the reference plus [`compensation`], [`saturate`]d.
pub(crate) fn motor_torque(
    model: &NominalModel,
    use_disturbance_observer: bool,
    limit: &Joint3,
    est: &ArmEstimate,
    reference: Joint3,
) -> (Joint3, bool) {
    let c = compensation(model, use_disturbance_observer, est);
    saturate(std::array::from_fn(|i| reference[i] + c[i]), limit)
}

impl Controller {
    /// A controller in safe hold; request a mode with [`Controller::set_mode`].
    /// Each arm's observers and position control use that arm's own nominal model
    /// ([`NominalModel::for_arm`]); `gains` carries the master's inertia, `slave_gains` the
    /// slave's.
    pub fn new(config: &ControlConfig) -> Self {
        let master_model = NominalModel::for_arm(config, ArmRole::Master);
        let slave_model = NominalModel::for_arm(config, ArmRole::Slave);
        Self {
            gains: Gains::for_arm(config, ArmRole::Master),
            slave_gains: Gains::for_arm(config, ArmRole::Slave),
            torque_limit: config.torque_limit_nm,
            use_disturbance_observer: config.disturbance_observer,
            master: ArmObserver::new(master_model, config.cutoff_rad_s, config.period_s),
            slave: ArmObserver::new(slave_model, config.cutoff_rad_s, config.period_s),
            requested: ControlMode::SafeHold,
            hold: None,
            seq: 0,
            master_blend: Bumpless::new(config.mode_blend_s, config.period_s),
            slave_blend: Bumpless::new(config.mode_blend_s, config.period_s),
            envelope: config.envelope.clone(),
            envelope_stopped: false,
            safety_stops: 0,
            assist: AssistState {
                config: config.assist.clone(),
                links: config.envelope.link_lengths_m,
                detector: InterventionDetector::new(&config.assist, config.period_s),
                authority: Authority::new(&config.assist, config.period_s),
                model: None,
            },
        }
    }

    /// Requests a mode; it takes effect at the next step (and ends a safety stop).
    pub fn set_mode(&mut self, mode: ControlMode) {
        if mode == ControlMode::Assist && self.requested != ControlMode::Assist {
            self.assist.detector.reset();
            self.assist.model = None;
        }
        self.requested = mode;
        self.envelope_stopped = false;
    }

    /// Interventions of the operator detected in assist since this controller was made.
    pub fn interventions(&self) -> u64 {
        self.assist.detector.interventions()
    }

    /// The policy's authority over the pull in assist now (0..=1).
    pub fn assist_authority(&self) -> f64 {
        self.assist.authority.value()
    }

    /// Times the safety envelope stopped an autonomous mode since this controller was made.
    pub fn safety_stops(&self) -> u64 {
        self.safety_stops
    }

    /// Whether a safety stop holds the arms now (until a mode is requested again).
    pub fn safety_stopped(&self) -> bool {
        self.envelope_stopped
    }

    /// The number of the next tick (its control state's `header.seq`): ticks run so far.
    pub fn ticks(&self) -> u64 {
        self.seq
    }

    /// The requested mode (the mode of a step may be safe hold instead, see the module doc).
    pub fn requested_mode(&self) -> ControlMode {
        self.requested
    }

    /// Runs one tick on a device sample. `policy` is the newest policy command, if any;
    /// `now_ns` is the time of the tick, against which the command's expiry is checked.
    pub fn step(
        &mut self,
        sample: &DeviceSample,
        policy: Option<&PolicyCommand>,
        now_ns: u64,
    ) -> Output {
        let seq = self.seq;
        self.seq += 1;
        let mut state = ControlState {
            header: FrameHeader::new(seq, sample.header.stamp_ns),
            sample_seq: sample.header.seq,
            policy_seq: u64::MAX,
            ..ControlState::default()
        };

        if !(all_finite(&sample.master_angle) && all_finite(&sample.slave_angle)) {
            self.master.reset();
            self.slave.reset();
            self.requested = ControlMode::SafeHold;
            self.hold = None;
            self.master_blend
                .cut_to_zero(blend_key(ControlMode::SafeHold, None));
            self.slave_blend
                .cut_to_zero(blend_key(ControlMode::SafeHold, None));
            state.mode = ControlMode::SafeHold as u32;
            state.flags = control_flags::NON_FINITE_INPUT;
            return Output {
                state,
                command: self.command(seq, sample, [0.0; 3], [0.0; 3]),
            };
        }

        let m = self.master.step(&sample.master_angle);
        let s = self.slave.step(&sample.slave_angle);

        let autonomous = matches!(
            self.requested,
            ControlMode::AutonomousModel1 | ControlMode::AutonomousModel2 | ControlMode::Assist
        );
        if autonomous && self.envelope.enabled && !inside(&self.envelope, &s) {
            self.requested = ControlMode::SafeHold;
            self.envelope_stopped = true;
            self.safety_stops += 1;
            // Hold where the arms are now, not at an older hold pose.
            self.hold = None;
        }
        if self.envelope_stopped {
            state.flags |= control_flags::ENVELOPE_STOP;
        }

        let usable = match self.requested {
            ControlMode::AutonomousModel1 => fresh(policy, model_kind::TORQUE_REFERENCE, now_ns),
            ControlMode::AutonomousModel2 | ControlMode::Assist => {
                fresh(policy, model_kind::MASTER_COMMAND, now_ns)
            }
            _ => None,
        };
        if self.requested == ControlMode::Assist && usable.is_none() {
            state.flags |= control_flags::POLICY_STALE;
        }
        let mode = match self.requested {
            ControlMode::AutonomousModel1 | ControlMode::AutonomousModel2 if usable.is_none() => {
                state.flags |= control_flags::POLICY_STALE;
                ControlMode::SafeHold
            }
            requested => requested,
        };
        if let Some(p) = usable {
            state.policy_seq = p.header.seq;
        }

        let (g, gs) = (&self.gains, &self.slave_gains);
        let (master_ref, slave_ref) = match (mode, usable) {
            (ControlMode::Teleoperation, _) => {
                self.hold = None;
                bilateral_law::four_channel(g, gs, &m, &s)
            }
            (ControlMode::Assist, _) => {
                self.hold = None;
                let a = &mut self.assist;
                // The hand's own force, from the master's measured reaction.
                let intervening = a.detector.step(assist::hand_force_n(a.links, &m));
                if intervening {
                    state.flags |= control_flags::OPERATOR_INTERVENED;
                }
                let measured = ArmCommand::from(&m);
                let mut master_ref = bilateral_law::master_reference(g, &ArmCommand::from(&s), &m);
                let slave_cmd = match usable {
                    Some(p) => {
                        if a.model != Some(p.model_hash) {
                            // A new model (or the first command): its authority rises from 0.
                            a.model = Some(p.model_hash);
                            a.authority.cut();
                        }
                        let authority = a.authority.step(intervening);
                        let cmd = master_command(p);
                        let pull = assist::pull(&a.config, &cmd, &m, authority);
                        for i in 0..3 {
                            master_ref[i] += pull[i];
                        }
                        let share = assist::slave_share(authority, a.config.authority_floor);
                        assist::slave_command(&measured, &cmd, share)
                    }
                    None => {
                        // No fresh command: the pull stops at once and the slave follows the
                        // master (teleoperation); the authority rises again from 0.
                        a.authority.cut();
                        a.model = None;
                        measured
                    }
                };
                (
                    master_ref,
                    bilateral_law::slave_reference(gs, &slave_cmd, &s),
                )
            }
            (ControlMode::AutonomousModel1, Some(p)) => {
                self.hold = None;
                let v = &p.values;
                (follow(g, &s, &m), [v[0], v[1], v[2]])
            }
            (ControlMode::AutonomousModel2, Some(p)) => {
                self.hold = None;
                (
                    follow(g, &s, &m),
                    bilateral_law::slave_reference(gs, &master_command(p), &s),
                )
            }
            _ => {
                let (hm, hs) = *self.hold.get_or_insert((m.angle, s.angle));
                (hold(g, hm, &m), hold(gs, hs, &s))
            }
        };

        // A new mode, or a new model in the same mode (a swap, model 2 to model 3 and back),
        // blends like a mode switch. In assist the authority ramps the pull instead, and a
        // stale command stops it at once.
        let key = if mode == ControlMode::Assist {
            blend_key(mode, None)
        } else {
            blend_key(mode, usable)
        };
        let master_ref = self.master_blend.apply(key, master_ref);
        let slave_ref = self.slave_blend.apply(key, slave_ref);
        let (master_motor, master_clipped) = self.motor(&self.master, &m, master_ref);
        let (slave_motor, slave_clipped) = self.motor(&self.slave, &s, slave_ref);
        if master_clipped || slave_clipped {
            state.flags |= control_flags::SATURATED;
        }
        self.master.set_motor_torque(master_motor);
        self.slave.set_motor_torque(slave_motor);

        state.mode = mode as u32;
        state.master = arm_state(&m, master_ref, master_motor);
        state.slave = arm_state(&s, slave_ref, slave_motor);
        Output {
            state,
            command: self.command(seq, sample, master_motor, slave_motor),
        }
    }

    /// Reference plus compensation, saturated; `true` if a joint was clipped or not finite.
    fn motor(
        &self,
        observer: &ArmObserver,
        est: &ArmEstimate,
        reference: Joint3,
    ) -> (Joint3, bool) {
        motor_torque(
            observer.model(),
            self.use_disturbance_observer,
            &self.torque_limit,
            est,
            reference,
        )
    }

    fn command(
        &self,
        seq: u64,
        sample: &DeviceSample,
        master: Joint3,
        slave: Joint3,
    ) -> TorqueCommand {
        TorqueCommand {
            header: FrameHeader::new(seq, sample.header.stamp_ns),
            sample_seq: sample.header.seq,
            master_torque: master,
            slave_torque: slave,
        }
    }
}

/// What the torque blend follows: the mode in effect and the identity of the model whose
/// command the tick uses (none outside autonomous modes).
fn blend_key(mode: ControlMode, policy: Option<&PolicyCommand>) -> u64 {
    (policy.map_or(0, |p| p.model_hash) << 8) | u64::from(mode as u32)
}

/// Model 2's (and model 3's) command: the master's angle, velocity and reaction torque.
fn master_command(p: &PolicyCommand) -> ArmCommand {
    let v = &p.values;
    ArmCommand {
        angle: [v[0], v[1], v[2]],
        velocity: [v[3], v[4], v[5]],
        reaction: [v[6], v[7], v[8]],
    }
}

/// The policy command if it can be used now: right kind and schema, not expired, finite.
fn fresh(policy: Option<&PolicyCommand>, kind: u32, now_ns: u64) -> Option<&PolicyCommand> {
    policy.filter(|p| {
        p.model_kind == kind
            && p.header.schema_version == SCHEMA_VERSION
            && now_ns < p.expiry_ns
            && all_finite(&p.values)
    })
}

/// Whether the slave's tip is inside the envelope's box and every joint within its speed.
fn inside(e: &EnvelopeConfig, slave: &ArmEstimate) -> bool {
    let tip = shared::kinematics::tip(e.link_lengths_m, &slave.angle);
    (0..3).all(|i| {
        tip[i] >= e.tip_min_m[i]
            && tip[i] <= e.tip_max_m[i]
            && slave.velocity[i].abs() <= e.joint_velocity_max_rad_s[i]
    })
}

/// The master's half of the law without the force channel: it follows the slave.
fn follow(g: &Gains, slave: &ArmEstimate, master: &ArmEstimate) -> Joint3 {
    let r = bilateral_law::position_control(g, &ArmCommand::from(slave), master);
    [0.5 * r[0], 0.5 * r[1], 0.5 * r[2]]
}

/// Position hold at `pose` with the full inertia: `J (Kp (pose - θ) - Kv ω)`.
fn hold(g: &Gains, pose: Joint3, arm: &ArmEstimate) -> Joint3 {
    let cmd = ArmCommand {
        angle: pose,
        velocity: [0.0; 3],
        reaction: [0.0; 3],
    };
    bilateral_law::position_control(g, &cmd, arm)
}

fn arm_state(e: &ArmEstimate, reference: Joint3, motor: Joint3) -> ArmState {
    ArmState {
        angle: e.angle,
        velocity: e.velocity,
        reaction_torque: e.reaction,
        torque_reference: reference,
        motor_torque: motor,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u64, master: Joint3, slave: Joint3) -> DeviceSample {
        DeviceSample {
            header: FrameHeader::new(seq, seq * 1_000_000),
            master_angle: master,
            slave_angle: slave,
            ..DeviceSample::default()
        }
    }

    #[test]
    fn nan_input_gives_zero_torque_and_latches_safe_hold() {
        let mut c = Controller::new(&ControlConfig::default());
        c.set_mode(ControlMode::Teleoperation);
        c.step(&sample(0, [0.0, 0.3, 0.3], [0.0, 0.3, 0.3]), None, 0);
        let out = c.step(&sample(1, [f64::NAN, 0.3, 0.3], [0.0, 0.3, 0.3]), None, 1);
        assert_eq!(out.command.master_torque, [0.0; 3]);
        assert_eq!(out.command.slave_torque, [0.0; 3]);
        assert_ne!(out.state.flags & control_flags::NON_FINITE_INPUT, 0);
        let out = c.step(&sample(2, [0.0, 0.3, 0.3], [0.0, 0.3, 0.3]), None, 2);
        assert_eq!(out.state.mode, ControlMode::SafeHold as u32);
        assert!(all_finite(&out.command.slave_torque));
    }

    #[test]
    fn torques_are_saturated() {
        let mut c = Controller::new(&ControlConfig::default());
        c.set_mode(ControlMode::Teleoperation);
        // A huge position error asks for far more than the motors give.
        let out = c.step(&sample(0, [0.9, 1.5, 1.5], [-0.9, 0.0, 0.0]), None, 0);
        let lim = ControlConfig::default().torque_limit_nm;
        for i in 0..3 {
            assert!(out.command.slave_torque[i].abs() <= lim[i]);
            assert!(out.command.master_torque[i].abs() <= lim[i]);
        }
        assert_ne!(out.state.flags & control_flags::SATURATED, 0);
    }

    /// Largest change of any motor torque from one tick to the next around the switch to safe
    /// hold at `switch_at` (from 10 ticks before it to the end of `samples`).
    fn largest_torque_step(c: &mut Controller, samples: &[DeviceSample], switch_at: usize) -> f64 {
        let mut last: Option<TorqueCommand> = None;
        let mut largest = 0.0f64;
        for (k, s) in samples.iter().enumerate() {
            if k == switch_at {
                c.set_mode(ControlMode::SafeHold);
            }
            let out = c.step(s, None, k as u64);
            if let Some(l) = last.filter(|_| k + 10 >= switch_at) {
                for i in 0..3 {
                    largest = largest
                        .max((out.command.master_torque[i] - l.master_torque[i]).abs())
                        .max((out.command.slave_torque[i] - l.slave_torque[i]).abs());
                }
            }
            last = Some(out.command);
        }
        largest
    }

    #[test]
    fn mode_changes_blend_the_torques() {
        // Teleoperation with master and slave 50 mrad apart pushes both arms; the switch to
        // safe hold then asks for no push at all.
        let samples: Vec<_> = (0..400)
            .map(|k| sample(k, [0.05, 0.3, 0.3], [0.0, 0.3, 0.3]))
            .collect();
        let mut blended = Controller::new(&ControlConfig::default());
        blended.set_mode(ControlMode::Teleoperation);
        let abrupt_config = ControlConfig {
            mode_blend_s: 0.0,
            ..ControlConfig::default()
        };
        let mut abrupt = Controller::new(&abrupt_config);
        abrupt.set_mode(ControlMode::Teleoperation);
        // Let the observers settle before the switch (the first ticks carry their start-up).
        let smooth = largest_torque_step(&mut blended, &samples, 300);
        let jump = largest_torque_step(&mut abrupt, &samples, 300);
        assert!(jump > 5e-3, "the switch should ask for a step: {jump}");
        assert!(smooth < jump / 20.0, "blended {smooth} vs abrupt {jump}");
    }

    /// A swap in model 2's mode (model 2 to model 3, or any other network): the commands'
    /// identity changes, the mode does not. The slave's torque reference blends to the new
    /// model's as at a mode switch, and steps at once without the blend.
    #[test]
    fn another_models_commands_in_the_same_mode_blend_like_a_mode_switch() {
        let q = INSIDE;
        let run = |blend_s: f64| {
            let mut c = Controller::new(&ControlConfig {
                mode_blend_s: blend_s,
                ..ControlConfig::default()
            });
            c.set_mode(ControlMode::AutonomousModel2);
            let mut largest = 0.0f64;
            let mut last: Option<Joint3> = None;
            for k in 0..400u64 {
                // The old model asks for the pose, the new one for 50 mrad beside it.
                let mut p = model2_command(k, q);
                if k >= 300 {
                    p.model_hash = 0xbeef;
                    p.values[0] = q[0] + 0.05;
                }
                let out = c.step(&sample(k, q, q), Some(&p), 0);
                assert_eq!(out.state.mode, ControlMode::AutonomousModel2 as u32);
                let r = out.state.slave.torque_reference;
                if let Some(l) = last.filter(|_| k >= 290) {
                    largest = largest.max((r[0] - l[0]).abs());
                }
                last = Some(r);
            }
            largest
        };
        let (smooth, jump) = (run(0.1), run(0.0));
        assert!(jump > 5e-3, "the swap should ask for a step: {jump}");
        assert!(smooth < jump / 20.0, "blended {smooth} vs abrupt {jump}");
    }

    #[test]
    fn autonomous_mode_uses_only_fresh_commands_of_its_kind() {
        let mut c = Controller::new(&ControlConfig {
            mode_blend_s: 0.0,
            ..ControlConfig::default()
        });
        c.set_mode(ControlMode::AutonomousModel1);
        let q = [0.0, 0.3, 0.3];
        let mut p = PolicyCommand {
            header: FrameHeader::new(5, 0),
            expiry_ns: 10,
            model_kind: model_kind::TORQUE_REFERENCE,
            values: [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..PolicyCommand::default()
        };
        let out = c.step(&sample(0, q, q), Some(&p), 5);
        assert_eq!(out.state.mode, ControlMode::AutonomousModel1 as u32);
        assert_eq!(out.state.policy_seq, 5);
        assert_eq!(out.state.slave.torque_reference[0], 0.01);
        // Expired.
        let out = c.step(&sample(1, q, q), Some(&p), 10);
        assert_eq!(out.state.mode, ControlMode::SafeHold as u32);
        assert_ne!(out.state.flags & control_flags::POLICY_STALE, 0);
        // Wrong kind.
        p.model_kind = model_kind::MASTER_COMMAND;
        let out = c.step(&sample(2, q, q), Some(&p), 5);
        assert_eq!(out.state.mode, ControlMode::SafeHold as u32);
        // NaN from the net.
        p.model_kind = model_kind::TORQUE_REFERENCE;
        p.values[1] = f64::NAN;
        let out = c.step(&sample(3, q, q), Some(&p), 5);
        assert_eq!(out.state.mode, ControlMode::SafeHold as u32);
        assert!(all_finite(&out.command.slave_torque));
        // None at all.
        let out = c.step(&sample(4, q, q), None, 5);
        assert_eq!(out.state.mode, ControlMode::SafeHold as u32);
    }

    /// Assist: the master's reference is its half of the 4-channel law plus the pull towards the
    /// command, rising from 0 with the authority; the slave follows the command as model 2's
    /// autonomous mode does once the authority is full; an expired command stops the pull at
    /// once, flagged, and leaves the arms in teleoperation. (Without the disturbance observer,
    /// so that arms held still do not wind it up.)
    #[test]
    fn assist_pulls_the_master_towards_the_policy_and_stops_at_once_without_it() {
        let config = ControlConfig {
            disturbance_observer: false,
            ..ControlConfig::default()
        };
        let (g, gs) = (
            Gains::for_arm(&config, ArmRole::Master),
            Gains::for_arm(&config, ArmRole::Slave),
        );
        let estimate = |a: &ArmState| ArmEstimate {
            angle: a.angle,
            velocity: a.velocity,
            reaction: a.reaction_torque,
            disturbance: [0.0; 3],
        };
        // The pull of a tick: the master's reference less its half of the law.
        let pull_of = |out: &Output| {
            let (m, s) = (estimate(&out.state.master), estimate(&out.state.slave));
            let (mr, _) = bilateral_law::four_channel(&g, &gs, &m, &s);
            out.state.master.torque_reference[0] - mr[0]
        };
        let mut c = Controller::new(&config);
        c.set_mode(ControlMode::Assist);
        let q = INSIDE;
        let mut p = model2_command(1, [q[0] + 0.02, q[1], q[2]]);
        p.expiry_ns = 1000;
        let mut pulls = Vec::new();
        let mut last = None;
        for k in 0..1000u64 {
            let out = c.step(&sample(k, q, q), Some(&p), k);
            assert_eq!(out.state.mode, ControlMode::Assist as u32);
            assert_eq!(out.state.flags & control_flags::POLICY_STALE, 0);
            assert_eq!(out.state.flags & control_flags::OPERATOR_INTERVENED, 0);
            assert_eq!(out.state.policy_seq, 1);
            pulls.push(pull_of(&out));
            last = Some(out);
        }
        // The authority rises from 0 by 0.75/500 a tick: 2 N·m/rad over 20 mrad, 40 mN·m at full.
        assert!(pulls[0] > 0.0 && pulls[0] < 1e-3, "{}", pulls[0]);
        assert!((pulls[332] - 0.02).abs() < 1e-3, "{}", pulls[332]);
        assert!((pulls[999] - 0.04).abs() < 1e-9, "{}", pulls[999]);
        assert!(
            pulls.windows(2).all(|w| (w[1] - w[0]).abs() < 1e-4),
            "no step"
        );
        assert_eq!(c.assist_authority(), 1.0);
        // At full authority the slave follows the command, as in autonomous model 2.
        let out = last.unwrap();
        let s = estimate(&out.state.slave);
        assert_eq!(
            out.state.slave.torque_reference,
            bilateral_law::slave_reference(&gs, &master_command(&p), &s)
        );
        // Expired: teleoperation, at once.
        for k in 1000..1010u64 {
            let out = c.step(&sample(k, q, q), Some(&p), k);
            assert_eq!(out.state.mode, ControlMode::Assist as u32);
            assert_ne!(out.state.flags & control_flags::POLICY_STALE, 0);
            assert!(pull_of(&out).abs() < 1e-15);
            let (m, s) = (estimate(&out.state.master), estimate(&out.state.slave));
            assert_eq!(
                out.state.slave.torque_reference,
                bilateral_law::four_channel(&g, &gs, &m, &s).1
            );
        }
        // A command again: the pull rises from 0.
        p.expiry_ns = u64::MAX;
        let pull = pull_of(&c.step(&sample(1010, q, q), Some(&p), 1010));
        assert!(pull > 0.0 && pull < 1e-3, "{pull}");
        assert_eq!(c.interventions(), 0);
    }

    /// The envelope bounds assist as it does an autonomous mode.
    #[test]
    fn the_envelope_stops_assist() {
        let mut c = Controller::new(&ControlConfig::default());
        c.set_mode(ControlMode::Assist);
        let p = model2_command(1, INSIDE);
        let high = [0.0, 0.9, 0.2];
        let out = c.step(&sample(0, high, high), Some(&p), 0);
        assert_eq!(out.state.mode, ControlMode::SafeHold as u32);
        assert_ne!(out.state.flags & control_flags::ENVELOPE_STOP, 0);
        assert_eq!(c.safety_stops(), 1);
    }

    fn model2_command(seq: u64, angle: Joint3) -> PolicyCommand {
        PolicyCommand {
            header: FrameHeader::new(seq, 0),
            expiry_ns: u64::MAX,
            model_kind: model_kind::MASTER_COMMAND,
            values: [angle[0], angle[1], angle[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..PolicyCommand::default()
        }
    }

    /// A pose whose tip is inside the default envelope (x 169 mm, z -94 mm).
    const INSIDE: Joint3 = [0.0, 0.25, 0.3];

    #[test]
    fn leaving_the_envelopes_box_latches_a_flagged_safe_hold() {
        let mut c = Controller::new(&ControlConfig::default());
        c.set_mode(ControlMode::AutonomousModel2);
        let p = model2_command(1, INSIDE);
        for k in 0..50 {
            let out = c.step(&sample(k, INSIDE, INSIDE), Some(&p), k);
            assert_eq!(out.state.mode, ControlMode::AutonomousModel2 as u32);
            assert_eq!(out.state.flags & control_flags::ENVELOPE_STOP, 0);
        }
        // The slave's tip is 19 mm above the box (z -26 mm), still at rest.
        let high = [0.0, 0.9, 0.2];
        let tip = shared::kinematics::tip(ControlConfig::default().envelope.link_lengths_m, &high);
        assert!(
            tip[2] > ControlConfig::default().envelope.tip_max_m[2],
            "{tip:?}"
        );
        let mut held = 0;
        for k in 50..300 {
            let out = c.step(&sample(k, high, high), Some(&p), k);
            assert_eq!(out.state.mode, ControlMode::SafeHold as u32, "tick {k}");
            assert_ne!(out.state.flags & control_flags::ENVELOPE_STOP, 0);
            assert!(all_finite(&out.command.slave_torque));
            held += 1;
        }
        assert_eq!((c.safety_stops(), held), (1, 250));
        assert!(c.safety_stopped());
        // Back inside (and at rest again), the latch holds until a mode is requested again.
        for k in 300..400 {
            let out = c.step(&sample(k, INSIDE, INSIDE), Some(&p), k);
            assert_eq!(out.state.mode, ControlMode::SafeHold as u32);
        }
        c.set_mode(ControlMode::AutonomousModel2);
        let out = c.step(&sample(400, INSIDE, INSIDE), Some(&p), 400);
        assert_eq!(out.state.mode, ControlMode::AutonomousModel2 as u32);
        assert_eq!(out.state.flags & control_flags::ENVELOPE_STOP, 0);
        assert_eq!(c.safety_stops(), 1);
    }

    #[test]
    fn a_joint_faster_than_its_bound_stops_an_autonomous_mode() {
        let mut c = Controller::new(&ControlConfig::default());
        c.set_mode(ControlMode::AutonomousModel1);
        let p = PolicyCommand {
            header: FrameHeader::new(1, 0),
            expiry_ns: u64::MAX,
            model_kind: model_kind::TORQUE_REFERENCE,
            ..PolicyCommand::default()
        };
        let mut stopped_at = None;
        for k in 0..100u64 {
            // Joint 1 turns at 2 rad/s within the box (0.2 rad of yaw keeps the tip inside).
            let q = [-0.1 + 0.002 * k as f64, 0.25, 0.3];
            let out = c.step(&sample(k, q, q), Some(&p), k);
            if out.state.flags & control_flags::ENVELOPE_STOP != 0 && stopped_at.is_none() {
                assert!(out.state.slave.velocity[0] > 1.0, "{:?}", out.state.slave);
                stopped_at = Some(k);
            }
        }
        let k = stopped_at.expect("the speed bound stopped the policy");
        assert!(k < 60, "stopped only at tick {k}");
        assert_eq!(c.safety_stops(), 1);
    }

    #[test]
    fn teleoperation_and_a_disabled_envelope_are_never_stopped() {
        let mut off = ControlConfig::default();
        off.envelope.enabled = false;
        let high = [0.0, 0.9, 0.2];
        for (config, mode) in [
            (ControlConfig::default(), ControlMode::Teleoperation),
            (off, ControlMode::AutonomousModel2),
        ] {
            let mut c = Controller::new(&config);
            c.set_mode(mode);
            let p = model2_command(1, high);
            for k in 0..100 {
                let out = c.step(&sample(k, high, high), Some(&p), k);
                assert_eq!(out.state.mode, mode as u32);
                assert_eq!(out.state.flags & control_flags::ENVELOPE_STOP, 0);
            }
            assert_eq!(c.safety_stops(), 0);
        }
    }

    #[test]
    fn the_safety_stop_blends_into_the_hold() {
        // Model 1 asks for 20 mN·m on every joint; the tip then steps 1 mm out of the box's top.
        let (inside, outside) = ([0.0, 0.69, 0.2], [0.0, 0.705, 0.2]);
        let links = ControlConfig::default().envelope.link_lengths_m;
        let top = ControlConfig::default().envelope.tip_max_m[2];
        assert!(shared::kinematics::tip(links, &inside)[2] < top);
        assert!(shared::kinematics::tip(links, &outside)[2] > top);
        let push = PolicyCommand {
            header: FrameHeader::new(1, 0),
            expiry_ns: u64::MAX,
            model_kind: model_kind::TORQUE_REFERENCE,
            values: [0.02, 0.02, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..PolicyCommand::default()
        };
        let largest_step = |config: ControlConfig| {
            let mut c = Controller::new(&config);
            c.set_mode(ControlMode::AutonomousModel1);
            let mut last: Option<Joint3> = None;
            let mut largest = 0.0f64;
            for k in 0..500u64 {
                let q = if k < 300 { inside } else { outside };
                let out = c.step(&sample(k, q, q), Some(&push), k);
                let r = out.state.slave.torque_reference;
                if let Some(l) = last.filter(|_| k >= 300) {
                    for i in 0..3 {
                        largest = largest.max((r[i] - l[i]).abs());
                    }
                }
                last = Some(r);
            }
            assert_eq!(c.safety_stops(), 1);
            largest
        };
        let blended = largest_step(ControlConfig::default());
        let abrupt = largest_step(ControlConfig {
            mode_blend_s: 0.0,
            ..ControlConfig::default()
        });
        assert!(abrupt > 0.015, "the stop should ask for a step: {abrupt}");
        assert!(
            blended < abrupt / 10.0,
            "blended {blended} vs abrupt {abrupt}"
        );
    }
}
