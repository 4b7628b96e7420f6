//! `[operator]`: the simulator's virtual operator, whose `[low, high]` ranges each
//! demonstration draws from by seed.

use super::check::{finite2, non_negative, pair, positive};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// The virtual operator: a hand with task-space impedance performing the paper's three steps.
/// Pairs `[low, high]` are ranges from which each demonstration draws its value by seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
    /// Step 1: how long the hand holds at point 1 while master and slave synchronise (s).
    pub hold_s: [f64; 2],
    /// Point 1 relative to the ruler's pivot, (x, y) (m), before the per-demonstration offset.
    pub start_offset_m: [f64; 2],
    /// Largest per-demonstration shift of point 1 in x and y (m).
    pub start_jitter_m: f64,
    /// Height of point 1 above the paper (m).
    pub start_height_m: [f64; 2],
    /// Step 2: time scale of the move from point 1 (s); the pencil is down on the paper after
    /// 40 % of it, and the hand starts to feel for the ruler after half of it.
    pub approach_s: [f64; 2],
    /// Step 2: speed of the forward move (+x, whatever the ruler's inclination) towards the
    /// ruler until the hand feels it (m/s).
    pub approach_speed_m_s: [f64; 2],
    /// Step 3: sliding speed along the edge (m/s).
    pub speed_m_s: [f64; 2],
    /// Step 3: length the hand intends to draw along the edge (m).
    pub line_length_m: [f64; 2],
    /// Force pressing the pencil down on the paper (N).
    pub press_down_n: [f64; 2],
    /// Force pressing the pencil against the edge (N).
    pub press_edge_n: [f64; 2],
    /// Hand stiffness (N/m).
    pub stiffness_n_per_m: [f64; 2],
    /// Hand damping (N·s/m).
    pub damping_n_s_per_m: f64,
    /// Amplitude of the hand's tremor (m).
    pub tremor_m: [f64; 2],
    /// Felt force against the ruler at which the hand knows it has reached it (N).
    pub contact_threshold_n: f64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            hold_s: [5.0, 5.4],
            start_offset_m: [-0.02, -0.004],
            start_jitter_m: 0.004,
            start_height_m: [0.001, 0.004],
            approach_s: [1.0, 1.5],
            approach_speed_m_s: [0.015, 0.025],
            speed_m_s: [0.012, 0.02],
            line_length_m: [0.04, 0.05],
            press_down_n: [0.6, 1.0],
            press_edge_n: [0.4, 0.7],
            stiffness_n_per_m: [300.0, 450.0],
            damping_n_s_per_m: 6.0,
            tremor_m: [0.00003, 0.0001],
            contact_threshold_n: 0.2,
        }
    }
}

impl OperatorConfig {
    /// Checks every value of `[operator]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        pair("operator.hold_s", self.hold_s, false)?;
        finite2("operator.start_offset_m", self.start_offset_m)?;
        non_negative("operator.start_jitter_m", self.start_jitter_m)?;
        pair("operator.start_height_m", self.start_height_m, false)?;
        pair("operator.approach_s", self.approach_s, true)?;
        pair("operator.approach_speed_m_s", self.approach_speed_m_s, true)?;
        pair("operator.speed_m_s", self.speed_m_s, true)?;
        pair("operator.line_length_m", self.line_length_m, true)?;
        pair("operator.press_down_n", self.press_down_n, false)?;
        pair("operator.press_edge_n", self.press_edge_n, false)?;
        pair("operator.stiffness_n_per_m", self.stiffness_n_per_m, true)?;
        non_negative("operator.damping_n_s_per_m", self.damping_n_s_per_m)?;
        pair("operator.tremor_m", self.tremor_m, false)?;
        positive("operator.contact_threshold_n", self.contact_threshold_n)
    }
}
