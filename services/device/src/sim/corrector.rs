//! The virtual corrector: the simulated operator's hand on the master during an assisted run
//! (`ControlMode::Assist`), doing what a person at the bench would: going along with the
//! policy's pull while it does the task, taking over, by force through the same master, when it
//! sees the pencil go wrong, and letting go once the pencil is back.
//!
//! It sees only what a person sees: the pencil's tip (the slave's), whether it marks the paper,
//! and the ruler. Never the policy. Its rules:
//!
//! - **Going along.** The hand follows the stylus with a soft grip: a spring of
//!   [`FOLLOW_STIFFNESS_N_PER_M`] to a point that trails the stylus by [`FOLLOW_LAG_S`], and a
//!   light damper, so it resists the pull by a few hundredths of a newton.
//! - **The line.** It has begun when the pencil first touches the edge (within
//!   [`TOUCH_M`]); it is done once the pencil has marked the paper along the edge over the
//!   demonstration's intended length from there (`operator.line_length_m`, drawn per seed).
//! - **Taking over**, once the line has begun, when the pencil
//!   1. leaves the edge by more than [`OFF_EDGE_M`] (before or after the line is done),
//!   2. lifts off the paper by more than [`LIFT_M`] before the line is done, or
//!   3. strays after the line: its tip more than [`STRAY_M`] from the edge's foot, height above
//!      the paper included, or
//!   4. overruns the line: drawn on along the edge more than [`OVERRUN_M`] past its intended
//!      end, or
//!   5. stalls before the line is done: the line drawn along the edge has not grown by
//!      [`STALL_PROGRESS_M`] for [`STALL_S`].
//! - **The correction.** The hand grips (its stiffness rises to the demonstration's
//!   `operator.stiffness_n_per_m` over [`GRIP_S`]) and moves the stylus, along a minimum-jerk
//!   path over [`CORRECTION_MOVE_S`], to the edge at the pencil's place along it (within the
//!   intended line), [`PRESS_EDGE_M`] into the edge and
//!   [`PRESS_DOWN_M`] under the paper, so that it presses as a demonstrating hand does.
//!   A stalled line the hand draws on itself: it slides the pencil along the edge, pressing, at
//!   the demonstration's speed (`operator.speed_m_s`) to the intended end.
//! - **Letting go** when the pencil has been back, on the paper and within [`BACK_M`] of that
//!   point, for [`BACK_FOR_S`] (a stalled line: once it is done), or after [`GIVE_UP_S`] (plus
//!   the time the rest of a stalled line takes) whatever happened: the grip softens over
//!   [`GRIP_S`] and the hand goes along again.

use crate::sim::edge::Edge;
use crate::sim::operator::{minimum_jerk, Demonstration};
use nalgebra::Vector3;
use shared::config::{OperatorConfig, WorldConfig};

/// Stiffness of the hand going along (N/m).
pub const FOLLOW_STIFFNESS_N_PER_M: f64 = 30.0;
/// Damping of the hand going along (N·s/m).
pub const FOLLOW_DAMPING_N_S_PER_M: f64 = 0.5;
/// Lag of the point the going-along hand trails the stylus with (s).
pub const FOLLOW_LAG_S: f64 = 0.05;
/// The pencil touches the edge within this (m).
pub const TOUCH_M: f64 = 0.001;
/// Farther than this from the edge is off it (m).
pub const OFF_EDGE_M: f64 = 0.002;
/// Higher than this above the paper is lifted (m).
pub const LIFT_M: f64 = 0.002;
/// After the line, the tip farther than this from the edge's foot (height included) is a
/// stray (m).
pub const STRAY_M: f64 = 0.003;
/// After the line, drawn on along the edge farther than this past its intended end is an
/// overrun (m).
pub const OVERRUN_M: f64 = 0.01;
/// Before the line is done, the line not grown by this ... (m)
pub const STALL_PROGRESS_M: f64 = 0.001;
/// ... for this long is a stall (s).
pub const STALL_S: f64 = 1.0;
/// Time over which the grip tightens or softens (s).
pub const GRIP_S: f64 = 0.2;
/// Time of the corrective move (s).
pub const CORRECTION_MOVE_S: f64 = 0.5;
/// How far into the edge the correcting hand aims (m).
pub const PRESS_EDGE_M: f64 = 0.001;
/// How far under the paper the correcting hand aims (m).
pub const PRESS_DOWN_M: f64 = 0.0015;
/// Back: within this of the correction's point (m)...
pub const BACK_M: f64 = 0.001;
/// ... for this long (s).
pub const BACK_FOR_S: f64 = 0.15;
/// A correction ends after this whatever happened (s).
pub const GIVE_UP_S: f64 = 2.0;

