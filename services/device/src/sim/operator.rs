//! The virtual operator: a human hand holding the master's stylus, modelled as a task-space
//! impedance (`F = K (x_target - x) + B (v_target - v)`) around a target that follows the
//! paper's three steps:
//!
//! 1. hold at point 1 (just above the paper, behind the ruler) while master and slave
//!    synchronise;
//! 2. move down onto the paper and forward (+x, the same direction whatever the ruler's
//!    inclination, as a person does who does not aim at the edge), until the hand *feels* the
//!    ruler push back through the master;
//! 3. slide along the edge to point 3, regulating the felt force down onto the paper and
//!    against the edge: when it feels less than it wants, it pushes further.
//!
//! Each demonstration draws its hold time, start point, speed, forces, stiffness and tremor from
//! a seed, so demonstrations differ the way a person's do, and the same seed repeats exactly.

use crate::sim::edge::Edge;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::config::{OperatorConfig, WorldConfig};
use std::f64::consts::TAU;

/// Which of the paper's steps the hand is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Step 1: holding at point 1.
    Hold = 0,
    /// Step 2: moving to the ruler.
    Approach = 1,
    /// Step 3: sliding along the edge.
    Slide = 2,
    /// At point 3: holding, still pressing.
    Done = 3,
}

/// The values one demonstration drew from the operator configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Demonstration {
    /// Step 1 duration (s).
    pub hold_s: f64,
    /// Point 1 (m).
    pub start: Vector3<f64>,
    /// Step 2 time scale (s): the pencil is down after 40 % of it.
    pub approach_s: f64,
    /// Step 2 forward speed (m/s).
    pub approach_speed_m_s: f64,
    /// Sliding speed (m/s).
    pub speed_m_s: f64,
    /// Intended line length along the edge (m).
    pub line_length_m: f64,
    /// Downward pressing force (N).
    pub press_down_n: f64,
    /// Pressing force against the edge (N).
    pub press_edge_n: f64,
    /// Hand stiffness (N/m).
    pub stiffness_n_per_m: f64,
    /// Hand damping (N·s/m).
    pub damping_n_s_per_m: f64,
    /// Tremor amplitude (m).
    pub tremor_m: f64,
    /// Tremor frequencies, one per axis (Hz).
    pub tremor_hz: [f64; 3],
    /// Tremor phases, one per axis (rad).
    pub tremor_phase: [f64; 3],
}

impl Demonstration {
    /// Draws a demonstration from the operator's ranges with `seed`.
    pub fn draw(config: &OperatorConfig, world: &WorldConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pick = |r: [f64; 2]| {
            if r[1] > r[0] {
                rng.gen_range(r[0]..=r[1])
            } else {
                r[0]
            }
        };
        let hold_s = pick(config.hold_s);
        let jitter = config.start_jitter_m;
        let jx = pick([-jitter, jitter]);
        let jy = pick([-jitter, jitter]);
        let height = pick(config.start_height_m);
        let start = Vector3::new(
            world.ruler_pivot_m[0] + config.start_offset_m[0] + jx,
            world.ruler_pivot_m[1] + config.start_offset_m[1] + jy,
            world.paper_height_m + height,
        );
        Self {
            hold_s,
            start,
            approach_s: pick(config.approach_s),
            approach_speed_m_s: pick(config.approach_speed_m_s),
            speed_m_s: pick(config.speed_m_s),
            line_length_m: pick(config.line_length_m),
            press_down_n: pick(config.press_down_n),
            press_edge_n: pick(config.press_edge_n),
            stiffness_n_per_m: pick(config.stiffness_n_per_m),
            damping_n_s_per_m: config.damping_n_s_per_m,
            tremor_m: pick(config.tremor_m),
            tremor_hz: [pick([7.0, 12.0]), pick([7.0, 12.0]), pick([7.0, 12.0])],
            tremor_phase: [pick([0.0, TAU]), pick([0.0, TAU]), pick([0.0, TAU])],
        }
    }
}

/// Time constant of the hand's force regulation in step 3 (s).
const FORCE_REGULATION_S: f64 = 0.3;
/// Cut-off of what the hand feels (rad/s).
const FEEL_CUTOFF_RAD_S: f64 = 60.0;
/// Time the hand takes to reach its forward speed in step 2 (s).
const APPROACH_RAMP_S: f64 = 0.3;
/// How far forward the hand goes looking for the ruler before it stops (m).
const FORWARD_LIMIT_M: f64 = 0.05;
/// Distance over which it slows down before that limit (m).
const FORWARD_STOP_M: f64 = 0.005;
/// Time the hand takes to reach its sliding speed (s).
const SPEED_RAMP_S: f64 = 0.2;

