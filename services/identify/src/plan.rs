//! The excitation's trajectory, planned before anything moves: a list of segments, each a
//! closed-form reference (angle, velocity, acceleration) per arm and tick, and the checks that
//! refuse a plan leaving the envelope of `[identify]` or needing more torque than its budget
//! by the current nominal model. No clock, no I/O.
//!
//! Identification, per repetition and joint (the other joints held at `identify.pose_rad`):
//! a move to `pose - amplitude`, then for each speed a sweep up to `pose + amplitude` and back
//! (smooth starts and stops at `acceleration_rad_s2`, a dwell at each end), a move back to the
//! pose and a sinusoidal oscillation about it, ramped in and out over one cycle each. The
//! verification (`--verify`) moves all three joints at once about the pose for
//! `verify_seconds`. Both begin with a smooth move from where each arm is to the pose; an arm
//! that is not being identified holds where it started.

use shared::config::{ArmNominal, ArmRole, Config, IdentifyConfig};
use shared::Joint3;
use std::f64::consts::PI;

/// Index of an arm in per-arm arrays: master 0, slave 1.
pub fn arm_index(arm: ArmRole) -> usize {
    match arm {
        ArmRole::Master => 0,
        ArmRole::Slave => 1,
    }
}

/// The arms a run identifies (moves); the others hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArmSet(pub [bool; 2]);

impl ArmSet {
    /// The master only.
    pub const MASTER: ArmSet = ArmSet([true, false]);
    /// The slave only.
    pub const SLAVE: ArmSet = ArmSet([false, true]);
    /// Both arms, at the same time.
    pub const BOTH: ArmSet = ArmSet([true, true]);

    /// Whether `arm` moves.
    pub fn contains(self, arm: ArmRole) -> bool {
        self.0[arm_index(arm)]
    }

    /// The arms that move, master first.
    pub fn roles(self) -> impl Iterator<Item = ArmRole> {
        ArmRole::BOTH.into_iter().filter(move |a| self.contains(*a))
    }
}

/// What a run does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Program {
    /// The identification excitation, joint by joint.
    Identify,
    /// The free motion of `--verify`, all joints at once.
    Verify,
}

/// What a segment is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentKind {
    /// A smooth move between poses.
    Move,
    /// A constant-velocity sweep of one joint with smooth start and stop.
    Sweep,
    /// The joint at rest between sweeps.
    Dwell,
    /// A sinusoidal oscillation of one joint.
    Oscillate,
    /// All joints at once, the free motion of `--verify`.
    Verify,
}

/// The closed-form shape of a segment.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    /// Every moving arm from `from` to `to` (all joints), a cosine blend over `seconds`.
    Move {
        from: [Joint3; 2],
        to: [Joint3; 2],
        seconds: f64,
    },
    /// The joint from offset `a` to `b` about the pose: a smooth ramp to `speed` over
    /// `ramp_s`, constant speed for `cruise_s`, a smooth ramp down.
    Sweep {
        a: f64,
        b: f64,
        speed: f64,
        ramp_s: f64,
        cruise_s: f64,
    },
    /// The joint at rest at `offset`.
    Dwell { offset: f64 },
    /// `amplitude · w(t) · sin(2π hz t)` about the pose, `w` ramping in over the first cycle and
    /// out over the last of `cycles + 2`.
    Oscillate {
        amplitude: f64,
        hz: f64,
        cycles: u32,
    },
    /// Every joint `amplitude · w(t) · sin(2π hz t)`, `w` ramping over 1 s at each end.
    Verify {
        amplitude: Joint3,
        hz: Joint3,
        seconds: f64,
    },
}

/// One piece of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// What it is for.
    pub kind: SegmentKind,
    /// The joint it moves (0-based), `None` for moves of every joint.
    pub joint: Option<usize>,
    /// Which repetition of the identification it belongs to (0-based).
    pub repetition: u32,
    /// Its first tick.
    pub start_tick: u64,
    /// Its length in ticks.
    pub ticks: u64,
    shape: Shape,
}

