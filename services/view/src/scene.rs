//! The 3D scene the viewer draws, as Foxglove `SceneUpdate`s and frame transforms: both arms
//! from the forward kinematics of their joint angles, the paper, the ruler at its inclination
//! or the protractor, the pencil trace so far, and the force at the slave's tip as arrows (the
//! reaction force observer's estimate, and the simulator's true contact force when there is
//! one). A pure builder: frames in, messages out, no clock and no I/O.
//!
//! Frames: `world`; `slave_base` at its origin (the simulator's base frame: x forward, y left,
//! z up, origin at the shoulder); `master_base` at `view.master_offset_m`; `slave_tip` and
//! `master_tip` at the gimbal points.

use foxglove::messages::{
    line_primitive, ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform,
    FrameTransforms, LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
    SpherePrimitive, Timestamp, Vector3,
};
use nalgebra::{Matrix3, UnitQuaternion, Vector3 as V3};
use shared::config::{EdgeKind, KinematicsConfig, ViewConfig, WorldConfig};
use shared::kinematics;
use shared::units::Joint3;

/// The slave's base frame (the simulator's base frame).
pub const SLAVE_FRAME: &str = "slave_base";
/// The master's base frame.
pub const MASTER_FRAME: &str = "master_base";
/// The root frame.
pub const WORLD_FRAME: &str = "world";

/// Points of an arm: shoulder, elbow, gimbal (the pencil tip on the slave), in its base frame
/// (m).
pub fn arm_points(links: [f64; 2], q: &Joint3) -> [[f64; 3]; 3] {
    let (s1, c1) = q[0].sin_cos();
    let elbow_reach = links[0] * q[1].cos();
    let elbow = [elbow_reach * c1, elbow_reach * s1, links[0] * q[1].sin()];
    [[0.0; 3], elbow, kinematics::tip(links, q)]
}

/// The Jacobian of the tip position with respect to the joint angles (m/rad), by central
/// differences of [`kinematics::tip`] (the one forward kinematics of the runtime).
pub fn tip_jacobian(links: [f64; 2], q: &Joint3) -> Matrix3<f64> {
    const H: f64 = 1e-6;
    let mut j = Matrix3::zeros();
    for k in 0..3 {
        let (mut a, mut b) = (*q, *q);
        a[k] += H;
        b[k] -= H;
        let (pa, pb) = (kinematics::tip(links, &a), kinematics::tip(links, &b));
        for r in 0..3 {
            j[(r, k)] = (pa[r] - pb[r]) / (2.0 * H);
        }
    }
    j
}

/// The force at the tip (N) that explains the joint torques `torque` (N·m), `torque = Jᵀ f`;
/// `None` near a singular pose.
pub fn tip_force(links: [f64; 2], q: &Joint3, torque: &Joint3) -> Option<[f64; 3]> {
    let jt = tip_jacobian(links, q).transpose();
    if jt.determinant().abs() < 1e-6 {
        return None;
    }
    let f = jt.try_inverse()? * V3::new(torque[0], torque[1], torque[2]);
    f.iter().all(|x| x.is_finite()).then(|| [f.x, f.y, f.z])
}

/// What the scene shows of one moment; `None` where nothing has been received yet.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Moment {
    /// Master joint angles (rad).
    pub master_angle: Option<Joint3>,
    /// Slave joint angles (rad).
    pub slave_angle: Option<Joint3>,
    /// The reaction torque observer's estimate on the slave (N·m).
    pub slave_reaction_torque: Option<Joint3>,
    /// The simulator's force of the world on the pencil tip (N).
    pub true_contact_force: Option<[f64; 3]>,
}