/// The hand.
#[derive(Debug, Clone)]
pub struct Operator {
    demo: Demonstration,
    edge: Edge,
    paper_z: f64,
    contact_threshold_n: f64,
    phase: Phase,
    phase_start: f64,
    target: Vector3<f64>,
    target_velocity: Vector3<f64>,
    approach_to: Vector3<f64>,
    forward: f64,
    slide_origin: f64,
    slide_distance: f64,
    slide_speed: f64,
    edge_offset: f64,
    down_offset: f64,
    felt: Vector3<f64>,
}

impl Operator {
    /// A hand performing `demo` on `world`'s edge.
    pub fn new(demo: Demonstration, config: &OperatorConfig, world: &WorldConfig) -> Self {
        let edge = Edge::from_config(world);
        Self {
            demo,
            edge,
            paper_z: world.paper_height_m,
            contact_threshold_n: config.contact_threshold_n,
            phase: Phase::Hold,
            phase_start: 0.0,
            target: demo.start,
            target_velocity: Vector3::zeros(),
            approach_to: demo.start,
            forward: 0.0,
            slide_origin: 0.0,
            slide_distance: 0.0,
            slide_speed: 0.0,
            edge_offset: 0.0,
            down_offset: 0.0,
            felt: Vector3::zeros(),
        }
    }

    /// The demonstration being performed.
    pub fn demonstration(&self) -> &Demonstration {
        &self.demo
    }

    /// The current step.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Where the hand wants the stylus to be now (m).
    pub fn target(&self) -> Vector3<f64> {
        self.target
    }

    /// The force the hand applies to a stylus at `x` moving at `v` (N).
    pub fn hand_force(&self, x: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        (self.target - x) * self.demo.stiffness_n_per_m
            + (self.target_velocity - v) * self.demo.damping_n_s_per_m
    }

    /// Once per tick: feels the master at `x`, `v` and moves the target for time `t` (s).
    pub fn update(&mut self, t: f64, dt: f64, x: &Vector3<f64>, v: &Vector3<f64>) {
        let applied = self.hand_force(x, v);
        let a = (FEEL_CUTOFF_RAD_S * dt).min(1.0);
        self.felt += (applied - self.felt) * a;

        let demo = self.demo;
        let k = demo.stiffness_n_per_m;
        let old_target = self.target;
        let mut target: Vector3<f64>;
        match self.phase {
            Phase::Hold => {
                target = demo.start;
                if t >= demo.hold_s {
                    self.approach_to = Vector3::new(
                        demo.start.x,
                        demo.start.y,
                        self.paper_z - demo.press_down_n / k,
                    );
                    self.forward = 0.0;
                    self.enter(Phase::Approach, t);
                }
            }
            Phase::Approach => {
                let elapsed = t - self.phase_start;
                let tau = elapsed / demo.approach_s;
                let vertical = minimum_jerk(tau / 0.4);
                // Forward at the hand's speed, reached smoothly, until the edge is felt; a hand
                // that has gone `FORWARD_LIMIT_M` without feeling it slows down and stops.
                let ramp = minimum_jerk(elapsed / APPROACH_RAMP_S);
                let left = ((FORWARD_LIMIT_M - self.forward) / FORWARD_STOP_M).clamp(0.0, 1.0);
                self.forward += demo.approach_speed_m_s * ramp * left.sqrt() * dt;
                let from = demo.start;
                let to = self.approach_to;
                let frame = self.edge.locate([x.x, x.y]);
                let n = Vector3::new(frame.normal[0], frame.normal[1], 0.0);
                target = Vector3::new(
                    from.x + self.forward,
                    from.y,
                    from.z + (to.z - from.z) * vertical,
                );
                let felt_edge = self.felt.dot(&n);
                if tau > 0.5 && felt_edge >= self.contact_threshold_n {
                    self.slide_origin = frame.along;
                    self.slide_distance = 0.0;
                    self.slide_speed = 0.0;
                    let target_frame = self.edge.locate([target.x, target.y]);
                    self.edge_offset = target_frame.depth;
                    self.down_offset = self.paper_z - target.z;
                    self.enter(Phase::Slide, t);
                }
            }
            Phase::Slide | Phase::Done => {
                if self.phase == Phase::Slide {
                    self.slide_speed +=
                        (demo.speed_m_s - self.slide_speed) * (dt / SPEED_RAMP_S).min(1.0);
                    self.slide_distance += self.slide_speed * dt;
                    if self.slide_distance >= demo.line_length_m {
                        self.slide_distance = demo.line_length_m;
                        self.enter(Phase::Done, t);
                    }
                }
                let (p, frame) = self.edge.point_at(self.slide_origin + self.slide_distance);
                let n = Vector3::new(frame.normal[0], frame.normal[1], 0.0);
                let felt_edge = self.felt.dot(&n);
                let felt_down = -self.felt.z;
                let gain = dt / (FORCE_REGULATION_S * k);
                self.edge_offset =
                    (self.edge_offset + gain * (demo.press_edge_n - felt_edge)).clamp(-0.002, 0.01);
                self.down_offset =
                    (self.down_offset + gain * (demo.press_down_n - felt_down)).clamp(-0.002, 0.01);
                target = Vector3::new(
                    p[0] + n.x * self.edge_offset,
                    p[1] + n.y * self.edge_offset,
                    self.paper_z - self.down_offset,
                );
            }
        }
        target += self.tremor(t);
        self.target = target;
        self.target_velocity = if dt > 0.0 {
            (target - old_target) / dt
        } else {
            Vector3::zeros()
        };
    }

