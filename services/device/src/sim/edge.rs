//! The edge the pencil is drawn along, a straight ruler of finite length or a protractor's arc,
//! described by an arc-length coordinate `along` and, at each point, the tangent (drawing
//! direction) and the normal pointing into the edge's body. The operator plans with it, contact
//! uses it, and the success measure counts trace along it: only trace on the paper with the
//! pencil touching the edge (within `edge_contact_m`) counts as drawn along it.

use shared::config::{EdgeKind, WorldConfig};

/// A point of the plane (x, y) (m).
pub type Point2 = [f64; 2];

/// A ruler (a straight vertical edge) or a protractor (a circular one).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Edge {
    /// The edge line passes through `pivot` with drawing direction `tangent`; the ruler's
    /// body lies on the side of `normal`, `width` deep, between `along` = `extent[0]` and
    /// `extent[1]`.
    Ruler {
        /// A point of the edge (m).
        pivot: Point2,
        /// Unit drawing direction.
        tangent: Point2,
        /// Unit normal into the ruler.
        normal: Point2,
        /// Where the ruler's edge begins and ends, as `along` (m).
        extent: [f64; 2],
        /// Depth of the ruler's body behind the edge (m).
        width: f64,
    },
    /// A disc of `radius` around `center`; `along` = 0 at the point closest to the base.
    Protractor {
        /// Centre (m).
        center: Point2,
        /// Radius (m).
        radius: f64,
    },
}

/// Where a point is relative to the edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeFrame {
    /// Arc-length coordinate of the closest edge point (m).
    pub along: f64,
    /// Signed distance: positive inside the edge's body (penetration), negative outside (m).
    pub depth: f64,
    /// Unit drawing direction at the closest point.
    pub tangent: Point2,
    /// Unit normal into the body at the closest point.
    pub normal: Point2,
}

impl Edge {
    /// The edge a world configuration describes.
    pub fn from_config(w: &WorldConfig) -> Self {
        match w.edge {
            EdgeKind::Ruler => {
                let a = w.ruler_angle_deg.to_radians();
                Edge::Ruler {
                    pivot: w.ruler_pivot_m,
                    tangent: [a.sin(), -a.cos()],
                    normal: [a.cos(), a.sin()],
                    extent: w.ruler_extent_m,
                    width: w.ruler_width_m,
                }
            }
            EdgeKind::Protractor => Edge::Protractor {
                center: w.protractor_center_m,
                radius: w.protractor_radius_m,
            },
        }
    }

    /// The edge point at arc length `along` and the frame there.
    pub fn point_at(&self, along: f64) -> (Point2, EdgeFrame) {
        match *self {
            Edge::Ruler {
                pivot,
                tangent,
                normal,
                ..
            } => {
                let p = [pivot[0] + along * tangent[0], pivot[1] + along * tangent[1]];
                (
                    p,
                    EdgeFrame {
                        along,
                        depth: 0.0,
                        tangent,
                        normal,
                    },
                )
            }
            Edge::Protractor { center, radius } => {
                let phi = std::f64::consts::PI + along / radius;
                let (s, c) = phi.sin_cos();
                let p = [center[0] + radius * c, center[1] + radius * s];
                (
                    p,
                    EdgeFrame {
                        along,
                        depth: 0.0,
                        tangent: [-s, c],
                        normal: [-c, -s],
                    },
                )
            }
        }
    }