fn v3(p: [f64; 3]) -> Vector3 {
    Vector3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn p3(p: [f64; 3]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn pose(position: [f64; 3], yaw: f64) -> Option<Pose> {
    let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    Some(Pose {
        position: Some(v3(position)),
        orientation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    })
}

/// A pose at `at` whose x axis points along `dir` (an arrow's pose).
fn pointing(at: [f64; 3], dir: V3<f64>) -> Option<Pose> {
    let q = UnitQuaternion::rotation_between(&V3::x(), &dir)
        .unwrap_or_else(|| UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::PI));
    Some(Pose {
        position: Some(v3(at)),
        orientation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    })
}

/// A line through `points` in its entity's frame; `thickness` in metres, or in pixels when
/// `scale_invariant`.
fn line_strip(
    points: &[[f64; 3]],
    thickness: f64,
    scale_invariant: bool,
    color: Option<Color>,
) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineStrip as i32,
        pose: pose([0.0; 3], 0.0),
        thickness,
        scale_invariant,
        points: points.iter().copied().map(p3).collect(),
        color,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

/// A stamp in Foxglove's form.
pub fn timestamp(ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (ns / 1_000_000_000) as u32,
        (ns % 1_000_000_000) as u32,
    ))
}

fn entity(id: &str, frame: &str, ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: timestamp(ns),
        frame_id: frame.into(),
        id: id.into(),
        frame_locked: true,
        ..SceneEntity::default()
    }
}

/// The pencil's trace: strips of points on the paper, a new strip where the pencil lifts,
/// thinned to one point per `spacing`, at most `capacity` points (the oldest go first).
#[derive(Debug, Clone)]
pub struct Trace {
    strips: std::collections::VecDeque<Vec<[f64; 3]>>,
    points: usize,
    capacity: usize,
    spacing: f64,
    lifted: bool,
}

impl Trace {
    /// An empty trace.
    pub fn new(capacity: usize, spacing: f64) -> Self {
        Self {
            strips: Default::default(),
            points: 0,
            capacity: capacity.max(2),
            spacing,
            lifted: true,
        }
    }

