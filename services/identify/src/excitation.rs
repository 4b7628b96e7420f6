//! The excitation as a step function, one call per device sample (no clock, no I/O, no
//! allocation): it tracks the [`Plan`]'s reference with each arm's observers and
//! `J (q̈_ref + Kp e + Kv ė) + d̂` (the current nominal model, `[identify]`'s gains), checks
//! the arms against the envelope, and gives the torques to send and the row to record.
//!
//! It stops on a measured angle outside the joint ranges or a tip outside the box (once the arm
//! has been inside), a tracking error or a speed beyond its bound, a joint asking for more
//! than its torque budget for `torque_over_ms`, a non-finite angle, a device error, or the
//! device not applying the commands. A stop holds the arms where they are for a moment and
//! then ramps the torque to zero over `release_s` (a device error or a non-finite angle ends
//! at once: the device has zeroed the torque already). A run that ends normally releases the
//! same way from the pose. Every torque given out is finite and within
//! `control.torque_limit_nm`.

use crate::plan::{arm_index, Envelope, Plan, Reference};
use control::arm_observer::{ArmEstimate, ArmObserver};
use control::nominal_model::NominalModel;
use shared::config::{ArmRole, Config};
use shared::frames::{device_status, DeviceSample};
use shared::units::{all_finite, saturate};
use shared::Joint3;

/// Why a run stopped before its end.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StopReason {
    /// A measured angle or tip left the envelope.
    #[error("the {arm} arm left the envelope at {time_s:.2} s: {what} (`{key}`)")]
    LeftEnvelope {
        /// master or slave.
        arm: &'static str,
        /// What was outside.
        what: String,
        /// The bound's key.
        key: String,
        /// Time into the run (s).
        time_s: f64,
    },
    /// An arm did not reach the envelope by the end of the first move.
    #[error("the {arm} arm did not reach the envelope by the end of its first move: {what} (`{key}`); move it nearer `identify.pose_rad` and start again")]
    NotReached {
        /// master or slave.
        arm: &'static str,
        /// What was outside.
        what: String,
        /// The bound's key.
        key: String,
    },
    /// An arm did not follow its reference.
    #[error("the {arm} arm's joint {joint} was {error_rad:.3} rad from its reference at {time_s:.2} s (more than `identify.max_tracking_error_rad`): blocked, held, or too weak for the excitation")]
    Tracking {
        /// master or slave.
        arm: &'static str,
        /// 1-based joint.
        joint: usize,
        /// The error (rad).
        error_rad: f64,
        /// Time into the run (s).
        time_s: f64,
    },
    /// An arm moved faster than allowed.
    #[error("the {arm} arm's joint {joint} moved at {speed:.2} rad/s at {time_s:.2} s (more than `identify.max_speed_rad_s`)")]
    Speed {
        /// master or slave.
        arm: &'static str,
        /// 1-based joint.
        joint: usize,
        /// Its speed (rad/s).
        speed: f64,
        /// Time into the run (s).
        time_s: f64,
    },
    /// A joint needed more than its torque budget for too long.
    #[error("the {arm} arm's joint {joint} needed {needed_mnm:.0} mN·m at {time_s:.2} s, above its budget of {budget_mnm:.0} mN·m for longer than `identify.torque_over_ms`")]
    Torque {
        /// master or slave.
        arm: &'static str,
        /// 1-based joint.
        joint: usize,
        /// What it asked for (mN·m).
        needed_mnm: f64,
        /// The budget (mN·m).
        budget_mnm: f64,
        /// Time into the run (s).
        time_s: f64,
    },
    /// An angle was not finite.
    #[error("the {arm} arm reported a non-finite angle at {time_s:.2} s")]
    NonFinite {
        /// master or slave.
        arm: &'static str,
        /// Time into the run (s).
        time_s: f64,
    },
    /// The device reported an error.
    #[error("the device reported an error at {time_s:.2} s: {description}")]
    DeviceError {
        /// The device's words for its status.
        description: String,
        /// Time into the run (s).
        time_s: f64,
    },
    /// The device applied zero torque for want of fresh commands.
    #[error("the device applied zero torque for {ticks} ticks in a row at {time_s:.2} s: the commands do not reach it in time")]
    CommandsNotApplied {
        /// Ticks in a row.
        ticks: u32,
        /// Time into the run (s).
        time_s: f64,
    },
    /// The run was asked to stop (SIGINT, SIGTERM).
    #[error("interrupted at {time_s:.2} s")]
    Interrupted {
        /// Time into the run (s).
        time_s: f64,
    },
    /// The device stopped sending samples.
    #[error("no sample from the device for {ms:.0} ms at {time_s:.2} s")]
    Silent {
        /// How long (ms).
        ms: f64,
        /// Time into the run (s).
        time_s: f64,
    },
    /// The record had no room for more samples.
    #[error("the record is full at {time_s:.2} s")]
    RecordFull {
        /// Time into the run (s).
        time_s: f64,
    },
}

