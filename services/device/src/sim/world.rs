//! The slave's world: a sheet of paper on a pedestal and a ruler or protractor standing on it,
//! touched by the pencil tip through penalty contact (spring and damper on the penetration)
//! with smoothed Coulomb friction.

use crate::sim::edge::{Edge, EdgeFrame};
use nalgebra::Vector3;
use shared::config::WorldConfig;

/// Height of the ruler or protractor above the paper: the pencil touches the edge while its
/// tip is lower than this above the paper (m).
pub const EDGE_HEIGHT_M: f64 = 0.004;

/// The contact forces at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Contact {
    /// Total force of the world on the pencil tip (N).
    pub force: Vector3<f64>,
    /// Normal force of the paper (N), 0 when not touching.
    pub paper_normal: f64,
    /// Normal force of the edge (N), 0 when not touching.
    pub edge_normal: f64,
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

    /// Force of the world on a pencil tip at `p` moving at `v`.
    pub fn contact(&self, p: &Vector3<f64>, v: &Vector3<f64>) -> Contact {
        let w = &self.config;
        let mut out = Contact::default();
        let smooth = w.friction_smoothing_m_s;

        // Paper: pushes up, friction against sliding in the plane.
        let depth = w.paper_height_m - p.z;
        if depth > 0.0 {
            let normal = (w.paper_stiffness_n_per_m * depth - w.paper_damping_n_s_per_m * v.z).max(0.0);
            let slide = Vector3::new(v.x, v.y, 0.0);
            let speed = (slide.norm_squared() + smooth * smooth).sqrt();
            out.force += Vector3::new(0.0, 0.0, normal) - slide * (w.paper_friction * normal / speed);
            out.paper_normal = normal;
        }

        // Edge: pushes out of its body, friction along it.
        if p.z < w.paper_height_m + EDGE_HEIGHT_M {
            let frame = self.locate(p);
            if frame.depth > 0.0 {
                let n = Vector3::new(frame.normal[0], frame.normal[1], 0.0);
                let into = v.dot(&n);
                let normal = (w.edge_stiffness_n_per_m * frame.depth + w.edge_damping_n_s_per_m * into).max(0.0);
                let slide = v - n * into;
                let speed = (slide.norm_squared() + smooth * smooth).sqrt();
                out.force += -n * normal - slide * (w.edge_friction * normal / speed);
                out.edge_normal = normal;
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
        let c = w.contact(&Vector3::new(0.12, 0.0, z - 0.0005), &Vector3::new(0.01, 0.0, 0.0));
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
        let pivot = Vector3::new(cfg.ruler_pivot_m[0], cfg.ruler_pivot_m[1], cfg.paper_height_m + 0.001);
        let c = w.contact(&(pivot + n * 0.0002), &Vector3::zeros());
        assert!(c.edge_normal > 0.5);
        assert!(c.force.dot(&n) < -0.5);
        // Above the ruler the pencil passes over it.
        let high = pivot + Vector3::new(0.0, 0.0, 0.01) + n * 0.0002;
        assert_eq!(w.contact(&high, &Vector3::zeros()).edge_normal, 0.0);
    }
}
