//! The 4-channel law split between two machines: a [`SideController`] runs beside one arm's
//! device (master or slave) at 1 kHz and computes that arm's half of the law (paper, eqs. 5, 6)
//! from its own arm's state and the other side's last received angle, velocity and reaction
//! torque (a [`RemoteArm`] frame). Nothing else crosses the link.
//!
//! Per tick: [`SideController::observe`] steps this arm's observers and gives the report to
//! send; [`SideController::receive`] takes what arrived from the other side (newest first, late
//! or repeated reports are ignored); [`SideController::command`] gives the motor torque. With
//! the reports exchanged between `observe` and `command` of the same tick (no delay), the two
//! sides reproduce [`crate::Controller`] in teleoperation exactly.
//!
//! Safety: until the first report, whenever the other side has been silent for longer than
//! `control.remote.link_timeout_ms`, and whenever the other side reports that it no longer hears
//! this one (each report says whether its sender hears the other: `HEARS_PEER`), the side is
//! *safe*, so a loss in either direction makes both sides safe: the slave holds the pose it had when
//! the link went, the master stops pushing the operator (no torque reference; only the modelled
//! gravity and friction are compensated, so the arm floats). Both are flagged `LINK_LOST`. The
//! change to safe and the return to the law are blended over `control.mode_blend_s`, as every
//! change of mode is. A non-finite angle of this arm gives zero torque at once and latches safe
//! until [`SideController::resume`]. Every torque leaving `command` is finite and within the
//! limits.
//!
//! Delay: with `control.remote.compensation = "cdob"` the master side corrects the slave's
//! received angle and velocity by a [`CommunicationDisturbanceObserver`] before they enter its
//! half of the law, so the operator feels the slave as if there were no delay. The slave follows the master's values as received:
//! they are the operator's intent, and a model of the master driven by the slave would bias them
//! towards the slave's own pose.

use crate::arm_observer::{ArmEstimate, ArmObserver};
use crate::bilateral_law::{self, ArmCommand, Gains};
use crate::communication_disturbance_observer::CommunicationDisturbanceObserver;
use crate::controller::{compensation, saturate, Bumpless};
use crate::nominal_model::NominalModel;
use shared::config::{ArmRole, ControlConfig, DelayCompensation};
use shared::frames::remote_flags::HEARS_PEER;
use shared::frames::{control_flags, remote_side, ArmState, FrameHeader, RemoteArm};
use shared::units::all_finite;
use shared::Joint3;

/// Which arm a side drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The operator's arm.
    Master,
    /// The robot's arm.
    Slave,
}

impl Side {
    /// The arm whose nominal model (`[control.master]`, `[control.slave]`) this side uses.
    pub fn role(self) -> ArmRole {
        match self {
            Side::Master => ArmRole::Master,
            Side::Slave => ArmRole::Slave,
        }
    }
}

/// A side whose peer has never reported hearing it goes safe this long after it began to hear
/// the peer (ms): a link that works in one direction only never couples the arms for long.
pub const FIRST_CONTACT_GRACE_MS: f64 = 1000.0;

/// The state of the link as a side sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// Nothing received yet.
    Waiting,
    /// Reports arrive within the timeout and the other side hears this one.
    Up,
    /// The other side has been silent for longer than the timeout, or no longer hears this one.
    Lost,
}

/// One tick of a side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideOutput {
    /// This arm's observers after the tick's sample.
    pub estimate: ArmEstimate,
    /// The torque reference of the tick, after blending (N·m).
    pub reference: Joint3,
    /// The motor torque for this arm (N·m).
    pub motor: Joint3,
    /// `control_flags` bits: `LINK_LOST`, `SATURATED`, `NON_FINITE_INPUT`.
    pub flags: u32,
    /// The link as seen this tick.
    pub link: LinkState,
    /// Ticks since the newest report arrived (0: this tick), `u64::MAX` before the first.
    pub report_age_ticks: u64,
    /// The other side's values the law used (after delay compensation).
    pub remote: ArmCommand,
}

impl SideOutput {
    /// This side's arm as the control state carries it.
    pub fn arm_state(&self) -> ArmState {
        ArmState {
            angle: self.estimate.angle,
            velocity: self.estimate.velocity,
            reaction_torque: self.estimate.reaction,
            torque_reference: self.reference,
            motor_torque: self.motor,
        }
    }

    /// The other side's arm as this side used it (its torques are not known here: 0).
    pub fn remote_arm_state(&self) -> ArmState {
        ArmState {
            angle: self.remote.angle,
            velocity: self.remote.velocity,
            reaction_torque: self.remote.reaction,
            ..ArmState::default()
        }
    }
}

