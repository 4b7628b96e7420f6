//! The slave's world: a sheet of paper on a pedestal and a ruler (a block of finite length and
//! width) or a protractor (a disc) standing on it, touched by the pencil tip through penalty
//! contact (spring and damper on the penetration) with smoothed Coulomb friction. A pencil
//! inside the block's footprint is pushed out through the nearest face: the edge, the back, an
//! end, or up onto the top (where it marks the ruler, not the paper).

use crate::sim::edge::{Edge, EdgeFrame};
use nalgebra::Vector3;
use shared::config::WorldConfig;

/// The contact forces at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Contact {
    /// Total force of the world on the pencil tip (N).
    pub force: Vector3<f64>,
    /// Normal force of the paper (N), 0 when not touching.
    pub paper_normal: f64,
    /// Normal force of the edge (N), 0 when not touching: the drawing face only, not the
    /// ruler's back or ends.
    pub edge_normal: f64,
    /// Normal force of the other faces of the ruler or protractor, its top included (N).
    pub body_normal: f64,
}

/// Paper, pedestal and edge.
#[derive(Debug, Clone)]
pub struct World {
    config: WorldConfig,
    edge: Edge,
}

impl World {
    /// The world a configuration describes.
    pub fn new(config: &WorldConfig) -> Self {
        Self {
            config: config.clone(),
            edge: Edge::from_config(config),
        }
    }

    /// The edge on the paper.
    pub fn edge(&self) -> &Edge {
        &self.edge
    }

    /// The world's configuration.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// Where the tip is relative to the edge.
    pub fn locate(&self, tip: &Vector3<f64>) -> EdgeFrame {
        self.edge.locate([tip.x, tip.y])
    }