impl Segment {
    /// The joint's offset from the pose, velocity and acceleration at `t` seconds into a
    /// one-joint segment.
    fn joint_reference(&self, t: f64) -> (f64, f64, f64) {
        match self.shape {
            Shape::Sweep {
                a,
                b,
                speed,
                ramp_s,
                cruise_s,
            } => sweep(a, b, speed, ramp_s, cruise_s, t),
            Shape::Dwell { offset } => (offset, 0.0, 0.0),
            Shape::Oscillate {
                amplitude,
                hz,
                cycles,
            } => {
                let cycle = 1.0 / hz;
                let total = cycle * f64::from(cycles + 2);
                oscillation(amplitude, hz, cycle, total, t)
            }
            Shape::Move { .. } | Shape::Verify { .. } => (0.0, 0.0, 0.0),
        }
    }
}

/// Angle, velocity and acceleration of an arm's reference at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Angle (rad).
    pub angle: Joint3,
    /// Velocity (rad/s).
    pub velocity: Joint3,
    /// Acceleration (rad/s²).
    pub acceleration: Joint3,
}

/// Why a plan was refused before anything moved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The excitation would leave the envelope, or need more than its torque budget.
    #[error("the excitation would not be safe: `{key}`: {reason}")]
    Unsafe {
        /// The `[identify]` key (or `control` key) to change.
        key: String,
        /// What would happen.
        reason: String,
    },
    /// An arm starts at a non-finite angle.
    #[error("the {arm} arm reports a non-finite angle: {angle:?}")]
    NonFiniteStart {
        /// master or slave.
        arm: &'static str,
        /// Its angles.
        angle: Joint3,
    },
}

fn unsafe_plan<T>(key: impl Into<String>, reason: String) -> Result<T, PlanError> {
    Err(PlanError::Unsafe {
        key: key.into(),
        reason,
    })
}

/// The envelope a run stays in: joint ranges (joint 3 relative), the tip's box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Lowest joint angles, joint 3 relative (rad).
    pub joint_min: Joint3,
    /// Highest joint angles, joint 3 relative (rad).
    pub joint_max: Joint3,
    /// Lowest tip coordinates (m).
    pub tip_min: [f64; 3],
    /// Highest tip coordinates (m).
    pub tip_max: [f64; 3],
    /// Link lengths the tip is computed with (m).
    pub links: [f64; 2],
}

impl Envelope {
    /// The envelope of a configuration (`[identify]`, the links of `control.envelope`).
    pub fn of(config: &Config) -> Self {
        let c = &config.identify;
        Self {
            joint_min: c.joint_min_rad,
            joint_max: c.joint_max_rad,
            tip_min: c.tip_min_m,
            tip_max: c.tip_max_m,
            links: config.control.envelope.link_lengths_m,
        }
    }

    /// Where `q` is outside the envelope, if it is: `(what, key)`, e.g.
    /// `("joint 2 at 1.80 rad is above 1.70", "identify.joint_max_rad[1]")`.
    pub fn violation(&self, q: &Joint3) -> Option<(String, String)> {
        let relative = [q[0], q[1], q[2] - q[1]];
        for i in 0..3 {
            let what = if i == 2 { "joint 3 (θ3-θ2)" } else { "" };
            let name = if what.is_empty() {
                format!("joint {}", i + 1)
            } else {
                what.to_owned()
            };
            if relative[i] < self.joint_min[i] {
                return Some((
                    format!(
                        "{name} at {:.3} rad is below {:.3}",
                        relative[i], self.joint_min[i]
                    ),
                    format!("identify.joint_min_rad[{i}]"),
                ));
            }
            if relative[i] > self.joint_max[i] {
                return Some((
                    format!(
                        "{name} at {:.3} rad is above {:.3}",
                        relative[i], self.joint_max[i]
                    ),
                    format!("identify.joint_max_rad[{i}]"),
                ));
            }
        }
        let tip = shared::kinematics::tip(self.links, q);
        for i in 0..3 {
            let axis = ["x", "y", "z"][i];
            if tip[i] < self.tip_min[i] {
                return Some((
                    format!(
                        "the tip's {axis} at {:.1} mm is below {:.1} mm",
                        tip[i] * 1e3,
                        self.tip_min[i] * 1e3
                    ),
                    format!("identify.tip_min_m[{i}]"),
                ));
            }
            if tip[i] > self.tip_max[i] {
                return Some((
                    format!(
                        "the tip's {axis} at {:.1} mm is above {:.1} mm",
                        tip[i] * 1e3,
                        self.tip_max[i] * 1e3
                    ),
                    format!("identify.tip_max_m[{i}]"),
                ));
            }
        }
        None
    }
}