/// Keys of the blended modes.
const SAFE: u64 = 0;
const LAW: u64 = 1;

/// One arm's half of the 4-channel law, beside its own device.
#[derive(Debug, Clone)]
pub struct SideController {
    side: Side,
    gains: Gains,
    remote_gains: Gains,
    model: NominalModel,
    use_disturbance_observer: bool,
    torque_limit: Joint3,
    observer: ArmObserver,
    blend: Bumpless,
    timeout_ticks: u64,
    seq: u64,
    estimate: Option<ArmEstimate>,
    remote: Option<RemoteArm>,
    age_ticks: u64,
    was_up: bool,
    hears: bool,
    peer_heard: bool,
    hearing_ticks: u64,
    grace_ticks: u64,
    hold: Option<Joint3>,
    latched: bool,
    cdob: Option<CommunicationDisturbanceObserver>,
}

impl SideController {
    /// The controller of `side` on `config`'s gains, this arm's own nominal model and
    /// `[control.remote]`; the other arm's inertia (its own table's) models it in the CDOB.
    pub fn new(side: Side, config: &ControlConfig) -> Self {
        let model = NominalModel::for_arm(config, side.role());
        let remote_gains = Gains::for_arm(config, side.role().other());
        let remote = &config.remote;
        let cdob = match remote.compensation {
            DelayCompensation::None => None,
            // The slave follows the master's values as they arrive (the operator's intent, as
            // late as the link makes it); the master sees the slave through the CDOB.
            DelayCompensation::Cdob if side == Side::Slave => None,
            DelayCompensation::Cdob => Some(CommunicationDisturbanceObserver::new(
                remote_gains.inertia,
                remote.cdob_cutoff_rad_s,
                remote.cdob_leak_rad_s,
                config.period_s,
            )),
        };
        Self {
            side,
            gains: Gains::for_arm(config, side.role()),
            remote_gains,
            model,
            use_disturbance_observer: config.disturbance_observer,
            torque_limit: config.torque_limit_nm,
            observer: ArmObserver::new(model, config.cutoff_rad_s, config.period_s),
            blend: Bumpless::new(config.mode_blend_s, config.period_s),
            timeout_ticks: (remote.link_timeout_ms * 1e-3 / config.period_s).round() as u64,
            seq: 0,
            estimate: None,
            remote: None,
            age_ticks: u64::MAX,
            was_up: false,
            hears: false,
            peer_heard: false,
            hearing_ticks: 0,
            grace_ticks: (FIRST_CONTACT_GRACE_MS * 1e-3 / config.period_s).round() as u64,
            hold: None,
            latched: false,
            cdob,
        }
    }

    /// The arm this side drives.
    pub fn side(&self) -> Side {
        self.side
    }

    /// Ticks observed so far: the number the next [`SideController::observe`] gives its tick
    /// (and its frame).
    pub fn ticks(&self) -> u64 {
        self.seq
    }

    /// Ticks of silence after which the link counts as lost.
    pub fn timeout_ticks(&self) -> u64 {
        self.timeout_ticks
    }

    /// Ends the latch of a non-finite angle: the law resumes (blended) when the link is up.
    pub fn resume(&mut self) {
        self.latched = false;
    }

    /// Steps this arm's observers on its measured angle (stamped `stamp_ns`) and gives the
    /// report to send, `None` when the angle is not finite (nothing is sent; the tick's
    /// [`SideController::command`] gives zero torque).
    pub fn observe(&mut self, angle: &Joint3, stamp_ns: u64) -> Option<RemoteArm> {
        let seq = self.seq;
        self.seq += 1;
        if !all_finite(angle) {
            self.observer.reset();
            self.estimate = None;
            self.latched = true;
            self.hold = None;
            self.blend.cut_to_zero(SAFE);
            return None;
        }
        let est = self.observer.step(angle);
        self.estimate = Some(est);
        Some(RemoteArm {
            header: FrameHeader::new(seq, stamp_ns),
            side: match self.side {
                Side::Master => remote_side::MASTER,
                Side::Slave => remote_side::SLAVE,
            },
            flags: if self.hears { HEARS_PEER } else { 0 },
            angle: est.angle,
            velocity: est.velocity,
            reaction: est.reaction,
        })
    }

    /// Takes a report from the other side; one not newer than the last taken (unless that one
    /// is older than the timeout: the sender restarted), of the wrong side, or not finite, is
    /// ignored. Returns whether it was taken.
    pub fn receive(&mut self, report: &RemoteArm) -> bool {
        let newer = self.remote.is_none_or(|r| {
            report.header.seq > r.header.seq || self.age_ticks > self.timeout_ticks
        });
        let other = match self.side {
            Side::Master => remote_side::SLAVE,
            Side::Slave => remote_side::MASTER,
        };
        let newer = newer && report.side == other;
        let finite = all_finite(&report.angle)
            && all_finite(&report.velocity)
            && all_finite(&report.reaction);
        if newer && finite {
            self.remote = Some(*report);
            self.age_ticks = 0;
            self.peer_heard |= report.flags & HEARS_PEER != 0;
        }
        newer && finite
    }