    /// The pencil at `tip`, marking the paper or not.
    pub fn add(&mut self, tip: [f64; 3], marking: bool) {
        if !marking {
            self.lifted = true;
            return;
        }
        if self.lifted || self.strips.is_empty() {
            self.strips.push_back(Vec::new());
            self.lifted = false;
        }
        let strip = self.strips.back_mut().expect("a strip was pushed");
        if let Some(last) = strip.last() {
            let d = (0..3)
                .map(|i| (tip[i] - last[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            if d < self.spacing {
                return;
            }
        }
        strip.push(tip);
        self.points += 1;
        while self.points > self.capacity {
            let first = self.strips.front_mut().expect("points are in strips");
            first.remove(0);
            self.points -= 1;
            if first.is_empty() {
                self.strips.pop_front();
            }
        }
    }

    /// Points kept.
    pub fn len(&self) -> usize {
        self.points
    }

    /// Whether nothing has been drawn.
    pub fn is_empty(&self) -> bool {
        self.points == 0
    }

    /// The strips, oldest first.
    pub fn strips(&self) -> impl Iterator<Item = &[[f64; 3]]> {
        self.strips.iter().map(|s| s.as_slice())
    }

    /// Forgets the trace (a new run).
    pub fn clear(&mut self) {
        self.strips.clear();
        self.points = 0;
        self.lifted = true;
    }
}

/// Builds the scene's messages.
#[derive(Debug, Clone)]
pub struct SceneBuilder {
    links: [f64; 2],
    world: WorldConfig,
    master_offset: [f64; 3],
    force_scale: f64,
    /// The pencil trace.
    pub trace: Trace,
}

const SLAVE_COLOR: (f64, f64, f64) = (0.2, 0.45, 0.85);
const MASTER_COLOR: (f64, f64, f64) = (0.85, 0.5, 0.15);

impl SceneBuilder {
    /// The scene of the simulated lab `kinematics` and `world` describe, drawn as `view` says.
    pub fn new(kinematics: &KinematicsConfig, world: &WorldConfig, view: &ViewConfig) -> Self {
        Self {
            links: [kinematics.upper_arm_m, kinematics.forearm_m],
            world: world.clone(),
            master_offset: view.master_offset_m,
            force_scale: view.force_arrow_m_per_n,
            trace: Trace::new(view.trace_points, view.trace_spacing_m),
        }
    }

    /// The link lengths (m).
    pub fn links(&self) -> [f64; 2] {
        self.links
    }

    /// The frame transforms at `ns`: both bases in the world, both tips in their bases.
    pub fn transforms(&self, arms: &Moment, ns: u64) -> FrameTransforms {
        let tf = |parent: &str, child: &str, t: [f64; 3]| FrameTransform {
            timestamp: timestamp(ns),
            parent_frame_id: parent.into(),
            child_frame_id: child.into(),
            translation: Some(v3(t)),
            rotation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        };
        let mut transforms = vec![
            tf(WORLD_FRAME, SLAVE_FRAME, [0.0; 3]),
            tf(WORLD_FRAME, MASTER_FRAME, self.master_offset),
        ];
        if let Some(q) = arms.slave_angle {
            transforms.push(tf(
                SLAVE_FRAME,
                "slave_tip",
                kinematics::tip(self.links, &q),
            ));
        }
        if let Some(q) = arms.master_angle {
            transforms.push(tf(
                MASTER_FRAME,
                "master_tip",
                kinematics::tip(self.links, &q),
            ));
        }
        FrameTransforms { transforms }
    }

    /// The parts that do not move: the pedestal's paper, the ruler or protractor, both bases.
    pub fn fixed(&self, ns: u64) -> SceneUpdate {
        let w = &self.world;
        // Each arm's base: a short cylinder under the shoulder.
        let base = |id: &str, frame: &str, c: (f64, f64, f64)| {
            let mut e = entity(id, frame, ns);
            e.cylinders.push(CylinderPrimitive {
                pose: pose([0.0, 0.0, -0.03], 0.0),
                size: Some(v3([0.05, 0.05, 0.06])),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: color(c.0, c.1, c.2, 0.6),
            });
            e
        };
        let mut entities = vec![
            base("lab/slave_base", SLAVE_FRAME, SLAVE_COLOR),
            base("lab/master_base", MASTER_FRAME, MASTER_COLOR),
        ];
        if w.pedestal {
            let mut paper = entity("lab/paper", SLAVE_FRAME, ns);
            let center = match w.edge {
                EdgeKind::Ruler => w.ruler_pivot_m,
                EdgeKind::Protractor => w.protractor_center_m,
            };
            // An A4 sheet centred on the edge, its surface at the paper height.
            paper.cubes.push(CubePrimitive {
                pose: pose([center[0], center[1], w.paper_height_m - 0.0005], 0.0),
                size: Some(v3([0.21, 0.297, 0.001])),
                color: color(0.97, 0.97, 0.94, 1.0),
            });
            entities.push(paper);
            let mut edge = entity("lab/edge", SLAVE_FRAME, ns);
            let z = w.paper_height_m + w.edge_height_m / 2.0;
            match w.edge {
                EdgeKind::Ruler => {
                    let a = w.ruler_angle_deg.to_radians();
                    let tangent = [a.sin(), -a.cos()];
                    let normal = [a.cos(), a.sin()];
                    let mid = (w.ruler_extent_m[0] + w.ruler_extent_m[1]) / 2.0;
                    let half = w.ruler_width_m / 2.0;
                    let c = [
                        w.ruler_pivot_m[0] + mid * tangent[0] + half * normal[0],
                        w.ruler_pivot_m[1] + mid * tangent[1] + half * normal[1],
                        z,
                    ];
                    edge.cubes.push(CubePrimitive {
                        pose: pose(c, tangent[1].atan2(tangent[0])),
                        size: Some(v3([
                            w.ruler_extent_m[1] - w.ruler_extent_m[0],
                            w.ruler_width_m,
                            w.edge_height_m,
                        ])),
                        color: color(0.75, 0.8, 0.85, 0.9),
                    });
                }
                EdgeKind::Protractor => {
                    let r = w.protractor_radius_m;
                    let c = w.protractor_center_m;
                    edge.cylinders.push(CylinderPrimitive {
                        pose: pose([c[0], c[1], z], 0.0),
                        size: Some(v3([2.0 * r, 2.0 * r, w.edge_height_m])),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: color(0.75, 0.8, 0.85, 0.9),
                    });
                }
            }
            entities.push(edge);
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    fn arm(&self, id: &str, frame: &str, q: &Joint3, c: (f64, f64, f64), ns: u64) -> SceneEntity {
        let points = arm_points(self.links, q);
        let mut e = entity(id, frame, ns);
        e.lines
            .push(line_strip(&points, 0.012, false, color(c.0, c.1, c.2, 1.0)));
        for (i, p) in points.iter().enumerate() {
            let d = if i == 2 { 0.008 } else { 0.02 };
            e.spheres.push(SpherePrimitive {
                pose: pose(*p, 0.0),
                size: Some(v3([d, d, d])),
                color: if i == 2 {
                    color(0.1, 0.1, 0.1, 1.0)
                } else {
                    color(c.0 * 0.7, c.1 * 0.7, c.2 * 0.7, 1.0)
                },
            });
        }
        e
    }

    fn arrow(&self, at: [f64; 3], force: [f64; 3], c: Option<Color>) -> Option<ArrowPrimitive> {
        let f = V3::new(force[0], force[1], force[2]);
        let length = f.norm() * self.force_scale;
        (length > 1e-4).then(|| ArrowPrimitive {
            pose: pointing(at, f),
            shaft_length: length * 0.8,
            shaft_diameter: 0.003,
            head_length: length * 0.2,
            head_diameter: 0.008,
            color: c,
        })
    }

    /// The parts that move at `ns`: both arms, the force arrows, the trace.
    pub fn moving(&self, arms: &Moment, ns: u64) -> SceneUpdate {
        let mut entities = Vec::new();
        if let Some(q) = arms.slave_angle {
            entities.push(self.arm("arm/slave", SLAVE_FRAME, &q, SLAVE_COLOR, ns));
            let tip = kinematics::tip(self.links, &q);
            let mut forces = entity("force/slave", SLAVE_FRAME, ns);
            let estimate = arms
                .slave_reaction_torque
                .and_then(|t| tip_force(self.links, &q, &t));
            forces
                .arrows
                .extend(estimate.and_then(|f| self.arrow(tip, f, color(0.9, 0.1, 0.1, 1.0))));
            forces.arrows.extend(
                arms.true_contact_force
                    .and_then(|f| self.arrow(tip, f, color(0.1, 0.7, 0.2, 0.6))),
            );
            entities.push(forces);
        }
        if let Some(q) = arms.master_angle {
            entities.push(self.arm("arm/master", MASTER_FRAME, &q, MASTER_COLOR, ns));
        }
        let mut trace = entity("trace", SLAVE_FRAME, ns);
        for strip in self.trace.strips().filter(|s| s.len() >= 2) {
            trace
                .lines
                .push(line_strip(strip, 2.0, true, color(0.1, 0.1, 0.1, 1.0)));
        }
        entities.push(trace);
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn builder() -> SceneBuilder {
        let c = shared::Config::default();
        SceneBuilder::new(&c.simulator.kinematics, &c.simulator.world, &c.view)
    }

    fn position(p: &Option<Pose>) -> [f64; 3] {
        let v = p.as_ref().unwrap().position.as_ref().unwrap();
        [v.x, v.y, v.z]
    }

    #[test]
    fn the_drawn_tip_is_the_forward_kinematics_within_a_tenth_of_a_millimetre() {
        let b = builder();
        let q = [0.3, 0.4, -0.2];
        let arms = Moment {
            slave_angle: Some(q),
            master_angle: Some([-0.1, 0.2, 0.5]),
            ..Moment::default()
        };
        let expected = kinematics::tip(b.links(), &q);
        let update = b.moving(&arms, 5);
        let slave = update
            .entities
            .iter()
            .find(|e| e.id == "arm/slave")
            .unwrap();
        assert_eq!(slave.frame_id, SLAVE_FRAME);
        let line = slave.lines[0].points.last().unwrap();
        let tip_sphere = position(&slave.spheres[2].pose);
        for drawn in [[line.x, line.y, line.z], tip_sphere] {
            for i in 0..3 {
                assert!(
                    (drawn[i] - expected[i]).abs() < 1e-4,
                    "{drawn:?} vs {expected:?}"
                );
            }
        }
        // The elbow is one upper arm from the shoulder, the tip one forearm from the elbow.
        let p = arm_points(b.links(), &q);
        let dist =
            |a: [f64; 3], b: [f64; 3]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
        assert!((dist(p[0], p[1]) - b.links()[0]).abs() < 1e-12);
        assert!((dist(p[1], p[2]) - b.links()[1]).abs() < 1e-12);
        // The tip frame transform is the same point.
        let tf = b.transforms(&arms, 5);
        let t = tf
            .transforms
            .iter()
            .find(|t| t.child_frame_id == "slave_tip")
            .unwrap();
        let t = t.translation.as_ref().unwrap();
        assert!((t.x - expected[0]).abs() < 1e-4 && (t.z - expected[2]).abs() < 1e-4);
    }

    #[test]
    fn the_force_arrow_is_the_force_that_explains_the_reaction_torque() {
        let b = builder();
        let q = [0.2, 0.3, 0.1];
        let force = [0.5, -0.3, -2.0];
        let j = tip_jacobian(b.links(), &q);
        let tau = j.transpose() * V3::new(force[0], force[1], force[2]);
        let back = tip_force(b.links(), &q, &[tau.x, tau.y, tau.z]).unwrap();
        for i in 0..3 {
            assert!((back[i] - force[i]).abs() < 1e-6, "{back:?}");
        }
        let arms = Moment {
            slave_angle: Some(q),
            slave_reaction_torque: Some([tau.x, tau.y, tau.z]),
            ..Moment::default()
        };
        let update = b.moving(&arms, 0);
        let f = update
            .entities
            .iter()
            .find(|e| e.id == "force/slave")
            .unwrap();
        let arrow = &f.arrows[0];
        let length = arrow.shaft_length + arrow.head_length;
        let norm = (force.iter().map(|x| x * x).sum::<f64>()).sqrt();
        assert!((length - norm * 0.02).abs() < 1e-9);
        // The arrow's x axis points along the force.
        let o = arrow.pose.as_ref().unwrap().orientation.as_ref().unwrap();
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z));
        let x = q * V3::x();
        let d = V3::new(force[0], force[1], force[2]) / norm;
        assert!((x - d).norm() < 1e-9);
    }

    #[test]
    fn the_ruler_lies_along_its_inclination_and_the_paper_under_it() {
        let c = shared::Config::default();
        let mut world = c.simulator.world.clone();
        world.ruler_angle_deg = 30.0;
        let b = SceneBuilder::new(&c.simulator.kinematics, &world, &c.view);
        let fixed = b.fixed(0);
        let edge = fixed.entities.iter().find(|e| e.id == "lab/edge").unwrap();
        let o = edge.cubes[0]
            .pose
            .as_ref()
            .unwrap()
            .orientation
            .as_ref()
            .unwrap();
        let yaw = 2.0 * o.z.atan2(o.w);
        let a = 30f64.to_radians();
        let tangent_yaw = (-a.cos()).atan2(a.sin());
        assert!((yaw - tangent_yaw).abs() < 1e-9, "{yaw} vs {tangent_yaw}");
        let paper = fixed.entities.iter().find(|e| e.id == "lab/paper").unwrap();
        let top = position(&paper.cubes[0].pose)[2] + 0.0005;
        assert!((top - world.paper_height_m).abs() < 1e-12);
    }

    #[test]
    fn the_trace_breaks_where_the_pencil_lifts_and_keeps_its_newest_points() {
        let mut t = Trace::new(5, 0.001);
        for i in 0..4 {
            t.add([i as f64 * 0.002, 0.0, 0.0], true);
        }
        t.add([0.1, 0.0, 0.0], false);
        for i in 0..3 {
            t.add([0.0, i as f64 * 0.002, 0.0], true);
        }
        // Too close to the last point: not added.
        t.add([0.0, 0.0041, 0.0], true);
        assert_eq!(t.len(), 5);
        let strips: Vec<_> = t.strips().map(|s| s.len()).collect();
        assert_eq!(strips, vec![2, 3]);
        assert_eq!(t.strips().next().unwrap()[0], [0.004, 0.0, 0.0]);
    }
}