/// A planned run: its segments and where every arm starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    segments: Vec<Segment>,
    total_ticks: u64,
    period_s: f64,
    pose: Joint3,
    start: [Joint3; 2],
    arms: ArmSet,
    program: Program,
}

/// Offset, velocity, acceleration of a sweep from `a` to `b` at `t` (see [`Shape::Sweep`]).
fn sweep(a: f64, b: f64, speed: f64, ramp: f64, cruise: f64, t: f64) -> (f64, f64, f64) {
    let s = if b >= a { 1.0 } else { -1.0 };
    let v = speed;
    let t = t.clamp(0.0, 2.0 * ramp + cruise);
    if t < ramp {
        let x = PI * t / ramp;
        (
            a + s * v * (t / 2.0 - ramp / (2.0 * PI) * x.sin()),
            s * v * (1.0 - x.cos()) / 2.0,
            s * v * PI / (2.0 * ramp) * x.sin(),
        )
    } else if t < ramp + cruise {
        (a + s * v * (ramp / 2.0 + (t - ramp)), s * v, 0.0)
    } else {
        let u = t - ramp - cruise;
        let x = PI * u / ramp;
        (
            a + s * v * (ramp / 2.0 + cruise + u / 2.0 + ramp / (2.0 * PI) * x.sin()),
            s * v * (1.0 + x.cos()) / 2.0,
            -s * v * PI / (2.0 * ramp) * x.sin(),
        )
    }
}

/// A window rising over `ramp` s from 0, flat, falling over the last `ramp` s of `total`, and
/// its first two derivatives.
fn window(ramp: f64, total: f64, t: f64) -> (f64, f64, f64) {
    let up = |u: f64| {
        let x = PI * u / ramp;
        (
            (1.0 - x.cos()) / 2.0,
            PI / (2.0 * ramp) * x.sin(),
            PI * PI / (2.0 * ramp * ramp) * x.cos(),
        )
    };
    if t <= 0.0 || t >= total {
        (0.0, 0.0, 0.0)
    } else if t < ramp {
        up(t)
    } else if t > total - ramp {
        let (w, dw, ddw) = up(total - t);
        (w, -dw, ddw)
    } else {
        (1.0, 0.0, 0.0)
    }
}

/// `amplitude · w(t) · sin(2π hz t)` and its derivatives, `w` the [`window`].
fn oscillation(amplitude: f64, hz: f64, ramp: f64, total: f64, t: f64) -> (f64, f64, f64) {
    let (w, dw, ddw) = window(ramp, total, t);
    let om = 2.0 * PI * hz;
    let (s, c) = (om * t).sin_cos();
    (
        amplitude * w * s,
        amplitude * (dw * s + w * om * c),
        amplitude * (ddw * s + 2.0 * dw * om * c - w * om * om * s),
    )
}

/// The verification's amplitude per joint: 60 % of the sweeps' (rad).
const VERIFY_SHARE: f64 = 0.6;
/// The verification's frequency per joint (Hz): incommensurate, so the joints' phases mix.
const VERIFY_HZ: Joint3 = [0.37, 0.53, 0.71];
/// Ramp of the verification's window (s).
const VERIFY_RAMP_S: f64 = 1.0;
/// Shortest move between poses (s).
const MIN_MOVE_S: f64 = 0.5;

