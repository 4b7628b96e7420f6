//! Tracking and force metrics of a run, and its report. Conditions follow the checks:
//! tracking while the operator moves (and separately in free motion, nothing touching the
//! pencil), the law of action and reaction while the pencil touches the edge, and the reaction
//! force observer against the simulator's true external torque in sustained contact: from
//! [`OBSERVER_SETTLE_S`] after the pencil's contacts last changed (paper, edge), because the observer is a
//! low-pass at g = 40 rad/s and cannot follow the impact itself (its time constant is 25 ms).

use crate::Tick;
use device::sim::operator::{Demonstration, Phase};
use serde::Serialize;
use shared::Config;

/// Time after contact begins from which the reaction force observer is compared with the
/// truth: four time constants 1/g of the observer (s).
pub const OBSERVER_SETTLE_S: f64 = 0.1;

/// Sums of squares per joint, and the sample count.
#[derive(Debug, Clone, Copy, Default)]
struct Rms {
    sum: [f64; 3],
    n: u64,
}

impl Rms {
    fn add(&mut self, v: [f64; 3]) {
        for (s, x) in self.sum.iter_mut().zip(v) {
            *s += x * x;
        }
        self.n += 1;
    }

    fn per_joint(&self) -> [f64; 3] {
        if self.n == 0 {
            return [0.0; 3];
        }
        self.sum.map(|s| (s / self.n as f64).sqrt())
    }

    fn total(&self) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        (self.sum.iter().sum::<f64>() / self.n as f64).sqrt()
    }
}

/// The measurements of one run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    /// Seed of the demonstration.
    pub seed: u64,
    /// Virtual seconds simulated.
    pub seconds: f64,
    /// Ruler inclination (degrees).
    pub angle_deg: f64,
    /// Length of pencil trace along the edge (m).
    pub drawn_length_m: f64,
    /// `drawn_length_m` reached the success length (2 cm by default).
    pub success: bool,
    /// RMS of θm - θs per joint while the operator moves (rad).
    pub tracking_rms_rad: [f64; 3],
    /// RMS of θm - θs per joint while the operator moves and nothing touches the pencil (rad).
    pub free_tracking_rms_rad: [f64; 3],
    /// Ticks counted in `free_tracking_rms_rad`.
    pub free_ticks: u64,
    /// RMS of the master's reaction torque over the same ticks: what the operator must push
    /// with to move the arms in free motion; 0 would be a perfectly transparent link (N·m).
    pub free_master_effort_rms_nm: [f64; 3],
    /// RMS of the master's reaction force observer error, τ_res_m plus the true external
    /// (operator's) torque, over every tick nothing touches the pencil (from
    /// [`OBSERVER_SETTLE_S`] after the start: the hold at point 1 and the approach): what the
    /// observer gets wrong without contact (N·m).
    pub free_residual_master_rms_nm: [f64; 3],
    /// RMS over the same ticks of the slave's reaction torque, whose truth is 0 without
    /// contact: the observer's error there (N·m).
    pub free_residual_slave_rms_nm: [f64; 3],
    /// Ticks counted in the two above.
    pub free_residual_ticks: u64,
    /// RMS of τ_res_m + τ_res_s per joint while the pencil touches the edge (N·m).
    pub force_sum_rms_nm: [f64; 3],
    /// RMS of τ_res_s per joint while the pencil touches the edge (N·m).
    pub slave_reaction_rms_nm: [f64; 3],
    /// |τ_res_m + τ_res_s| / |τ_res_s| (RMS over joints and edge-contact ticks).
    pub action_reaction_ratio: f64,
    /// RMS of the true external torques' sum τ_ext_m + τ_ext_s per joint over the same ticks:
    /// the law of action and reaction as the arms obey it, without the observers' errors
    /// (N·m). The estimates' sum above is what the force loop drives to zero, so it stays small
    /// whatever the observers get wrong (N·m).
    pub true_force_sum_rms_nm: [f64; 3],
    /// |τ_ext_m + τ_ext_s| / |τ_ext_s| (RMS over joints and edge-contact ticks).
    pub true_action_reaction_ratio: f64,
    /// Ticks counted in the action-reaction figures.
    pub edge_ticks: u64,
    /// RMS error of the reaction force observer against the true reaction (-τ_ext) per joint,
    /// in sustained contact (N·m).
    pub observer_error_rms_nm: [f64; 3],
    /// RMS of the true external torque per joint over the same ticks (N·m).
    pub external_torque_rms_nm: [f64; 3],
    /// Observer error over true torque, RMS over joints and contact ticks.
    pub observer_error_ratio: f64,
    /// Largest motor torque sent per joint, either arm (N·m).
    pub max_motor_torque_nm: [f64; 3],
    /// Ticks in which a motor torque was clipped.
    pub saturated_ticks: u64,
    /// Mean normal force of the paper while the pencil marks it (N).
    pub mean_paper_force_n: f64,
    /// The demonstration the operator drew from the seed, if there was an operator.
    pub demonstration: Option<DemonstrationSummary>,
}