    /// The tick's motor torque, from this tick's [`SideController::observe`] and the newest
    /// report received.
    pub fn command(&mut self) -> SideOutput {
        let age = self.age_ticks;
        self.age_ticks = self.age_ticks.saturating_add(1);
        self.hears = self.remote.is_some() && age <= self.timeout_ticks;
        self.hearing_ticks = if self.hears {
            self.hearing_ticks.saturating_add(1)
        } else {
            0
        };
        let peer_hears = match self.remote {
            Some(r) if self.peer_heard => r.flags & HEARS_PEER != 0,
            // Not yet heard by the peer: allowed for a while after first contact.
            _ => self.hearing_ticks <= self.grace_ticks,
        };
        let link = match self.remote {
            None => LinkState::Waiting,
            Some(_) if !(self.hears && peer_hears) => LinkState::Lost,
            Some(_) => LinkState::Up,
        };
        let Some(est) = self.estimate.take() else {
            return SideOutput {
                estimate: ArmEstimate::default(),
                reference: [0.0; 3],
                motor: [0.0; 3],
                flags: control_flags::NON_FINITE_INPUT,
                link,
                report_age_ticks: age,
                remote: ArmCommand::default(),
            };
        };
        let mut flags = 0;
        let up = link == LinkState::Up && !self.latched;
        if up && !self.was_up {
            // A new stretch of reports: the delay compensation starts afresh.
            if let Some(c) = self.cdob.as_mut() {
                c.reset();
            }
        }
        self.was_up = up;

        let (key, reference, c, remote) = match (up, self.remote) {
            (true, Some(r)) => {
                self.hold = None;
                let remote = self.compensated(&r);
                let reference = match self.side {
                    Side::Master => bilateral_law::master_reference(&self.gains, &remote, &est),
                    Side::Slave => bilateral_law::slave_reference(&self.gains, &remote, &est),
                };
                self.update_compensation(&est, &remote, &r);
                let c = compensation(&self.model, self.use_disturbance_observer, &est);
                (LAW, reference, c, remote)
            }
            _ => {
                flags |= control_flags::LINK_LOST;
                let remote = self.remote.map(|r| command_of(&r)).unwrap_or_default();
                match self.side {
                    Side::Slave => {
                        let pose = *self.hold.get_or_insert(est.angle);
                        let cmd = ArmCommand {
                            angle: pose,
                            ..ArmCommand::default()
                        };
                        let reference = bilateral_law::position_control(&self.gains, &cmd, &est);
                        let c = compensation(&self.model, self.use_disturbance_observer, &est);
                        (SAFE, reference, c, remote)
                    }
                    // Floating: the modelled gravity and friction only, so the disturbance
                    // observer does not resist (push back on) the operator.
                    Side::Master => (
                        SAFE,
                        [0.0; 3],
                        compensation(&self.model, false, &est),
                        remote,
                    ),
                }
            }
        };
        // The whole torque is blended (the compensation changes too between law and safe).
        let raw = self
            .blend
            .apply(key, std::array::from_fn(|i| reference[i] + c[i]));
        let (motor, clipped) = saturate(raw, &self.torque_limit);
        if clipped {
            flags |= control_flags::SATURATED;
        }
        self.observer.set_motor_torque(motor);
        SideOutput {
            estimate: est,
            reference,
            motor,
            flags,
            link,
            report_age_ticks: age,
            remote,
        }
    }

    /// The other side's values as the law uses them: received, plus the CDOB's correction.
    fn compensated(&self, r: &RemoteArm) -> ArmCommand {
        let mut cmd = command_of(r);
        if let Some(c) = &self.cdob {
            let (dq, dw) = c.correction();
            for i in 0..3 {
                cmd.angle[i] += dq[i];
                cmd.velocity[i] += dw[i];
            }
        }
        cmd
    }

    /// Feeds the CDOB the other arm's reference as this side evaluates it now.
    fn update_compensation(&mut self, est: &ArmEstimate, remote: &ArmCommand, r: &RemoteArm) {
        let Some(cdob) = self.cdob.as_mut() else {
            return;
        };
        let other = ArmEstimate {
            angle: remote.angle,
            velocity: remote.velocity,
            reaction: remote.reaction,
            disturbance: [0.0; 3],
        };
        let own = ArmCommand::from(est);
        let model_input = match self.side {
            Side::Master => bilateral_law::slave_reference(&self.remote_gains, &own, &other),
            Side::Slave => bilateral_law::master_reference(&self.remote_gains, &own, &other),
        };
        cdob.update(&model_input, &r.velocity);
    }
}