    /// The face of the edge's body a pencil at `frame`, `below_top` under its top, is pushed
    /// out through: its outward normal, the penetration, and whether it is the drawing face.
    /// `None` outside the body.
    fn nearest_face(&self, frame: &EdgeFrame, below_top: f64) -> Option<(Vector3<f64>, f64, bool)> {
        if frame.depth <= 0.0 {
            return None;
        }
        let n = Vector3::new(frame.normal[0], frame.normal[1], 0.0);
        let t = Vector3::new(frame.tangent[0], frame.tangent[1], 0.0);
        let mut faces = [
            (-n, frame.depth, true),
            (Vector3::z(), below_top, false),
            (n, f64::INFINITY, false),
            (-t, f64::INFINITY, false),
            (t, f64::INFINITY, false),
        ];
        if let Edge::Ruler { extent, width, .. } = *self.edge() {
            let inside = frame.depth < width && frame.along > extent[0] && frame.along < extent[1];
            if !inside {
                return None;
            }
            faces[2].1 = width - frame.depth;
            faces[3].1 = frame.along - extent[0];
            faces[4].1 = extent[1] - frame.along;
        }
        faces.into_iter().min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Force of the world on a pencil tip at `p` moving at `v`.
    pub fn contact(&self, p: &Vector3<f64>, v: &Vector3<f64>) -> Contact {
        let w = &self.config;
        let mut out = Contact::default();
        if !w.pedestal {
            return out;
        }
        let smooth = w.friction_smoothing_m_s;

        // Paper: pushes up, friction against sliding in the plane.
        let depth = w.paper_height_m - p.z;
        if depth > 0.0 {
            let normal =
                (w.paper_stiffness_n_per_m * depth - w.paper_damping_n_s_per_m * v.z).max(0.0);
            let slide = Vector3::new(v.x, v.y, 0.0);
            let speed = (slide.norm_squared() + smooth * smooth).sqrt();
            out.force +=
                Vector3::new(0.0, 0.0, normal) - slide * (w.paper_friction * normal / speed);
            out.paper_normal = normal;
        }

        // Edge: a block of height `edge_height_m`. Inside its footprint the pencil is pushed out
        // through the nearest face.
        let top = w.paper_height_m + w.edge_height_m;
        if p.z < top {
            let frame = self.locate(p);
            if let Some((face, depth, drawing)) = self.nearest_face(&frame, top - p.z) {
                let into = -v.dot(&face);
                let normal =
                    (w.edge_stiffness_n_per_m * depth + w.edge_damping_n_s_per_m * into).max(0.0);
                let slide = v + face * into;
                let speed = (slide.norm_squared() + smooth * smooth).sqrt();
                out.force += face * normal - slide * (w.edge_friction * normal / speed);
                if drawing {
                    out.edge_normal = normal;
                } else {
                    out.body_normal = normal;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_pushes_up_and_resists_sliding() {
        let w = World::new(&WorldConfig::default());
        let z = w.config().paper_height_m;
        let c = w.contact(
            &Vector3::new(0.12, 0.0, z - 0.0005),
            &Vector3::new(0.01, 0.0, 0.0),
        );
        assert!(c.force.z > 1.0 && c.force.x < 0.0 && c.edge_normal == 0.0);
        let free = w.contact(&Vector3::new(0.12, 0.0, z + 0.01), &Vector3::zeros());
        assert_eq!(free, Contact::default());
    }

    #[test]
    fn ruler_pushes_the_pencil_back_out() {
        let cfg = WorldConfig {
            ruler_angle_deg: 30.0,
            ..WorldConfig::default()
        };
        let w = World::new(&cfg);
        let a = 30f64.to_radians();
        let n = Vector3::new(a.cos(), a.sin(), 0.0);
        let pivot = Vector3::new(
            cfg.ruler_pivot_m[0],
            cfg.ruler_pivot_m[1],
            cfg.paper_height_m + 0.001,
        );
        let c = w.contact(&(pivot + n * 0.0002), &Vector3::zeros());
        assert!(c.edge_normal > 0.5);
        assert!(c.force.dot(&n) < -0.5);
        // Above the ruler the pencil passes over it.
        let high = pivot + Vector3::new(0.0, 0.0, 0.01) + n * 0.0002;
        assert_eq!(w.contact(&high, &Vector3::zeros()), Contact::default());
        // Deep inside the footprint, just under the top: pushed up onto the top, not sideways.
        let on_top = pivot + Vector3::new(0.0, 0.0, cfg.edge_height_m - 0.0012) + n * 0.01;
        let c = w.contact(&on_top, &Vector3::zeros());
        assert!(c.edge_normal == 0.0 && c.force.z > 0.5, "{c:?}");
        assert!(
            c.body_normal > 0.5 && c.paper_normal == 0.0,
            "the top is not paper: {c:?}"
        );
    }

    #[test]
    fn the_ruler_has_ends_and_a_back() {
        let cfg = WorldConfig::default();
        let w = World::new(&cfg);
        let z = cfg.paper_height_m + 0.001;
        let at = |along: f64, depth: f64| {
            let (p, f) = w.edge().point_at(along);
            Vector3::new(p[0] + depth * f.normal[0], p[1] + depth * f.normal[1], z)
        };
        let [a0, a1] = cfg.ruler_extent_m;
        // Beyond either end, or behind its back, nothing is there.
        for p in [
            at(a1 + 0.001, 0.0005),
            at(a0 - 0.001, 0.0005),
            at(0.02, cfg.ruler_width_m + 0.001),
        ] {
            assert_eq!(w.contact(&p, &Vector3::zeros()), Contact::default());
        }
        // Just inside the far end, deep in the body: pushed out along the ruler, past its end.
        let c = w.contact(&at(a1 - 0.0003, 0.01), &Vector3::zeros());
        let (_, f) = w.edge().point_at(a1);
        let along = c.force.x * f.tangent[0] + c.force.y * f.tangent[1];
        assert!(
            along > 0.5 && c.edge_normal == 0.0 && c.body_normal > 0.5,
            "{c:?}"
        );
    }

    #[test]
    fn without_the_pedestal_nothing_touches() {
        let w = World::new(&WorldConfig {
            pedestal: false,
            ..WorldConfig::default()
        });
        let deep = Vector3::new(0.16, 0.0, -0.2);
        assert_eq!(w.contact(&deep, &Vector3::zeros()), Contact::default());
    }
}