impl Plan {
    /// Plans `program` for `arms` starting at `start` (master, slave), checking it against the
    /// envelope and the torque budget by the current nominal model of each arm.
    pub fn new(
        config: &Config,
        arms: ArmSet,
        program: Program,
        start: [Joint3; 2],
    ) -> Result<Self, PlanError> {
        let c = &config.identify;
        for arm in ArmRole::BOTH {
            let q = start[arm_index(arm)];
            if !shared::units::all_finite(&q) {
                return Err(PlanError::NonFiniteStart {
                    arm: arm.name(),
                    angle: q,
                });
            }
        }
        let period = config.control.period_s;
        let mut plan = Plan {
            segments: Vec::new(),
            total_ticks: 0,
            period_s: period,
            pose: c.pose_rad,
            start,
            arms,
            program,
        };
        plan.check(config)?;
        let to = [c.pose_rad; 2];
        let mut from = start;
        for arm in ArmRole::BOTH {
            if !arms.contains(arm) {
                from[arm_index(arm)] = c.pose_rad;
            }
        }
        let distance = (0..2)
            .flat_map(|a| (0..3).map(move |j| (a, j)))
            .map(|(a, j)| (to[a][j] - from[a][j]).abs())
            .fold(0.0, f64::max);
        let seconds = (distance * PI / (2.0 * c.move_speed_rad_s)).max(MIN_MOVE_S);
        plan.push(
            SegmentKind::Move,
            None,
            0,
            seconds,
            Shape::Move { from, to, seconds },
        );
        match program {
            Program::Identify => {
                for rep in 0..c.repetitions {
                    for j in 0..3 {
                        plan.push_joint(c, j, rep);
                    }
                }
            }
            Program::Verify => {
                let amplitude = c.amplitude_rad.map(|a| a * VERIFY_SHARE);
                let seconds = c.verify_seconds.max(2.0 * VERIFY_RAMP_S + 1.0);
                plan.push(
                    SegmentKind::Verify,
                    None,
                    0,
                    seconds,
                    Shape::Verify {
                        amplitude,
                        hz: VERIFY_HZ,
                        seconds,
                    },
                );
                plan.push(
                    SegmentKind::Dwell,
                    None,
                    0,
                    c.dwell_s,
                    Shape::Dwell { offset: 0.0 },
                );
            }
        }
        Ok(plan)
    }

    fn push(&mut self, kind: SegmentKind, joint: Option<usize>, rep: u32, s: f64, shape: Shape) {
        let ticks = (s / self.period_s).ceil().max(1.0) as u64;
        self.segments.push(Segment {
            kind,
            joint,
            repetition: rep,
            start_tick: self.total_ticks,
            ticks,
            shape,
        });
        self.total_ticks += ticks;
    }

    /// A sweep of joint `j` from offset `a` to `b` at `speed` with peak acceleration `acc`.
    fn push_sweep(
        &mut self,
        kind: SegmentKind,
        j: usize,
        rep: u32,
        (a, b): (f64, f64),
        speed: f64,
        acc: f64,
    ) {
        let ramp = PI * speed / (2.0 * acc);
        let cruise = ((b - a).abs() - speed * ramp).max(0.0) / speed;
        self.push(
            kind,
            Some(j),
            rep,
            2.0 * ramp + cruise,
            Shape::Sweep {
                a,
                b,
                speed,
                ramp_s: ramp,
                cruise_s: cruise,
            },
        );
    }

    fn push_joint(&mut self, c: &IdentifyConfig, j: usize, rep: u32) {
        let (amp, acc) = (c.amplitude_rad[j], c.acceleration_rad_s2[j]);
        let dwell = |p: &mut Plan, offset: f64| {
            p.push(
                SegmentKind::Dwell,
                Some(j),
                rep,
                c.dwell_s,
                Shape::Dwell { offset },
            )
        };
        self.push_sweep(
            SegmentKind::Move,
            j,
            rep,
            (0.0, -amp),
            c.move_speed_rad_s,
            acc,
        );
        dwell(self, -amp);
        for v in c.speeds_rad_s {
            self.push_sweep(SegmentKind::Sweep, j, rep, (-amp, amp), v, acc);
            dwell(self, amp);
            self.push_sweep(SegmentKind::Sweep, j, rep, (amp, -amp), v, acc);
            dwell(self, -amp);
        }
        self.push_sweep(
            SegmentKind::Move,
            j,
            rep,
            (-amp, 0.0),
            c.move_speed_rad_s,
            acc,
        );
        dwell(self, 0.0);
        let hz = c.oscillation_hz;
        self.push(
            SegmentKind::Oscillate,
            Some(j),
            rep,
            f64::from(c.oscillation_cycles + 2) / hz,
            Shape::Oscillate {
                amplitude: c.oscillation_rad[j],
                hz,
                cycles: c.oscillation_cycles,
            },
        );
        dwell(self, 0.0);
    }