/// Why the corrector took over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// The pencil left the edge.
    OffEdge,
    /// The pencil lifted off the paper during the line.
    Lifted,
    /// The pencil strayed after the line.
    Strayed,
    /// The pencil ran on along the edge past the line's end.
    Overran,
    /// The line stopped growing before it was done.
    Stalled,
}

impl Reason {
    /// A short lower-case name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Reason::OffEdge => "off the edge",
            Reason::Lifted => "lifted",
            Reason::Strayed => "strayed",
            Reason::Overran => "overran",
            Reason::Stalled => "stopped short",
        }
    }
}

/// One takeover: when it began and ended (s of simulated time) and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    /// When the hand took over (s).
    pub start_s: f64,
    /// When it let go (s); none while it holds.
    pub end_s: Option<f64>,
    /// Why.
    pub reason: Reason,
}

/// What the hand sees of the slave's pencil at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pencil {
    /// The pencil's tip (m).
    pub tip: Vector3<f64>,
    /// Whether it marks the paper.
    pub marking: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Following,
    Correcting {
        since: f64,
        from: Vector3<f64>,
        to: Vector3<f64>,
        back_since: Option<f64>,
        /// A stalled line: the hand draws it on from this point along the edge.
        slide_from: Option<f64>,
    },
}

/// The hand of an assisted run.
#[derive(Debug, Clone)]
pub struct Corrector {
    edge: Edge,
    paper_z: f64,
    line_length_m: f64,
    speed_m_s: f64,
    grip_n_per_m: f64,
    grip_damping: f64,
    /// Where the hand wants the stylus (m) and its velocity (m/s).
    target: Vector3<f64>,
    target_velocity: Vector3<f64>,
    /// Stiffness and damping now.
    stiffness: f64,
    damping: f64,
    /// The point the going-along hand trails the stylus with.
    trail: Option<Vector3<f64>>,
    state: State,
    /// The line: where along the edge it began, the farthest marked along it.
    line_start: Option<f64>,
    line_far: f64,
    /// Where the line ended once done.
    line_end: Option<Vector3<f64>>,
    /// When the line last grew by `STALL_PROGRESS_M`, and how far it was then.
    advanced: (f64, f64),
    corrections: Vec<Correction>,
}

impl Corrector {
    /// A hand on `world`'s edge whose intended line and grip are those of the demonstration
    /// `seed` draws from `config`.
    pub fn new(config: &OperatorConfig, world: &WorldConfig, seed: u64) -> Self {
        let demo = Demonstration::draw(config, world, seed);
        Self {
            edge: Edge::from_config(world),
            paper_z: world.paper_height_m,
            line_length_m: demo.line_length_m,
            speed_m_s: demo.speed_m_s,
            grip_n_per_m: demo.stiffness_n_per_m,
            grip_damping: demo.damping_n_s_per_m,
            target: Vector3::zeros(),
            target_velocity: Vector3::zeros(),
            stiffness: FOLLOW_STIFFNESS_N_PER_M,
            damping: FOLLOW_DAMPING_N_S_PER_M,
            trail: None,
            state: State::Following,
            line_start: None,
            line_far: 0.0,
            line_end: None,
            advanced: (0.0, 0.0),
            corrections: Vec::new(),
        }
    }

    /// The takeovers so far.
    pub fn corrections(&self) -> &[Correction] {
        &self.corrections
    }

    /// Whether the hand is correcting now.
    pub fn correcting(&self) -> bool {
        matches!(self.state, State::Correcting { .. })
    }

    /// Whether the line is done (drawn over the intended length).
    pub fn line_done(&self) -> bool {
        self.line_end.is_some()
    }

    /// The force the hand applies to a stylus at `x` moving at `v` (N).
    pub fn hand_force(&self, x: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        (self.target - x) * self.stiffness + (self.target_velocity - v) * self.damping
    }