impl StopReason {
    /// Whether the torque is zero already, so the run ends at once instead of releasing.
    fn ends_at_once(&self) -> bool {
        matches!(
            self,
            StopReason::NonFinite { .. }
                | StopReason::DeviceError { .. }
                | StopReason::CommandsNotApplied { .. }
                | StopReason::Silent { .. }
        )
    }
}

/// The segment index of rows outside the plan (the hold and release at the end).
pub const NO_SEGMENT: u32 = u32::MAX;

/// One recorded tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Row {
    /// The device sample's sequence number.
    pub seq: u64,
    /// The device sample's stamp: when the device woke for it (ns, monotonic).
    pub stamp_ns: u64,
    /// Ticks since the run began.
    pub tick: u64,
    /// Measured angles, master and slave (rad).
    pub angle: [Joint3; 2],
    /// The torques the device applied during the period before this sample (N·m).
    pub applied: [Joint3; 2],
    /// The torques commanded for the period after it (N·m).
    pub command: [Joint3; 2],
    /// The references (rad).
    pub reference: [Joint3; 2],
    /// Index of the plan's segment, [`NO_SEGMENT`] outside it.
    pub segment: u32,
}

/// A finished run: its plan, every tick's row, how it ended.
#[derive(Debug, Clone)]
pub struct Run {
    /// The plan it ran.
    pub plan: Plan,
    /// One row per device sample.
    pub rows: Vec<Row>,
    /// How it ended.
    pub status: Status,
}

/// Where a run is.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Moving.
    Running,
    /// Ended normally: the plan is done and the torque released.
    Finished,
    /// Stopped early (and released, unless the torque was zero already).
    Stopped(StopReason),
}

/// What one step gives.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Torques to send, master and slave (N·m): finite, within the limits.
    pub torque: [Joint3; 2],
    /// The tick to record.
    pub row: Row,
    /// Where the run is after this step.
    pub status: Status,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Running,
    Holding {
        until: u64,
        reason: Option<StopReason>,
    },
    Releasing {
        from: u64,
        reason: Option<StopReason>,
    },
    Over(Status),
}

/// Hold after a stop before the release (s).
const STOP_HOLD_S: f64 = 0.3;
/// Stale ticks in a row after which the device is taken not to apply the commands.
const STALE_TICKS: u32 = 20;

/// The excitation's state: the plan, each arm's observers and bounds.
#[derive(Debug, Clone)]
pub struct Excitation {
    plan: Plan,
    observers: [ArmObserver; 2],
    inertia: [Joint3; 2],
    kp: f64,
    kv: f64,
    budget: Joint3,
    limit: Joint3,
    over_ticks_max: u32,
    over: [[u32; 3]; 2],
    envelope: Envelope,
    max_error: f64,
    max_speed: f64,
    period_s: f64,
    tick: u64,
    segment: usize,
    inside: [bool; 2],
    stale: u32,
    phase: Phase,
    hold: [Joint3; 2],
    hold_ticks: u64,
    release_ticks: u64,
    describe: fn(u32) -> String,
}