/// What the operator drew for this demonstration.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct DemonstrationSummary {
    /// Step 1 duration (s).
    pub hold_s: f64,
    /// Sliding speed (m/s).
    pub speed_m_s: f64,
    /// Intended line length (m).
    pub line_length_m: f64,
    /// Downward force (N).
    pub press_down_n: f64,
    /// Force against the edge (N).
    pub press_edge_n: f64,
    /// Point 1 (m).
    pub start_m: [f64; 3],
}

/// Accumulates a run's measurements tick by tick.
#[derive(Debug, Clone)]
pub struct Metrics {
    angle_deg: f64,
    success_length_m: f64,
    tracking: Rms,
    free: Rms,
    free_effort: Rms,
    free_residual_master: Rms,
    free_residual_slave: Rms,
    force_sum: Rms,
    slave_reaction: Rms,
    true_force_sum: Rms,
    slave_external_on_edge: Rms,
    observer_error: Rms,
    external: Rms,
    max_torque: [f64; 3],
    saturated: u64,
    contact_ticks: u64,
    contact_set: (bool, bool),
    settle_ticks: u64,
    paper_force_sum: f64,
    paper_ticks: u64,
    ticks: u64,
}

impl Metrics {
    /// Empty metrics for a run of `config`.
    pub fn new(config: &Config) -> Self {
        Self {
            angle_deg: config.simulator.world.ruler_angle_deg,
            success_length_m: config.simulator.world.success_length_m,
            tracking: Rms::default(),
            free: Rms::default(),
            free_effort: Rms::default(),
            free_residual_master: Rms::default(),
            free_residual_slave: Rms::default(),
            force_sum: Rms::default(),
            slave_reaction: Rms::default(),
            true_force_sum: Rms::default(),
            slave_external_on_edge: Rms::default(),
            observer_error: Rms::default(),
            external: Rms::default(),
            max_torque: [0.0; 3],
            saturated: 0,
            contact_ticks: 0,
            contact_set: (false, false),
            settle_ticks: (OBSERVER_SETTLE_S / config.control.period_s).round() as u64,
            paper_force_sum: 0.0,
            paper_ticks: 0,
            ticks: 0,
        }
    }