    /// The frame of the edge point closest to `p`.
    pub fn locate(&self, p: Point2) -> EdgeFrame {
        match *self {
            Edge::Ruler {
                pivot,
                tangent,
                normal,
                ..
            } => {
                let d = [p[0] - pivot[0], p[1] - pivot[1]];
                EdgeFrame {
                    along: d[0] * tangent[0] + d[1] * tangent[1],
                    depth: d[0] * normal[0] + d[1] * normal[1],
                    tangent,
                    normal,
                }
            }
            Edge::Protractor { center, radius } => {
                let d = [p[0] - center[0], p[1] - center[1]];
                let r = d[0].hypot(d[1]);
                let phi = d[1].atan2(d[0]);
                // Angle from the point closest to the base (phi = pi), wrapped to (-pi, pi].
                let mut rel = phi - std::f64::consts::PI;
                if rel <= -std::f64::consts::PI {
                    rel += 2.0 * std::f64::consts::PI;
                }
                let (s, c) = phi.sin_cos();
                EdgeFrame {
                    along: radius * rel,
                    depth: radius - r,
                    tangent: [-s, c],
                    normal: [-c, -s],
                }
            }
        }
    }
}

impl Edge {
    /// The range of `along` the edge exists over (m): the ruler's extent, the whole circle of
    /// the protractor (`(-pi r, pi r]`).
    pub fn extent(&self) -> [f64; 2] {
        match *self {
            Edge::Ruler { extent, .. } => extent,
            Edge::Protractor { radius, .. } => {
                let half = std::f64::consts::PI * radius;
                [-half, half]
            }
        }
    }

    /// Horizontal distance from `p` to the edge's foot (the line or arc where it stands on the
    /// paper), beyond its ends to the nearer end (m).
    pub fn distance(&self, p: Point2) -> f64 {
        let f = self.locate(p);
        let [a0, a1] = self.extent();
        let past = (a0 - f.along).max(f.along - a1).max(0.0);
        f.depth.hypot(past)
    }
}

/// Deepest the pencil is taken to press into an edge's penalty contact while touching it (m);
/// 3 mm would take about 9 N.
const MAX_PENETRATION_M: f64 = 0.003;

/// Length of edge covered by trace, in bins of a fixed size over a fixed span of `along`, so
/// recording allocates nothing after construction.
#[derive(Debug, Clone)]
pub struct EdgeCoverage {
    bins: Vec<bool>,
    covered: usize,
    bin_m: f64,
    start_m: f64,
    contact_m: f64,
    extent: [f64; 2],
    last: Option<f64>,
}

impl EdgeCoverage {
    /// Coverage of `along` in [-0.15, 0.25] m (and within `edge`'s extent), 0.25 mm bins;
    /// trace counts where the pencil touches the edge: at most `contact_m` outside its face.
    pub fn new(edge: &Edge, contact_m: f64) -> Self {
        let bin_m = 0.000_25;
        Self {
            bins: vec![false; (0.4 / bin_m) as usize],
            covered: 0,
            bin_m,
            start_m: -0.15,
            contact_m,
            extent: edge.extent(),
            last: None,
        }
    }

    /// Records one sample of the pencil: where it is relative to the edge and whether it
    /// leaves a trace on the paper. Consecutive marking samples touching the edge cover the
    /// edge between them.
    pub fn record(&mut self, frame: &EdgeFrame, marking: bool) {
        let [a0, a1] = self.extent;
        // Pressed into the penalty contact the pencil sits a little inside the face.
        let touching = frame.depth >= -self.contact_m && frame.depth <= MAX_PENETRATION_M;
        if !(marking && touching && frame.along >= a0 && frame.along <= a1) {
            self.last = None;
            return;
        }
        let here = frame.along;
        let from = self.last.unwrap_or(here);
        let (lo, hi) = if from <= here {
            (from, here)
        } else {
            (here, from)
        };
        let n = self.bins.len() as i64;
        let first = (((lo - self.start_m) / self.bin_m).floor() as i64).clamp(0, n);
        let last = (((hi - self.start_m) / self.bin_m).floor() as i64).clamp(-1, n - 1);
        for i in first..=last {
            let bin = &mut self.bins[i as usize];
            self.covered += usize::from(!*bin);
            *bin = true;
        }
        self.last = Some(here);
    }

    /// Length of the edge covered so far (m).
    pub fn length_m(&self) -> f64 {
        self.covered as f64 * self.bin_m
    }
}