fn command_of(r: &RemoteArm) -> ArmCommand {
    ArmCommand {
        angle: r.angle,
        velocity: r.velocity,
        reaction: r.reaction,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(seq: u64, angle: Joint3) -> RemoteArm {
        RemoteArm {
            header: FrameHeader::new(seq, seq * 1_000_000),
            side: remote_side::MASTER,
            flags: HEARS_PEER,
            angle,
            ..RemoteArm::default()
        }
    }

    fn slave() -> SideController {
        SideController::new(Side::Slave, &ControlConfig::default())
    }

    #[test]
    fn older_repeated_and_non_finite_reports_are_ignored() {
        let mut s = slave();
        assert!(s.receive(&report(5, [0.1, 0.2, 0.3])));
        assert!(!s.receive(&report(5, [0.9, 0.9, 0.9])), "a repeat");
        assert!(!s.receive(&report(4, [0.9, 0.9, 0.9])), "an older one");
        assert!(!s.receive(&report(6, [f64::NAN, 0.2, 0.3])), "not finite");
        let slave_report = RemoteArm {
            side: remote_side::SLAVE,
            ..report(7, [0.9, 0.9, 0.9])
        };
        assert!(!s.receive(&slave_report), "from the wrong side");
        s.observe(&[0.1, 0.2, 0.3], 0);
        let out = s.command();
        assert_eq!(out.remote.angle, [0.1, 0.2, 0.3]);
        assert_eq!(out.link, LinkState::Up);
    }

    #[test]
    fn a_non_finite_angle_gives_zero_torque_and_latches_safe_until_resumed() {
        let mut s = slave();
        for k in 0..50 {
            s.receive(&report(k, [0.05, 0.3, 0.3]));
            assert!(s.observe(&[0.0, 0.3, 0.3], k).is_some());
            s.command();
        }
        s.receive(&report(50, [0.05, 0.3, 0.3]));
        assert!(
            s.observe(&[0.0, f64::NAN, 0.3], 50).is_none(),
            "nothing is sent"
        );
        let out = s.command();
        assert_eq!(out.motor, [0.0; 3]);
        assert_ne!(out.flags & control_flags::NON_FINITE_INPUT, 0);
        for k in 51..60 {
            s.receive(&report(k, [0.05, 0.3, 0.3]));
            s.observe(&[0.0, 0.3, 0.3], k);
            let out = s.command();
            assert_ne!(
                out.flags & control_flags::LINK_LOST,
                0,
                "latched at tick {k}"
            );
            assert!(out.motor.iter().all(|t| t.is_finite()));
        }
        s.resume();
        s.receive(&report(60, [0.05, 0.3, 0.3]));
        s.observe(&[0.0, 0.3, 0.3], 60);
        assert_eq!(s.command().flags & control_flags::LINK_LOST, 0);
    }

    #[test]
    fn torques_stay_within_the_limits_whatever_the_other_side_reports() {
        let config = ControlConfig::default();
        let mut s = slave();
        for k in 0..200 {
            // A master far away and pushing hard.
            let mut r = report(k, [0.9, 1.5, -1.5]);
            r.reaction = [5.0, -5.0, 5.0];
            s.receive(&r);
            s.observe(&[-0.9, 0.0, 0.0], k);
            let out = s.command();
            for i in 0..3 {
                assert!(out.motor[i].abs() <= config.torque_limit_nm[i]);
            }
            if k > 0 {
                assert_ne!(out.flags & control_flags::SATURATED, 0);
            }
        }
    }

    #[test]
    fn a_peer_that_never_hears_this_side_ends_the_coupling_after_the_grace() {
        let config = ControlConfig::default();
        let mut m = SideController::new(Side::Master, &config);
        let report = |seq, angle| RemoteArm {
            side: remote_side::SLAVE,
            ..report(seq, angle)
        };
        let grace = (FIRST_CONTACT_GRACE_MS * 1e-3 / config.period_s).round() as u64;
        let mut lost_at = None;
        for k in 0..grace + 10 {
            let mut r = report(k, [0.0, 0.3, 0.3]);
            r.flags = 0; // the slave never hears the master
            m.receive(&r);
            m.observe(&[0.0, 0.3, 0.3], k);
            if m.command().link == LinkState::Lost && lost_at.is_none() {
                lost_at = Some(k);
            }
        }
        assert_eq!(lost_at, Some(grace), "safe right after the grace");
    }
}