    /// Once per tick at time `t` (s): sees `pencil`, finds the stylus at `x`, and decides.
    pub fn update(&mut self, t: f64, dt: f64, pencil: &Pencil, x: &Vector3<f64>) {
        self.watch_line(t, pencil);
        if self.trail.is_none() {
            // The first tick: the hand takes the stylus where it is, at rest.
            self.target = *x;
        }
        let old_target = self.target;
        let trail = self.trail.get_or_insert(*x);
        *trail += (x - *trail) * (dt / FOLLOW_LAG_S).min(1.0);
        let trail = *trail;
        match self.state {
            State::Following => {
                // (Nothing is wrong before the line began.)
                if let (Some(reason), Some(start)) = (self.wrong(t, pencil), self.line_start) {
                    let to = self.correction_point(start, pencil);
                    let slide_from = (reason == Reason::Stalled)
                        .then(|| self.edge.locate([pencil.tip.x, pencil.tip.y]).along);
                    self.state = State::Correcting {
                        since: t,
                        from: trail,
                        to,
                        back_since: None,
                        slide_from,
                    };
                    self.corrections.push(Correction {
                        start_s: t,
                        end_s: None,
                        reason,
                    });
                }
                self.target = trail;
            }
            State::Correcting {
                since,
                from,
                to,
                back_since,
                slide_from,
            } => {
                let s = minimum_jerk((t - since) / CORRECTION_MOVE_S);
                let aim_at = match (slide_from, self.line_start) {
                    // A stalled line: on along the edge at the demonstration's speed, to its end.
                    (Some(along), Some(start)) => {
                        let ramp = minimum_jerk((t - since) / CORRECTION_MOVE_S);
                        let reached = (along + self.speed_m_s * (t - since) * ramp)
                            .min(start + self.line_length_m);
                        self.pressed_at(reached)
                    }
                    _ => to,
                };
                self.target = from + (aim_at - from) * s;
                // Back: the pencil at the correction's point (the press offsets aside) and on
                // the paper; a stalled line once it is done.
                let aim = self.resting_point(&to);
                let back = match slide_from {
                    Some(_) => self.line_done(),
                    None => pencil.marking && (pencil.tip - aim).norm() <= BACK_M,
                };
                let back_since = match (back, back_since) {
                    (true, None) => Some(t),
                    (true, b) => b,
                    (false, _) => None,
                };
                let give_up = GIVE_UP_S
                    + slide_from.map_or(0.0, |_| self.line_length_m / self.speed_m_s.max(1e-3));
                let released =
                    back_since.is_some_and(|b| t - b >= BACK_FOR_S) || t - since >= give_up;
                if released {
                    self.state = State::Following;
                    // The going-along hand starts from where the correcting one aimed.
                    self.trail = Some(self.target);
                    if let Some(c) = self.corrections.last_mut() {
                        c.end_s = Some(t);
                    }
                } else {
                    self.state = State::Correcting {
                        since,
                        from,
                        to,
                        back_since,
                        slide_from,
                    };
                }
            }
        }
        // The grip tightens while correcting and softens after, over `GRIP_S`.
        let (k, b) = if self.correcting() {
            (self.grip_n_per_m, self.grip_damping)
        } else {
            (FOLLOW_STIFFNESS_N_PER_M, FOLLOW_DAMPING_N_S_PER_M)
        };
        let a = (dt / GRIP_S).min(1.0);
        self.stiffness += (k - self.stiffness) * a;
        self.damping += (b - self.damping) * a;
        self.target_velocity = if dt > 0.0 {
            (self.target - old_target) / dt
        } else {
            Vector3::zeros()
        };
    }

    /// Follows the line: its start, its farthest mark, its end, when it last grew.
    fn watch_line(&mut self, t: f64, pencil: &Pencil) {
        let frame = self.edge.locate([pencil.tip.x, pencil.tip.y]);
        let near = self.edge.distance([pencil.tip.x, pencil.tip.y]) <= TOUCH_M;
        if self.line_start.is_none() && near {
            self.line_start = Some(frame.along);
            self.line_far = frame.along;
            self.advanced = (t, frame.along);
        }
        if let Some(start) = self.line_start {
            if near && pencil.marking {
                // The line runs in the edge's drawing direction (+along).
                self.line_far = self.line_far.max(frame.along);
            }
            if self.line_far >= self.advanced.1 + STALL_PROGRESS_M {
                self.advanced = (t, self.line_far);
            }
            if self.line_end.is_none() && self.line_far - start >= self.line_length_m {
                let (p, _) = self.edge.point_at(self.line_far);
                self.line_end = Some(Vector3::new(p[0], p[1], self.paper_z));
            }
        }
    }

    /// What is wrong with the pencil at `t`, if anything (none before the line began).
    fn wrong(&self, t: f64, pencil: &Pencil) -> Option<Reason> {
        let start = self.line_start?;
        let off = self.edge.distance([pencil.tip.x, pencil.tip.y]);
        let height = pencil.tip.z - self.paper_z;
        let along = self.edge.locate([pencil.tip.x, pencil.tip.y]).along;
        match self.line_end {
            Some(_) if off.hypot(height.max(0.0)) > STRAY_M => Some(Reason::Strayed),
            Some(_) if along > start + self.line_length_m + OVERRUN_M => Some(Reason::Overran),
            _ if off > OFF_EDGE_M => Some(Reason::OffEdge),
            None if height > LIFT_M => Some(Reason::Lifted),
            None if t - self.advanced.0 > STALL_S => Some(Reason::Stalled),
            _ => None,
        }
    }