    /// Adds one tick.
    pub fn record(&mut self, t: &Tick) {
        let (m, s, truth) = (&t.state.master, &t.state.slave, &t.truth);
        let diff = [0, 1, 2].map(|i| m.angle[i] - s.angle[i]);
        let touching = truth.contact_force.iter().any(|f| *f != 0.0);
        let moving = matches!(t.phase, Phase::Approach | Phase::Slide);
        if moving {
            self.tracking.add(diff);
            if !touching {
                self.free.add(diff);
                self.free_effort.add(m.reaction_torque);
            }
        }
        if truth.touching_edge != 0 && t.phase != Phase::Hold {
            self.force_sum
                .add([0, 1, 2].map(|i| m.reaction_torque[i] + s.reaction_torque[i]));
            self.slave_reaction.add(s.reaction_torque);
            let (em, es) = (truth.master_external_torque, truth.slave_external_torque);
            self.true_force_sum.add([0, 1, 2].map(|i| em[i] + es[i]));
            self.slave_external_on_edge.add(es);
        }
        self.ticks += 1;
        if !touching && self.ticks > self.settle_ticks {
            let ext = truth.master_external_torque;
            self.free_residual_master
                .add([0, 1, 2].map(|i| m.reaction_torque[i] + ext[i]));
            self.free_residual_slave.add(s.reaction_torque);
        }
        let contact_set = (truth.pencil_on_paper != 0, truth.touching_edge != 0);
        self.contact_ticks = if touching && contact_set == self.contact_set {
            self.contact_ticks + 1
        } else {
            0
        };
        self.contact_set = contact_set;
        if self.contact_ticks > self.settle_ticks && t.phase != Phase::Hold {
            let ext = truth.slave_external_torque;
            self.observer_error
                .add([0, 1, 2].map(|i| s.reaction_torque[i] + ext[i]));
            self.external.add(ext);
        }
        for i in 0..3 {
            self.max_torque[i] = self.max_torque[i]
                .max(m.motor_torque[i].abs())
                .max(s.motor_torque[i].abs());
        }
        if t.state.flags & shared::frames::control_flags::SATURATED != 0 {
            self.saturated += 1;
        }
        if truth.pencil_on_paper != 0 {
            self.paper_force_sum += truth.contact_force[2];
            self.paper_ticks += 1;
        }
    }

    /// The report of the run.
    pub fn report(
        &self,
        seed: u64,
        seconds: f64,
        drawn_length_m: f64,
        demo: Option<Demonstration>,
    ) -> Report {
        let ratio = |a: &Rms, b: &Rms| {
            let d = b.total();
            if d > 0.0 {
                a.total() / d
            } else {
                0.0
            }
        };
        Report {
            seed,
            seconds,
            angle_deg: self.angle_deg,
            drawn_length_m,
            success: drawn_length_m >= self.success_length_m,
            tracking_rms_rad: self.tracking.per_joint(),
            free_tracking_rms_rad: self.free.per_joint(),
            free_ticks: self.free.n,
            free_master_effort_rms_nm: self.free_effort.per_joint(),
            free_residual_master_rms_nm: self.free_residual_master.per_joint(),
            free_residual_slave_rms_nm: self.free_residual_slave.per_joint(),
            free_residual_ticks: self.free_residual_slave.n,
            force_sum_rms_nm: self.force_sum.per_joint(),
            slave_reaction_rms_nm: self.slave_reaction.per_joint(),
            action_reaction_ratio: ratio(&self.force_sum, &self.slave_reaction),
            true_force_sum_rms_nm: self.true_force_sum.per_joint(),
            true_action_reaction_ratio: ratio(&self.true_force_sum, &self.slave_external_on_edge),
            edge_ticks: self.force_sum.n,
            observer_error_rms_nm: self.observer_error.per_joint(),
            external_torque_rms_nm: self.external.per_joint(),
            observer_error_ratio: ratio(&self.observer_error, &self.external),
            max_motor_torque_nm: self.max_torque,
            saturated_ticks: self.saturated,
            mean_paper_force_n: if self.paper_ticks > 0 {
                self.paper_force_sum / self.paper_ticks as f64
            } else {
                0.0
            },
            demonstration: demo.map(|d| DemonstrationSummary {
                hold_s: d.hold_s,
                speed_m_s: d.speed_m_s,
                line_length_m: d.line_length_m,
                press_down_n: d.press_down_n,
                press_edge_n: d.press_edge_n,
                start_m: d.start.into(),
            }),
        }
    }
}