    /// Refuses a plan whose poses leave the envelope, whose sweeps do not fit their span, or
    /// whose peak torque by the current nominal model exceeds the budget.
    fn check(&self, config: &Config) -> Result<(), PlanError> {
        let c = &config.identify;
        let envelope = Envelope::of(config);
        if let Some((what, key)) = envelope.violation(&c.pose_rad) {
            return unsafe_plan(
                "identify.pose_rad",
                format!("the pose itself is outside the envelope: {what} ({key})"),
            );
        }
        // Every point a joint's sweep passes, the others at the pose; for the verification,
        // every corner and mid-point of the joints' amplitudes together.
        let points: Vec<(Joint3, String)> = match self.program {
            Program::Identify => (0..3)
                .flat_map(|j| {
                    (0..=40).map(move |k| {
                        let mut q = c.pose_rad;
                        q[j] += c.amplitude_rad[j] * (f64::from(k) / 20.0 - 1.0);
                        (q, format!("identify.amplitude_rad[{j}]"))
                    })
                })
                .collect(),
            Program::Verify => {
                let mut out = Vec::new();
                for a in [-1.0, 0.0, 1.0] {
                    for b in [-1.0, 0.0, 1.0] {
                        for d in [-1.0, 0.0, 1.0] {
                            let s = [a, b, d];
                            let q = std::array::from_fn(|i| {
                                c.pose_rad[i] + s[i] * VERIFY_SHARE * c.amplitude_rad[i]
                            });
                            out.push((q, "identify.amplitude_rad".to_owned()));
                        }
                    }
                }
                out
            }
        };
        for (q, key) in &points {
            if let Some((what, limit)) = envelope.violation(q) {
                return unsafe_plan(
                    key.clone(),
                    format!("the excitation would reach {q:.3?} rad, where {what} ({limit})"),
                );
            }
        }
        for j in 0..3 {
            let span = 2.0 * c.amplitude_rad[j];
            for (i, v) in c.speeds_rad_s.iter().enumerate() {
                let ramp = PI * v / (2.0 * c.acceleration_rad_s2[j]);
                if v * ramp > span {
                    return unsafe_plan(
                        format!("identify.speeds_rad_s[{i}]"),
                        format!(
                            "joint {} cannot reach {v} rad/s and stop again within its span of {span:.2} rad at {} rad/s² (identify.acceleration_rad_s2[{j}])",
                            j + 1,
                            c.acceleration_rad_s2[j]
                        ),
                    );
                }
            }
        }
        for arm in self.arms.roles() {
            let model = config.control.nominal(arm);
            let budget = config
                .control
                .torque_limit_nm
                .map(|l| l * c.torque_fraction);
            for j in 0..3 {
                let need = peak_torque(&model, c, j);
                if need > budget[j] {
                    return unsafe_plan(
                        format!("identify.acceleration_rad_s2[{j}]"),
                        format!(
                            "the {} arm's joint {} would need about {:.0} mN·m by its current nominal model, above the budget of {:.0} mN·m (identify.torque_fraction of control.torque_limit_nm[{j}])",
                            arm.name(),
                            j + 1,
                            need * 1e3,
                            budget[j] * 1e3
                        ),
                    );
                }
            }
        }
        Ok(())
    }

    /// The segments, in order.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Ticks the plan lasts.
    pub fn total_ticks(&self) -> u64 {
        self.total_ticks
    }

    /// Seconds the plan lasts.
    pub fn seconds(&self) -> f64 {
        self.total_ticks as f64 * self.period_s
    }

    /// The arms that move.
    pub fn arms(&self) -> ArmSet {
        self.arms
    }

    /// What the plan does.
    pub fn program(&self) -> Program {
        self.program
    }

    /// The pose the excitation is centred on (rad).
    pub fn pose(&self) -> Joint3 {
        self.pose
    }

    /// Where each arm started (rad).
    pub fn start(&self) -> [Joint3; 2] {
        self.start
    }

    /// Index of the segment holding `tick`, searching forward from `from` (ticks only go
    /// forward in a run); `None` past the end.
    pub fn segment_at(&self, tick: u64, from: usize) -> Option<usize> {
        let mut i = from.min(self.segments.len());
        while i < self.segments.len() {
            let s = &self.segments[i];
            if tick < s.start_tick + s.ticks {
                return (tick >= s.start_tick).then_some(i);
            }
            i += 1;
        }
        None
    }