    fn enter(&mut self, phase: Phase, t: f64) {
        self.phase = phase;
        self.phase_start = t;
    }

    fn tremor(&self, t: f64) -> Vector3<f64> {
        let d = &self.demo;
        Vector3::from_fn(|i, _| {
            let scale = if i == 2 { 0.5 } else { 1.0 };
            scale * d.tremor_m * (TAU * d.tremor_hz[i] * t + d.tremor_phase[i]).sin()
        })
    }
}

/// Minimum-jerk profile from 0 to 1 over `tau` in [0, 1], clamped outside.
pub fn minimum_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_draw_different_repeatable_demonstrations() {
        let (o, w) = (OperatorConfig::default(), WorldConfig::default());
        let a = Demonstration::draw(&o, &w, 1);
        assert_eq!(a, Demonstration::draw(&o, &w, 1));
        let b = Demonstration::draw(&o, &w, 2);
        assert_ne!(a, b);
        assert!(a.hold_s >= o.hold_s[0] && a.hold_s <= o.hold_s[1]);
    }

    #[test]
    fn minimum_jerk_is_smooth_at_both_ends() {
        assert_eq!(minimum_jerk(-1.0), 0.0);
        assert_eq!(minimum_jerk(2.0), 1.0);
        assert!((minimum_jerk(0.5) - 0.5).abs() < 1e-12);
        assert!(minimum_jerk(0.01) < 1e-5);
    }

    #[test]
    fn the_hand_holds_then_approaches() {
        let (o, w) = (OperatorConfig::default(), WorldConfig::default());
        let demo = Demonstration::draw(&o, &w, 3);
        let mut hand = Operator::new(demo, &o, &w);
        let x = demo.start;
        hand.update(0.001, 0.001, &x, &Vector3::zeros());
        assert_eq!(hand.phase(), Phase::Hold);
        hand.update(demo.hold_s + 0.001, 0.001, &x, &Vector3::zeros());
        assert_eq!(hand.phase(), Phase::Approach);
        // Without any resistance felt, it never believes it has reached the ruler.
        let mut t = demo.hold_s;
        while t < demo.hold_s + 0.5 * demo.approach_s {
            t += 0.001;
            let target = hand.target();
            hand.update(t, 0.001, &target, &Vector3::zeros());
        }
        assert_eq!(hand.phase(), Phase::Approach);
        assert!(hand.target().z < w.paper_height_m);
    }

    #[test]
    fn the_approach_is_forward_whatever_the_inclination() {
        let o = OperatorConfig::default();
        let at = |deg: f64| {
            let w = WorldConfig {
                ruler_angle_deg: deg,
                ..WorldConfig::default()
            };
            let demo = Demonstration::draw(&o, &w, 4);
            let mut hand = Operator::new(demo, &o, &w);
            let mut t = 0.0;
            let mut targets = Vec::new();
            // The stylus follows the target exactly: nothing is felt, no edge is reached.
            while t < demo.hold_s + 0.8 {
                t += 0.001;
                let target = hand.target();
                hand.update(t, 0.001, &target, &Vector3::zeros());
                targets.push(hand.target());
            }
            assert_eq!(hand.phase(), Phase::Approach, "{deg} deg");
            (demo, targets)
        };
        let (demo, flat) = at(0.0);
        let (_, steep) = at(60.0);
        for (a, b) in flat.iter().zip(&steep) {
            assert!(
                (a - b).norm() < 1e-12,
                "same hand motion before the edge is felt"
            );
        }
        let last = flat.last().unwrap();
        let moved = last - demo.start;
        assert!(moved.x > 0.005, "forward by {:.1} mm", moved.x * 1e3);
        assert!(
            moved.y.abs() < 3.0 * demo.tremor_m,
            "no sideways move: {:.3} mm",
            moved.y * 1e3
        );
    }

    #[test]
    fn a_hand_that_never_feels_the_ruler_stops() {
        let (o, w) = (OperatorConfig::default(), WorldConfig::default());
        let demo = Demonstration::draw(&o, &w, 5);
        let mut hand = Operator::new(demo, &o, &w);
        let mut t = 0.0;
        while t < demo.hold_s + 10.0 {
            t += 0.001;
            let target = hand.target();
            hand.update(t, 0.001, &target, &Vector3::zeros());
        }
        let forward = hand.target().x - demo.start.x;
        assert!(
            forward <= FORWARD_LIMIT_M + 3.0 * demo.tremor_m && forward > FORWARD_LIMIT_M - 0.002,
            "stopped after {:.1} mm",
            forward * 1e3
        );
    }
}