impl Excitation {
    /// The excitation of `plan` on `config`'s gains, bounds and each arm's current nominal
    /// model; `describe` gives the device's words for its status bits (in a stop's message).
    pub fn new(config: &Config, plan: Plan, describe: fn(u32) -> String) -> Self {
        let c = &config.identify;
        let period = config.control.period_s;
        let observer = |arm| {
            ArmObserver::new(
                NominalModel::for_arm(&config.control, arm),
                config.control.cutoff_rad_s,
                period,
            )
        };
        let start = plan.start();
        Self {
            observers: [observer(ArmRole::Master), observer(ArmRole::Slave)],
            inertia: ArmRole::BOTH.map(|a| config.control.nominal(a).inertia_kg_m2),
            kp: c.kp,
            kv: c.kv,
            budget: config
                .control
                .torque_limit_nm
                .map(|l| l * c.torque_fraction),
            limit: config.control.torque_limit_nm,
            over_ticks_max: (c.torque_over_ms * 1e-3 / period).ceil() as u32,
            over: [[0; 3]; 2],
            envelope: Envelope::of(config),
            max_error: c.max_tracking_error_rad,
            max_speed: c.max_speed_rad_s,
            period_s: period,
            tick: 0,
            segment: 0,
            inside: [false; 2],
            stale: 0,
            phase: Phase::Running,
            hold: start,
            hold_ticks: (STOP_HOLD_S / period).round() as u64,
            release_ticks: (c.release_s / period).round().max(1.0) as u64,
            plan,
            describe,
        }
    }

    /// The plan it runs.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Ticks the whole run lasts if nothing stops it (plan and release).
    pub fn expected_ticks(&self) -> u64 {
        self.plan.total_ticks() + self.release_ticks + 1
    }

    /// Ticks stepped so far.
    pub fn ticks(&self) -> u64 {
        self.tick
    }

    /// Asks the run to stop (held, then released) for `reason`; no effect once it is over.
    pub fn stop(&mut self, reason: StopReason) {
        match &self.phase {
            Phase::Running => {
                self.phase = if reason.ends_at_once() {
                    Phase::Over(Status::Stopped(reason))
                } else {
                    Phase::Holding {
                        until: self.tick + self.hold_ticks,
                        reason: Some(reason),
                    }
                }
            }
            Phase::Holding {
                until,
                reason: None,
            } => {
                self.phase = Phase::Holding {
                    until: *until,
                    reason: Some(reason),
                }
            }
            Phase::Releasing { from, reason: None } => {
                self.phase = Phase::Releasing {
                    from: *from,
                    reason: Some(reason),
                }
            }
            _ => {}
        }
    }

    /// Time into the run (s).
    fn time_s(&self) -> f64 {
        self.tick as f64 * self.period_s
    }

    /// One device sample in, the torques and the row out.
    pub fn step(&mut self, sample: &DeviceSample) -> Step {
        let tick = self.tick;
        self.tick += 1;
        let angle = [sample.master_angle, sample.slave_angle];
        let mut row = Row {
            seq: sample.header.seq,
            stamp_ns: sample.header.stamp_ns,
            tick,
            angle,
            applied: [sample.applied_master_torque, sample.applied_slave_torque],
            segment: NO_SEGMENT,
            ..Row::default()
        };
        if let Phase::Over(status) = &self.phase {
            return Step {
                torque: [[0.0; 3]; 2],
                row,
                status: status.clone(),
            };
        }
        let time_s = tick as f64 * self.period_s;
        for arm in ArmRole::BOTH {
            if !all_finite(&angle[arm_index(arm)]) {
                self.phase = Phase::Over(Status::Stopped(StopReason::NonFinite {
                    arm: arm.name(),
                    time_s,
                }));
            }
        }
        if sample.status & device_status::DEVICE_ERROR != 0 {
            self.phase = Phase::Over(Status::Stopped(StopReason::DeviceError {
                description: (self.describe)(sample.status),
                time_s,
            }));
        }
        if tick > 0 && sample.status & device_status::COMMAND_STALE != 0 {
            self.stale += 1;
            if self.stale >= STALE_TICKS {
                self.phase = Phase::Over(Status::Stopped(StopReason::CommandsNotApplied {
                    ticks: self.stale,
                    time_s,
                }));
            }
        } else {
            self.stale = 0;
        }
        if let Phase::Over(status) = &self.phase {
            return Step {
                torque: [[0.0; 3]; 2],
                row,
                status: status.clone(),
            };
        }
        let est: [ArmEstimate; 2] = [
            self.observers[0].step(&angle[0]),
            self.observers[1].step(&angle[1]),
        ];

        let mut torque = [[0.0; 3]; 2];
        let mut status = Status::Running;
        match self.phase.clone() {
            Phase::Running => match self.plan.segment_at(tick, self.segment) {
                Some(seg) => {
                    self.segment = seg;
                    row.segment = seg as u32;
                    let mut stop = None;
                    for arm in 0..2 {
                        let r = self.plan.reference(arm, seg, tick);
                        row.reference[arm] = r.angle;
                        let (t, over) = self.track(arm, &r, &est[arm]);
                        torque[arm] = t;
                        if stop.is_none() {
                            stop = self.check(arm, seg, &r, &est[arm], over, time_s);
                        }
                    }
                    if let Some(reason) = stop {
                        self.hold = [est[0].angle, est[1].angle];
                        self.stop(reason);
                        torque = self.hold_torque(&est, 1.0);
                    }
                }
                None => {
                    self.hold = [0, 1].map(|a| {
                        let last = self.plan.segments().len() - 1;
                        self.plan.reference(a, last, self.plan.total_ticks()).angle
                    });
                    self.phase = Phase::Releasing {
                        from: tick,
                        reason: None,
                    };
                    torque = self.hold_torque(&est, 1.0);
                }
            },
            Phase::Holding { until, reason } => {
                torque = self.hold_torque(&est, 1.0);
                if tick >= until {
                    self.phase = Phase::Releasing { from: tick, reason };
                }
            }
            Phase::Releasing { from, reason } => {
                let done = (tick - from) as f64 / self.release_ticks as f64;
                torque = self.hold_torque(&est, (1.0 - done).max(0.0));
                if done >= 1.0 {
                    let end = match reason {
                        Some(r) => Status::Stopped(r),
                        None => Status::Finished,
                    };
                    self.phase = Phase::Over(end.clone());
                    status = end;
                    torque = [[0.0; 3]; 2];
                }
            }
            Phase::Over(_) => unreachable!("handled above"),
        }
        for arm in 0..2 {
            torque[arm] = saturate(torque[arm], self.limit);
            self.observers[arm].set_motor_torque(torque[arm]);
        }
        row.command = torque;
        Step {
            torque,
            row,
            status,
        }
    }