    /// Arm `arm`'s reference at `tick` of segment `segment` (an arm that does not move holds
    /// its start).
    pub fn reference(&self, arm: usize, segment: usize, tick: u64) -> Reference {
        if !self.arms.0[arm] {
            return Reference {
                angle: self.start[arm],
                ..Reference::default()
            };
        }
        let seg = &self.segments[segment];
        let t = (tick.saturating_sub(seg.start_tick)) as f64 * self.period_s;
        let mut r = Reference {
            angle: self.pose,
            ..Reference::default()
        };
        match seg.shape {
            Shape::Move { from, to, seconds } => {
                let x = PI * (t / seconds).clamp(0.0, 1.0);
                for i in 0..3 {
                    let d = to[arm][i] - from[arm][i];
                    r.angle[i] = from[arm][i] + d * (1.0 - x.cos()) / 2.0;
                    if t < seconds {
                        r.velocity[i] = d * PI / (2.0 * seconds) * x.sin();
                        r.acceleration[i] = d * PI * PI / (2.0 * seconds * seconds) * x.cos();
                    }
                }
            }
            Shape::Verify {
                amplitude,
                hz,
                seconds,
            } => {
                for i in 0..3 {
                    let (q, w, a) = oscillation(amplitude[i], hz[i], VERIFY_RAMP_S, seconds, t);
                    r.angle[i] += q;
                    r.velocity[i] = w;
                    r.acceleration[i] = a;
                }
            }
            _ => {
                if let Some(j) = seg.joint {
                    let (q, w, a) = seg.joint_reference(t);
                    r.angle[j] += q;
                    r.velocity[j] = w;
                    r.acceleration[j] = a;
                }
            }
        }
        r
    }
}

