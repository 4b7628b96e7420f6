//! Autonomous trials in virtual time (the paper's Sec. IV-D): the simulator, the controller in
//! an autonomous mode and a [`PolicyRunner`] with ONNX Runtime in the loop, the policy's
//! latency emulated (a command computed from the states up to tick k reaches control
//! `latency_s` later). Each trial draws, from its seed, the start point (the operator's point 1
//! distribution), the slave's joint friction and the paper's and edge's friction (each scaled by
//! up to ±`friction_spread`), and encoder noise. Success is the paper's: a line of
//! `success_length_m` or more drawn along the edge.

use device::sim::kinematics::Kinematics;
use device::sim::Driver;
use harness::Harness;
use inference::{PolicyRunner, StepError};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use shared::config::{Config, EdgeKind};
use shared::frames::{model_kind, ControlMode, PolicyCommand};
use shared::units::nanos_from_seconds;
use std::collections::VecDeque;

/// How trials are run.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalSettings {
    /// Length of a trial (s).
    pub seconds: f64,
    /// Time from the newest state a step read to its command reaching control (s).
    pub latency_s: f64,
    /// Policy commands expire this long after their step (s).
    pub expiry_s: f64,
    /// Relative spread of friction coefficients across trials (0.2: ×0.8 … ×1.2).
    pub friction_spread: f64,
    /// Standard deviation of the encoder noise added to every angle (rad).
    pub angle_noise_rad: f64,
}

impl Default for EvalSettings {
    fn default() -> Self {
        Self {
            seconds: 6.0,
            latency_s: 0.02,
            expiry_s: 0.06,
            friction_spread: 0.2,
            angle_noise_rad: 0.0002,
        }
    }
}

/// One point of a trial's record, every 10 ms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TracePoint {
    /// Time since the start (s).
    pub time_s: f64,
    /// Slave pencil tip (m).
    pub tip: [f64; 3],
    /// The pencil marks the paper.
    pub marking: bool,
    /// The pencil touches the edge.
    pub on_edge: bool,
    /// Force the policy commands at the tip, from its torque output through the slave's
    /// Jacobian (N): model 2's master reaction torque, model 1's torque reference.
    pub force_command: [f64; 3],
    /// Force the slave exerts at the tip, from its reaction torque estimate (N).
    pub force_response: [f64; 3],
}

/// What one trial did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialOutcome {
    /// Edge inclination (deg).
    pub angle_deg: f64,
    /// The trial's seed.
    pub seed: u64,
    /// Length drawn along the edge (m).
    pub drawn_m: f64,
    /// `drawn_m` reached the success length.
    pub success: bool,
    /// Ticks control held because no usable command was there.
    pub stale_ticks: u64,
    /// The record, every 10 ms.
    pub trace: Vec<TracePoint>,
}

/// The trial configuration for `angle_deg` and `seed`: the world's edge at that angle, friction
/// drawn from the seed.
pub fn trial_config(base: &Config, angle_deg: f64, seed: u64, settings: &EvalSettings) -> Config {
    let mut config = base.clone();
    let w = &mut config.simulator.world;
    if w.edge == EdgeKind::Ruler {
        w.ruler_angle_deg = angle_deg;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7472_6961_6c73); // "trials"
    let spread = settings.friction_spread.abs();
    let mut scale = || {
        if spread > 0.0 {
            rng.gen_range(1.0 - spread..=1.0 + spread)
        } else {
            1.0
        }
    };
    w.paper_friction *= scale();
    w.edge_friction *= scale();
    let slave = &mut config.simulator.slave;
    for i in 0..3 {
        slave.viscous_nms_per_rad[i] *= scale();
        slave.coulomb_nm[i] *= scale();
    }
    config
}

/// Runs one trial with `runner` (reset first) in `mode` (model 1 or model 2).
pub fn run_trial(
    base: &Config,
    runner: &mut PolicyRunner,
    mode: ControlMode,
    angle_deg: f64,
    seed: u64,
    settings: &EvalSettings,
) -> Result<TrialOutcome, StepError> {
    let config = trial_config(base, angle_deg, seed, settings);
    let start = device::sim::start_pose(&config.simulator, &config.operator, seed);
    let mut harness = Harness::new(&config, Driver::Nobody { start }, mode)
        .with_angle_noise(settings.angle_noise_rad, seed);
    runner.reset();
    let period = config.control.period_s;
    let ticks = (settings.seconds / period).round() as u64;
    let step_every = ((runner.policy().metadata().policy_period_s / period).round() as u64).max(1);
    let latency_ns = nanos_from_seconds(settings.latency_s);
    let kinematics = Kinematics::from(&config.simulator.kinematics);
    // Commands in flight, oldest first.
    let mut pending: VecDeque<PolicyCommand> = VecDeque::new();
    let mut current: Option<PolicyCommand> = None;
    let mut stale_ticks = 0;
    let mut trace = Vec::with_capacity((settings.seconds * 100.0) as usize + 1);
    for k in 0..ticks {
        let now = harness.now_ns();
        while pending
            .front()
            .is_some_and(|p| p.header.stamp_ns + latency_ns <= now)
        {
            current = pending.pop_front();
        }
        let tick = harness.step(current.as_ref());
        if tick.state.flags & shared::frames::control_flags::POLICY_STALE != 0 {
            stale_ticks += 1;
        }
        runner.observe(&tick.state);
        if (k + 1) % step_every == 0 {
            // The command is stamped when its input was complete; it arrives `latency_s` later.
            pending.push_back(runner.step(harness.now_ns())?);
        }
        if k % 10 == 9 {
            let q = tick.state.slave.angle;
            let torque_command = current.as_ref().map_or([0.0; 3], commanded_torque);
            trace.push(TracePoint {
                time_s: tick.time_s,
                tip: tick.truth.pencil_tip,
                marking: tick.truth.pencil_on_paper != 0,
                on_edge: tick.truth.touching_edge != 0,
                force_command: tip_force(&kinematics, &q, &torque_command),
                force_response: tip_force(&kinematics, &q, &tick.state.slave.reaction_torque),
            });
        }
    }
    let drawn_m = harness.simulator().drawn_length_m();
    Ok(TrialOutcome {
        angle_deg,
        seed,
        drawn_m,
        success: drawn_m >= config.simulator.world.success_length_m,
        stale_ticks,
        trace,
    })
}

/// The joint torque a policy command asks of the slave (N·m): model 1's torque reference,
/// model 2's master reaction torque.
pub fn commanded_torque(p: &PolicyCommand) -> [f64; 3] {
    match p.model_kind {
        model_kind::TORQUE_REFERENCE => [p.values[0], p.values[1], p.values[2]],
        _ => [p.values[6], p.values[7], p.values[8]],
    }
}

/// The force at the tip that joint torques `tau` balance: `J⁻ᵀ τ` (N); zero at a singularity.
pub fn tip_force(kinematics: &Kinematics, q: &[f64; 3], tau: &[f64; 3]) -> [f64; 3] {
    let jt = kinematics.jacobian(q).transpose();
    jt.try_inverse()
        .map(|inv| {
            let f: Vector3<f64> = inv * Vector3::from(*tau);
            [f.x, f.y, f.z]
        })
        .unwrap_or([0.0; 3])
}