    /// The tracking law for `arm` on reference `r`, clamped at the budget; and which joints
    /// asked for more than it.
    fn track(&self, arm: usize, r: &Reference, est: &ArmEstimate) -> (Joint3, [Option<f64>; 3]) {
        let j = &self.inertia[arm];
        let mut out = [0.0; 3];
        let mut over = [None; 3];
        for i in 0..3 {
            let raw = j[i]
                * (r.acceleration[i]
                    + self.kp * (r.angle[i] - est.angle[i])
                    + self.kv * (r.velocity[i] - est.velocity[i]))
                + est.disturbance[i];
            let b = self.budget[i];
            if raw.abs() > b {
                over[i] = Some(raw);
            }
            out[i] = if raw.is_finite() {
                raw.clamp(-b, b)
            } else {
                0.0
            };
        }
        (out, over)
    }

    /// Holding both arms at their hold poses, scaled by `share` (the release).
    fn hold_torque(&self, est: &[ArmEstimate; 2], share: f64) -> [Joint3; 2] {
        [0, 1].map(|arm| {
            let r = Reference {
                angle: self.hold[arm],
                ..Reference::default()
            };
            let (t, _) = self.track(arm, &r, &est[arm]);
            t.map(|x| x * share)
        })
    }

    /// The checks of one arm at one tick; the reason to stop, if any.
    fn check(
        &mut self,
        arm: usize,
        seg: usize,
        r: &Reference,
        est: &ArmEstimate,
        over: [Option<f64>; 3],
        time_s: f64,
    ) -> Option<StopReason> {
        let name = ArmRole::BOTH[arm].name();
        for i in 0..3 {
            match over[i] {
                Some(raw) => {
                    self.over[arm][i] += 1;
                    if self.over[arm][i] > self.over_ticks_max {
                        return Some(StopReason::Torque {
                            arm: name,
                            joint: i + 1,
                            needed_mnm: raw.abs() * 1e3,
                            budget_mnm: self.budget[i] * 1e3,
                            time_s,
                        });
                    }
                }
                None => self.over[arm][i] = 0,
            }
            let error = (r.angle[i] - est.angle[i]).abs();
            if error > self.max_error {
                return Some(StopReason::Tracking {
                    arm: name,
                    joint: i + 1,
                    error_rad: error,
                    time_s,
                });
            }
            if est.velocity[i].abs() > self.max_speed {
                return Some(StopReason::Speed {
                    arm: name,
                    joint: i + 1,
                    speed: est.velocity[i].abs(),
                    time_s,
                });
            }
        }
        if !self.plan.arms().0[arm] {
            return None;
        }
        let violation = self.envelope.violation(&est.angle);
        match violation {
            None => self.inside[arm] = true,
            Some((what, key)) if self.inside[arm] => {
                return Some(StopReason::LeftEnvelope {
                    arm: name,
                    what,
                    key,
                    time_s,
                })
            }
            Some((what, key)) if seg > 0 => {
                return Some(StopReason::NotReached {
                    arm: name,
                    what,
                    key,
                })
            }
            Some(_) => {}
        }
        None
    }