/// Length drawn along the edge of `world` by a recorded trace of pencil tips (m), each with
/// whether it marked the paper: the same measure the simulator keeps while it runs, computed
/// again from an episode's ground truth.
pub fn drawn_length(world: &WorldConfig, trace: impl IntoIterator<Item = ([f64; 3], bool)>) -> f64 {
    let edge = Edge::from_config(world);
    let mut coverage = EdgeCoverage::new(&edge, world.edge_contact_m);
    for (tip, marking) in trace {
        coverage.record(&edge.locate([tip[0], tip[1]]), marking);
    }
    coverage.length_m()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ruler_frame_at_zero_degrees() {
        let w = WorldConfig::default();
        let e = Edge::from_config(&w);
        let f = e.locate([w.ruler_pivot_m[0] + 0.001, w.ruler_pivot_m[1] - 0.03]);
        assert!((f.along - 0.03).abs() < 1e-12);
        assert!((f.depth - 0.001).abs() < 1e-12);
    }

    #[test]
    fn protractor_point_and_locate_agree() {
        let e = Edge::Protractor {
            center: [0.2, 0.0],
            radius: 0.04,
        };
        for along in [-0.02, 0.0, 0.01, 0.05] {
            let (p, f) = e.point_at(along);
            let g = e.locate(p);
            assert!((g.along - along).abs() < 1e-12 && g.depth.abs() < 1e-12);
            assert!((f.tangent[0] - g.tangent[0]).abs() < 1e-12);
        }
        // The point closest to the base is at along = 0 and the tangent points to -y there.
        let (p, f) = e.point_at(0.0);
        assert!((p[0] - 0.16).abs() < 1e-12 && (f.tangent[1] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn coverage_counts_each_part_of_the_edge_once() {
        let mut c = EdgeCoverage::new(&Edge::from_config(&WorldConfig::default()), 0.0005);
        let at = |along: f64, depth: f64| EdgeFrame {
            along,
            depth,
            tangent: [0.0, -1.0],
            normal: [1.0, 0.0],
        };
        for i in 0..=100 {
            c.record(&at(i as f64 * 0.0003, 0.0), true); // 30 mm forward
        }
        for i in (0..=100).rev() {
            c.record(&at(i as f64 * 0.0003, 0.0), true); // and back over it
        }
        assert!((c.length_m() - 0.030).abs() < 0.0006, "{}", c.length_m());
        // Far from the edge or not marking: nothing more.
        c.record(&at(0.05, 0.01), true);
        c.record(&at(0.06, 0.0), false);
        c.record(&at(0.07, 0.0), false);
        assert!((c.length_m() - 0.030).abs() < 0.0006);
        // A line 1 mm beside the edge, not touching it: nothing.
        for i in 0..=50 {
            c.record(&at(0.035 + i as f64 * 0.0003, -0.001), true);
        }
        assert!((c.length_m() - 0.030).abs() < 0.0006);
        // Touching, but past the ruler's end: nothing.
        let end = WorldConfig::default().ruler_extent_m[1];
        for i in 0..=50 {
            c.record(&at(end + 0.001 + i as f64 * 0.0003, 0.0), true);
        }
        assert!((c.length_m() - 0.030).abs() < 0.0006);
    }

    #[test]
    fn distance_to_a_finite_ruler_goes_round_its_ends() {
        let w = WorldConfig::default();
        let e = Edge::from_config(&w);
        let [_, end] = w.ruler_extent_m;
        let (p, f) = e.point_at(end + 0.003);
        let q = [p[0] - 0.004 * f.normal[0], p[1] - 0.004 * f.normal[1]];
        assert!((e.distance(q) - 0.005).abs() < 1e-12);
        let (p, _) = e.point_at(0.01);
        assert!(e.distance(p).abs() < 1e-12);
        let c = Edge::Protractor {
            center: [0.2, 0.0],
            radius: 0.04,
        };
        assert!((c.distance([0.2, 0.05]) - 0.01).abs() < 1e-12);
    }
}