/// The largest torque joint `j`'s excitation needs by `model`: inertia at the peak
/// acceleration (sweeps' or the oscillation's), friction at the top speed, gravity at its
/// largest over the sweep (N·m).
fn peak_torque(model: &ArmNominal, c: &IdentifyConfig, j: usize) -> f64 {
    let om = 2.0 * PI * c.oscillation_hz;
    let acc = c.acceleration_rad_s2[j].max(c.oscillation_rad[j] * om * om * 1.3);
    let speed = c.speeds_rad_s[2];
    let gravity = match j {
        1 => {
            let lo = c.pose_rad[1] - c.amplitude_rad[1];
            let hi = c.pose_rad[1] + c.amplitude_rad[1];
            model.gravity_nm[1]
                * if lo <= 0.0 && hi >= 0.0 {
                    1.0
                } else {
                    lo.cos().abs().max(hi.cos().abs())
                }
        }
        2 => {
            let lo = c.pose_rad[2] - c.amplitude_rad[2];
            let hi = c.pose_rad[2] + c.amplitude_rad[2];
            let half_pi = PI / 2.0;
            model.gravity_nm[2]
                * if lo <= half_pi && hi >= half_pi {
                    1.0
                } else {
                    lo.sin().abs().max(hi.sin().abs())
                }
        }
        _ => 0.0,
    };
    // Joint 1's inertia grows with the reach; the nominal one is a constant, so leave room.
    model.inertia_kg_m2[j] * acc * 1.2
        + model.viscous_nms_per_rad[j] * speed
        + model.coulomb_nm[j]
        + gravity
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(program: Program) -> Plan {
        let c = Config::default();
        Plan::new(
            &c,
            ArmSet::BOTH,
            program,
            [[0.0, 0.25, 0.3], [0.05, 0.3, 0.25]],
        )
        .unwrap()
    }

    #[test]
    fn references_are_continuous_and_their_derivatives_agree() {
        for program in [Program::Identify, Program::Verify] {
            let p = plan(program);
            let dt = 0.001;
            let mut seg = 0;
            let mut last: Option<Reference> = None;
            for tick in 0..p.total_ticks() {
                seg = p.segment_at(tick, seg).unwrap();
                for arm in 0..2 {
                    let r = p.reference(arm, seg, tick);
                    if arm == 1 {
                        continue;
                    }
                    if let Some(l) = last {
                        for i in 0..3 {
                            // Angle steps match the velocity, velocity steps the acceleration.
                            let dq = r.angle[i] - l.angle[i];
                            let mean_w = (r.velocity[i] + l.velocity[i]) / 2.0;
                            assert!(
                                (dq - mean_w * dt).abs() < 2e-5,
                                "{program:?} tick {tick} joint {i}: {dq} vs {mean_w}"
                            );
                            let dw = r.velocity[i] - l.velocity[i];
                            let mean_a = (r.acceleration[i] + l.acceleration[i]) / 2.0;
                            assert!(
                                (dw - mean_a * dt).abs() < 2e-3,
                                "{program:?} tick {tick} joint {i}: {dw} vs {mean_a}"
                            );
                        }
                    }
                    last = Some(r);
                }
            }
            // Ends at the pose, at rest.
            let end = p.reference(0, p.segments().len() - 1, p.total_ticks() - 1);
            for i in 0..3 {
                assert!((end.angle[i] - p.pose()[i]).abs() < 1e-9, "{end:?}");
                assert!(end.velocity[i].abs() < 1e-6);
            }
        }
    }

    #[test]
    fn sweeps_reach_their_speeds_and_stay_within_their_bounds() {
        let c = Config::default();
        let p = plan(Program::Identify);
        let mut top = [0.0f64; 3];
        let mut acc = [0.0f64; 3];
        let mut seg = 0;
        for tick in 0..p.total_ticks() {
            seg = p.segment_at(tick, seg).unwrap();
            if seg == 0 {
                continue; // the move from the start to the pose
            }
            let r = p.reference(0, seg, tick);
            for i in 0..3 {
                top[i] = top[i].max(r.velocity[i].abs());
                if p.segments()[seg].kind == SegmentKind::Sweep {
                    acc[i] = acc[i].max(r.acceleration[i].abs());
                }
                let off = (r.angle[i] - c.identify.pose_rad[i]).abs();
                assert!(off <= c.identify.amplitude_rad[i] + 1e-9);
            }
        }
        for i in 0..3 {
            assert!(
                (top[i] - c.identify.speeds_rad_s[2]).abs() < 1e-3,
                "{top:?}"
            );
            assert!(
                (acc[i] - c.identify.acceleration_rad_s2[i]).abs()
                    < 0.05 * c.identify.acceleration_rad_s2[i],
                "{acc:?}"
            );
        }
        // The arm that does not move holds its start.
        let q = p.start()[1];
        let held = Plan::new(&c, ArmSet::MASTER, Program::Identify, p.start()).unwrap();
        assert_eq!(held.reference(1, 5, 3000).angle, q);
    }

    #[test]
    fn an_excitation_leaving_the_envelope_or_the_torque_budget_is_refused_naming_the_key() {
        let start = [[0.0, 0.25, 0.3]; 2];
        let mut c = Config::default();
        c.identify.amplitude_rad[1] = 0.5;
        let e = Plan::new(&c, ArmSet::BOTH, Program::Identify, start).unwrap_err();
        assert!(
            matches!(&e, PlanError::Unsafe { key, .. } if key == "identify.amplitude_rad[1]"),
            "{e}"
        );
        assert!(e.to_string().contains("tip_min_m"), "{e}");
        let mut c = Config::default();
        c.identify.acceleration_rad_s2[1] = 40.0;
        let e = Plan::new(&c, ArmSet::SLAVE, Program::Identify, start).unwrap_err();
        assert!(
            matches!(&e, PlanError::Unsafe { key, .. } if key == "identify.acceleration_rad_s2[1]"),
            "{e}"
        );
        assert!(e.to_string().contains("slave"), "{e}");
        let mut c = Config::default();
        c.identify.pose_rad = [0.0, 0.1, 0.2];
        let e = Plan::new(&c, ArmSet::BOTH, Program::Verify, start).unwrap_err();
        assert!(
            matches!(&e, PlanError::Unsafe { key, .. } if key == "identify.pose_rad"),
            "{e}"
        );
        let e = Plan::new(
            &Config::default(),
            ArmSet::BOTH,
            Program::Identify,
            [[f64::NAN; 3]; 2],
        )
        .unwrap_err();
        assert!(matches!(e, PlanError::NonFiniteStart { .. }));
    }
}