    /// Whether the run is over.
    pub fn over(&self) -> bool {
        matches!(self.phase, Phase::Over(_))
    }

    /// Time into the run (s).
    pub fn elapsed_s(&self) -> f64 {
        self.time_s()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{ArmSet, Program};
    use shared::frames::FrameHeader;

    fn sample(seq: u64, q: [Joint3; 2], status: u32) -> DeviceSample {
        DeviceSample {
            header: FrameHeader::new(seq, seq * 1_000_000),
            master_angle: q[0],
            slave_angle: q[1],
            status,
            ..DeviceSample::default()
        }
    }

    fn excitation(config: &Config, start: [Joint3; 2]) -> Excitation {
        let plan = Plan::new(config, ArmSet::BOTH, Program::Identify, start).unwrap();
        Excitation::new(config, plan, |s| format!("status {s:#x}"))
    }

    /// Both arms as the nominal model has them (per joint, no coupling), integrated in 10
    /// substeps of the applied torque, their angles quantised like the Touch's encoders.
    fn nominal_plant(c: &Config, q: &mut [Joint3; 2], w: &mut [Joint3; 2], torque: &[Joint3; 2]) {
        let m = NominalModel::for_arm(&c.control, ArmRole::Master);
        for _ in 0..10 {
            for arm in 0..2 {
                for i in 0..3 {
                    let acc = (torque[arm][i]
                        - m.gravity_torque(&q[arm], i)
                        - m.friction_torque(w[arm][i], i))
                        / m.inertia[i];
                    w[arm][i] += acc * 1e-4;
                    q[arm][i] += w[arm][i] * 1e-4;
                }
            }
        }
    }

    fn quantised(q: [Joint3; 2]) -> [Joint3; 2] {
        q.map(|a| a.map(|x| (x / 4e-4).round() * 4e-4))
    }

    /// The excitation on arms that are its nominal model: it runs to the end within its bounds
    /// (tracking, torque, envelope), and releases the torque to zero.
    #[test]
    fn nominal_arms_run_to_the_end_and_are_released() {
        let c = Config::default();
        let (mut q, mut w) = ([[0.0, 0.3, 0.35], [0.02, 0.28, 0.3]], [[0.0; 3]; 2]);
        let mut e = excitation(&c, q);
        let mut k = 0;
        let mut largest_error = 0.0f64;
        let (status, last) = loop {
            let step = e.step(&sample(k, quantised(q), 0));
            k += 1;
            for arm in 0..2 {
                for i in 0..3 {
                    assert!(step.torque[arm][i].abs() <= c.control.torque_limit_nm[i]);
                    if step.row.segment != NO_SEGMENT {
                        largest_error =
                            largest_error.max((step.row.reference[arm][i] - q[arm][i]).abs());
                    }
                }
            }
            if step.status != Status::Running {
                break (step.status, step.torque);
            }
            nominal_plant(&c, &mut q, &mut w, &step.torque);
            assert!(k < 2 * e.expected_ticks(), "never ended");
        };
        assert_eq!(status, Status::Finished);
        assert_eq!(last, [[0.0; 3]; 2]);
        assert!(k >= e.plan().total_ticks());
        assert!(
            largest_error < 0.5 * c.identify.max_tracking_error_rad,
            "{largest_error}"
        );
        // Over: zero torque from now on.
        assert_eq!(e.step(&sample(k, q, 0)).torque, [[0.0; 3]; 2]);
    }

    #[test]
    fn an_arm_that_does_not_follow_is_stopped_and_released() {
        let c = Config::default();
        let pose = c.identify.pose_rad;
        let mut e = excitation(&c, [pose; 2]);
        // The arms never move (blocked): the reference runs away from them.
        let mut end = None;
        for k in 0..200_000 {
            let step = e.step(&sample(k, [pose; 2], 0));
            if let Status::Stopped(r) = step.status {
                end = Some((k, r, step.torque));
                break;
            }
        }
        let (k, reason, torque) = end.expect("stopped");
        assert!(
            matches!(
                reason,
                StopReason::Tracking { .. } | StopReason::Torque { .. }
            ),
            "{reason}"
        );
        assert_eq!(torque, [[0.0; 3]; 2]);
        assert!(k < e.plan().total_ticks(), "{k}");
    }

    #[test]
    fn leaving_the_envelope_stops_and_a_device_error_ends_at_once() {
        let c = Config::default();
        let pose = c.identify.pose_rad;
        // A box whose floor is 3 mm under the pose's tip (the plan is made with the default).
        let mut tight = c.clone();
        tight.identify.tip_min_m[2] = -0.055;
        let plan = Plan::new(&c, ArmSet::BOTH, Program::Identify, [pose; 2]).unwrap();
        let mut e = Excitation::new(&tight, plan, |s| format!("status {s:#x}"));
        for k in 0..100 {
            assert_eq!(e.step(&sample(k, [pose; 2], 0)).status, Status::Running);
        }
        // The slave's upper arm sinks 40 mrad in 0.1 s, within the tracking bound: its tip
        // drops 4.6 mm, under the floor.
        let low = |k: u64| {
            [
                pose[0],
                pose[1] - 0.04 * ((k - 100) as f64 / 100.0).min(1.0),
                pose[2],
            ]
        };
        assert!(Envelope::of(&tight).violation(&low(300)).is_some());
        let mut reason = None;
        for k in 100..3000 {
            if let Status::Stopped(r) = e.step(&sample(k, [pose, low(k)], 0)).status {
                reason = Some(r);
                break;
            }
        }
        let reason = reason.expect("stopped");
        assert!(
            matches!(&reason, StopReason::LeftEnvelope { arm: "slave", key, .. } if key.starts_with("identify.")),
            "{reason}"
        );

        let mut e = excitation(&c, [pose; 2]);
        e.step(&sample(0, [pose; 2], 0));
        let step = e.step(&sample(
            1,
            [pose; 2],
            device_status::DEVICE_ERROR | (0x200 << 16),
        ));
        assert!(
            matches!(&step.status, Status::Stopped(StopReason::DeviceError { description, .. }) if description.contains("0x2")),
            "{:?}",
            step.status
        );
        assert_eq!(step.torque, [[0.0; 3]; 2]);
        let step = e.step(&sample(2, [[f64::NAN; 3]; 2], 0));
        assert_eq!(step.torque, [[0.0; 3]; 2]);
    }

    #[test]
    fn stale_commands_and_an_interruption_stop_the_run() {
        let c = Config::default();
        let pose = c.identify.pose_rad;
        let mut e = excitation(&c, [pose; 2]);
        let mut stopped = None;
        for k in 0..100 {
            let s = e.step(&sample(k, [pose; 2], device_status::COMMAND_STALE));
            if let Status::Stopped(r) = s.status {
                stopped = Some((k, r));
                break;
            }
        }
        let (k, r) = stopped.expect("stopped");
        assert!(
            matches!(r, StopReason::CommandsNotApplied { .. }) && k as u32 == STALE_TICKS,
            "{k} {r}"
        );

        let mut e = excitation(&c, [pose; 2]);
        e.step(&sample(0, [pose; 2], 0));
        e.stop(StopReason::Interrupted { time_s: 0.001 });
        let mut k = 1;
        let status = loop {
            let s = e.step(&sample(k, [pose; 2], 0));
            k += 1;
            if s.status != Status::Running {
                break s.status;
            }
        };
        assert!(matches!(
            status,
            Status::Stopped(StopReason::Interrupted { .. })
        ));
        // Held, then released over release_s: it took about that long.
        let expected = (STOP_HOLD_S + c.identify.release_s) / c.control.period_s;
        assert!((k as f64 - expected).abs() < 5.0, "{k} vs {expected}");
    }
}