    /// Where the correcting hand aims: the edge at the pencil's place along it, kept within the
    /// intended line from `start`; pressed into the edge and the paper.
    fn correction_point(&self, start: f64, pencil: &Pencil) -> Vector3<f64> {
        let along = self
            .edge
            .locate([pencil.tip.x, pencil.tip.y])
            .along
            .clamp(start, start + self.line_length_m);
        self.pressed_at(along)
    }

    /// The edge point at `along`, pressed into the edge and the paper as a correcting hand
    /// aims.
    fn pressed_at(&self, along: f64) -> Vector3<f64> {
        let (p, frame) = self.edge.point_at(along);
        Vector3::new(
            p[0] + frame.normal[0] * PRESS_EDGE_M,
            p[1] + frame.normal[1] * PRESS_EDGE_M,
            self.paper_z - PRESS_DOWN_M,
        )
    }

    /// The pencil's resting place for a hand aiming at `aim`: on the edge's face and the paper
    /// (the press offsets undone).
    fn resting_point(&self, aim: &Vector3<f64>) -> Vector3<f64> {
        let frame = self.edge.locate([aim.x, aim.y]);
        Vector3::new(
            aim.x - frame.normal[0] * PRESS_EDGE_M,
            aim.y - frame.normal[1] * PRESS_EDGE_M,
            self.paper_z,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> WorldConfig {
        WorldConfig::default()
    }

    /// The edge point `along` it, on the paper, `out` outside it and `up` above the paper.
    fn at(along: f64, out: f64, up: f64) -> Vector3<f64> {
        let w = world();
        let edge = Edge::from_config(&w);
        let (p, f) = edge.point_at(along);
        Vector3::new(
            p[0] - f.normal[0] * out,
            p[1] - f.normal[1] * out,
            w.paper_height_m + up,
        )
    }

    /// Runs the hand 1 ms a tick with the stylus and the pencil both at `tip(t)`.
    fn run(c: &mut Corrector, from: f64, to: f64, tip: impl Fn(f64) -> (Vector3<f64>, bool)) {
        let dt = 0.001;
        let mut t = from;
        while t < to {
            let (x, marking) = tip(t);
            c.update(t, dt, &Pencil { tip: x, marking }, &x);
            t += dt;
        }
    }

    #[test]
    fn it_goes_along_softly_until_the_pencil_leaves_the_edge() {
        let mut c = Corrector::new(&OperatorConfig::default(), &world(), 1);
        // Before the line: wherever the pencil is, nothing is wrong.
        run(&mut c, 0.0, 1.0, |_| (at(0.0, 0.02, 0.01), false));
        assert!(c.corrections().is_empty());
        // The line: along the edge at 15 mm/s for 1 s.
        run(&mut c, 1.0, 2.0, |t| {
            (at(0.015 * (t - 1.0), 0.0, 0.0), true)
        });
        assert!(c.corrections().is_empty() && !c.line_done());
        // Going along, the hand's force on a stylus moving with its trail is small.
        let x = at(0.015, 0.0, 0.0);
        assert!(c.hand_force(&x, &Vector3::zeros()).norm() < 0.1);
        // 3 mm off the edge: it takes over.
        run(&mut c, 2.0, 2.01, |_| (at(0.015, 0.003, 0.0), true));
        assert!(c.correcting());
        assert_eq!(c.corrections()[0].reason, Reason::OffEdge);
        // It grips and pulls the stylus back towards the edge and the paper.
        run(&mut c, 2.01, 2.3, |_| (at(0.015, 0.003, 0.0), true));
        let f = c.hand_force(&at(0.015, 0.003, 0.0), &Vector3::zeros());
        assert!(f.norm() > 0.8, "a firm grip: {f:?}");
        // Back on the edge and the paper for 150 ms: it lets go.
        run(&mut c, 2.3, 2.6, |_| (at(0.015, 0.0, 0.0), true));
        assert!(!c.correcting());
        let done = c.corrections()[0];
        assert!(
            done.end_s.is_some_and(|e| (2.44..2.5).contains(&e)),
            "{done:?}"
        );
    }

    #[test]
    fn it_corrects_a_lift_during_the_line_and_a_stray_after_it() {
        let mut c = Corrector::new(&OperatorConfig::default(), &world(), 1);
        run(&mut c, 0.0, 1.0, |t| (at(0.01 * t, 0.0, 0.0), true));
        // Lifted 3 mm, on the edge.
        run(&mut c, 1.0, 1.01, |_| (at(0.01, 0.0, 0.003), false));
        assert_eq!(c.corrections()[0].reason, Reason::Lifted);
        run(&mut c, 1.01, 1.5, |_| (at(0.01, 0.0, 0.0), true));
        assert!(!c.correcting());
        // The rest of the line, to just past the demonstration's intended length.
        let length = Demonstration::draw(&OperatorConfig::default(), &world(), 1).line_length_m;
        let stop = length + 0.0005;
        run(&mut c, 1.5, 7.0, |t| {
            (at((0.01 + 0.015 * (t - 1.5)).min(stop), 0.0, 0.0), true)
        });
        assert!(c.line_done());
        assert!(!c.correcting());
        let n = c.corrections().len();
        // Drawing on along the edge a little is no stray; 10 mm past the end is an overrun,
        // brought back to the end.
        run(&mut c, 6.8, 7.0, |t| {
            (at(stop + 0.01 * (t - 6.8), 0.0, 0.0), true)
        });
        assert_eq!(c.corrections().len(), n);
        run(&mut c, 7.0, 7.5, |t| {
            (at(stop + 0.002 + 0.03 * (t - 7.0), 0.0, 0.0), true)
        });
        assert_eq!(c.corrections()[n].reason, Reason::Overran);
        run(&mut c, 7.5, 9.0, |_| (at(length, 0.0, 0.0), true));
        assert!(!c.correcting());
        let n = c.corrections().len();
        // After the line, 5 mm up: a stray.
        let end = at(0.02, 0.0, 0.0);
        run(&mut c, 9.0, 9.01, |_| (at(0.02, 0.0, 0.005), false));
        assert_eq!(c.corrections()[n].reason, Reason::Strayed);
        // The correction aims back down onto the edge, where the pencil is along it.
        run(&mut c, 9.01, 9.5, |_| (at(0.02, 0.0, 0.005), false));
        let f = c.hand_force(&at(0.02, 0.0, 0.005), &Vector3::zeros());
        let towards = (end - at(0.02, 0.0, 0.005)).normalize();
        assert!(f.normalize().dot(&towards) > 0.9, "{f:?}");
    }

    #[test]
    fn a_stalled_line_is_drawn_on_to_its_end() {
        let mut c = Corrector::new(&OperatorConfig::default(), &world(), 3);
        let length = Demonstration::draw(&OperatorConfig::default(), &world(), 3).line_length_m;
        // 10 mm of line, then the pencil stops on the edge.
        run(&mut c, 0.0, 1.0, |t| (at(0.01 * t, 0.0, 0.0), true));
        run(&mut c, 1.0, 1.9, |_| (at(0.01, 0.0, 0.0), true));
        assert!(
            c.corrections().is_empty(),
            "not yet a second without progress"
        );
        run(&mut c, 1.9, 2.1, |_| (at(0.01, 0.0, 0.0), true));
        assert_eq!(c.corrections()[0].reason, Reason::Stalled);
        // The hand aims on along the edge: its force on a stylus left at 10 mm points along.
        run(&mut c, 2.1, 3.0, |_| (at(0.01, 0.0, 0.0), true));
        let f = c.hand_force(&at(0.01, 0.0, 0.0), &Vector3::zeros());
        let along = (at(0.02, 0.0, 0.0) - at(0.01, 0.0, 0.0)).normalize();
        assert!(f.dot(&along) > 0.5, "{f:?}");
        // The pencil follows it to the end: the line done, it lets go.
        let t0 = 3.0;
        run(&mut c, t0, t0 + 5.0, |t| {
            (
                at((0.01 + 0.015 * (t - t0)).min(length + 0.0005), 0.0, 0.0),
                true,
            )
        });
        assert!(c.line_done());
        assert!(!c.correcting());
        assert!(c.corrections()[0].end_s.is_some());
    }

    #[test]
    fn it_gives_up_a_correction_after_its_time() {
        let mut c = Corrector::new(&OperatorConfig::default(), &world(), 2);
        run(&mut c, 0.0, 0.5, |t| (at(0.01 * t, 0.0, 0.0), true));
        run(&mut c, 0.5, 3.0, |_| (at(0.005, 0.01, 0.0), true));
        let first = c.corrections()[0];
        assert!(first
            .end_s
            .is_some_and(|e| (e - first.start_s - GIVE_UP_S).abs() < 0.002));
    }
}
