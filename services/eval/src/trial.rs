//! Autonomous trials in virtual time (the paper's Sec. IV-D): the simulator, the controller in
//! an autonomous mode (its safety envelope on, as deployed) and a [`PolicyRunner`] with ONNX
//! Runtime in the loop, the policy's latency emulated (a command computed from the states up to
//! tick k reaches control `latency_s` after tick k's stamp, ± its jitter), and control using
//! each command at its moment, tick k plus the model's horizon, or on arrival if it comes later
//! (`control::policy_schedule`, as the control process does). Each trial's world comes from its
//! seed under the [`Conditions`] (see [`crate::conditions`]). Beside the policy, the same trial
//! runs the baselines: [`Pilot::Replay`], the policy with its input frozen at the first state
//! (an open-loop replay of what it would do from the start pose), and [`Pilot::Hold`], control
//! in safe hold throughout. [`Pilot::Assist`] runs the policy in assisted autonomy with the
//! virtual corrector on the master (`device::sim::corrector`): the same trial, with the
//! corrector's takeovers and the controller's detected interventions counted.
//!
//! Measures: the length drawn along the edge with the pencil on the paper and touching the
//! edge (within `edge_contact_m`); success is the paper's, 2 cm or more. On the protractor the
//! same length is also given as degrees of arc. After the line (from the last tick the drawn
//! length grew): the tip's largest distance from the edge's foot, height above the paper
//! included, and the length of pencil marks farther than `edge_tolerance_m` from the edge.

use crate::conditions::{draw, Conditions, Draws};
use control::chunk_blend::Chunk;
use device::sim::edge::{Edge, EdgeCoverage};
use device::sim::kinematics::Kinematics;
use device::sim::Driver;
use harness::Harness;
use inference::{PolicyRunner, StepError};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use shared::config::{Config, EdgeKind, WorldConfig};
use shared::frames::{control_flags, model_kind, ControlMode, PolicyCommand};
use shared::units::nanos_from_seconds;

/// Who drives the slave in a trial.
pub enum Pilot<'a> {
    /// The policy, on every control state.
    Policy(&'a mut PolicyRunner),
    /// The policy with its input frozen at the first control state: an open-loop replay.
    Replay(&'a mut PolicyRunner),
    /// Nobody: control holds the start pose.
    Hold,
    /// The policy in assisted autonomy (`ControlMode::Assist`, model 2 or 3): it pulls the
    /// master, which the virtual corrector holds and corrects.
    Assist(&'a mut PolicyRunner),
}

/// What a trial's run hands out as it goes, for recording it (a correction episode): every
/// tick, and every policy command and chunk as it reaches control.
pub trait TrialObserver {
    /// After each tick.
    fn tick(&mut self, tick: &harness::Tick);
    /// A policy command reached control at `arrival_ns`.
    fn command(&mut self, command: &PolicyCommand, arrival_ns: u64);
    /// A chunk reached control at `arrival_ns`.
    fn chunk(&mut self, chunk: &Chunk, arrival_ns: u64);
}

/// Observes nothing.
struct Unobserved;

impl TrialObserver for Unobserved {
    fn tick(&mut self, _: &harness::Tick) {}
    fn command(&mut self, _: &PolicyCommand, _: u64) {}
    fn chunk(&mut self, _: &Chunk, _: u64) {}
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
    /// Nominal edge inclination (deg).
    pub angle_deg: f64,
    /// The trial's seed.
    pub seed: u64,
    /// What the trial drew (none for a recorded run).
    pub draws: Option<Draws>,
    /// Length drawn along the edge, on the paper and touching it (m).
    pub drawn_m: f64,
    /// `drawn_m` reached the success length (the paper's criterion).
    pub success: bool,
    /// Clean success: `success`, no safety stop, no stray mark (`stray_m` zero), and the tip
    /// never farther than 10 mm from the edge after the line.
    pub clean: bool,
    /// Length of pencil marks farther than `edge_tolerance_m` from the edge from the pencil's
    /// first touch of the edge on (m). The approach before it, pencil down on the paper and
    /// pushed forward until it meets the ruler, is the task as every demonstration does it.
    pub stray_m: f64,
    /// On the protractor: `drawn_m` as degrees of arc.
    pub arc_deg: Option<f64>,
    /// When the drawn length last grew (s); none if nothing was drawn.
    pub line_end_s: Option<f64>,
    /// After the line: the tip's largest distance from the edge's foot, height included (m).
    pub after_line_distance_m: Option<f64>,
    /// After the line: length of pencil marks farther than `edge_tolerance_m` from the edge (m).
    pub after_line_stray_m: Option<f64>,
    /// Times the safety envelope stopped the policy.
    pub safety_stops: u64,
    /// Ticks control held because no usable command was there.
    pub stale_ticks: u64,
    /// From each policy command's input (its newest state's stamp) to the first tick that used
    /// it (ms): fewest, median, most; none when no command was used.
    pub command_delay_ms: Option<[f64; 3]>,
    /// Commands first used at another control tick than their horizon after the state they
    /// read, counted in ticks (the plant's own time): on a device that keeps its period none
    /// are, and a real-time run uses each where the virtual-time one does; none when no
    /// command was used.
    pub commands_off_tick: Option<u64>,
    /// Assisted trials: the interventions the controller detected (`OPERATOR_INTERVENED`
    /// spans begun); none for other pilots.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interventions: Option<u64>,
    /// Assisted trials: the virtual corrector's takeovers; none for other pilots.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub takeovers: Option<u64>,
    /// Assisted trials: each takeover, when and why.
    #[serde(skip)]
    pub corrections: Vec<device::sim::corrector::Correction>,
    /// The record, every 10 ms.
    #[serde(skip)]
    pub trace: Vec<TracePoint>,
}

/// Length of a trial and the conditions it runs under.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialSettings {
    /// Length of a trial (s).
    pub seconds: f64,
    /// The named conditions.
    pub conditions: Conditions,
}

impl Default for TrialSettings {
    fn default() -> Self {
        Self {
            seconds: 12.0,
            conditions: Conditions::PAPER,
        }
    }
}

/// What a run's pencil did, measured from its tip every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measures {
    /// Length drawn along the edge, on the paper and touching it (m).
    pub drawn_m: f64,
    /// Index of the sample at which the drawn length last grew.
    pub line_end: Option<usize>,
    /// After the line: the tip's largest distance from the edge's foot, height included, and
    /// the length of marks farther than `edge_tolerance_m` from the edge (m).
    pub after_line: Option<(f64, f64)>,
    /// Length of marks farther than `edge_tolerance_m` from the edge from the pencil's first
    /// touch of the edge (within `edge_contact_m`) on (m).
    pub stray_m: f64,
}

/// After the line, the tip farther than this from the edge is an excursion (m).
pub const EXCURSION_M: f64 = 0.01;

/// Measures the pencil tips `samples` (one per tick, each with whether it marked the paper)
/// in `world`: the same measure the simulator keeps, computed again, with what followed the
/// line.
pub fn measure(world: &WorldConfig, samples: &[([f64; 3], bool)]) -> Measures {
    let edge = Edge::from_config(world);
    let mut coverage = EdgeCoverage::new(&edge, world.edge_contact_m);
    let (mut drawn, mut line_end) = (0.0, None);
    for (i, (tip, marking)) in samples.iter().enumerate() {
        coverage.record(&edge.locate([tip[0], tip[1]]), *marking);
        if coverage.length_m() > drawn {
            drawn = coverage.length_m();
            line_end = Some(i);
        }
    }
    let first_touch = samples
        .iter()
        .position(|(tip, _)| edge.distance([tip[0], tip[1]]) <= world.edge_contact_m);
    Measures {
        drawn_m: drawn,
        line_end,
        after_line: line_end.map(|i| after_line(&edge, world, &samples[i..])),
        stray_m: first_touch.map_or(0.0, |i| after_line(&edge, world, &samples[i..]).1),
    }
}

/// Runs one trial of `pilot` at nominal inclination `angle_deg` (the ruler) with `seed`.
pub fn run_trial(
    base: &Config,
    pilot: Pilot<'_>,
    angle_deg: f64,
    seed: u64,
    settings: &TrialSettings,
) -> Result<TrialOutcome, StepError> {
    run_trial_observed(base, pilot, angle_deg, seed, settings, &mut Unobserved)
}

/// [`run_trial`], handing every tick, command and chunk to `observer` as it happens.
pub fn run_trial_observed(
    base: &Config,
    pilot: Pilot<'_>,
    angle_deg: f64,
    seed: u64,
    settings: &TrialSettings,
    observer: &mut dyn TrialObserver,
) -> Result<TrialOutcome, StepError> {
    let c = &settings.conditions;
    let (config, start, draws) = draw(base, c, angle_deg, seed);
    let assisted = matches!(pilot, Pilot::Assist(_));
    let (mode, frozen, mut runner) = match pilot {
        Pilot::Policy(r) => (mode_of(r), false, Some(r)),
        Pilot::Replay(r) => (mode_of(r), true, Some(r)),
        Pilot::Hold => (ControlMode::SafeHold, false, None),
        Pilot::Assist(r) => {
            if mode_of(r) != ControlMode::AutonomousModel2 {
                return Err(StepError::NotMasterCommands(
                    r.policy().metadata().model_kind,
                ));
            }
            (ControlMode::Assist, false, Some(r))
        }
    };
    let driver = if assisted {
        // The corrector's line and grip from the trial's own seed.
        Driver::Corrector {
            config: config.operator.clone(),
            seed,
            start,
        }
    } else {
        Driver::Nobody { start }
    };
    // The encoder noise is the trial's own, in its config.
    let mut harness = Harness::new(&config, driver, mode);
    if let Some(r) = runner.as_deref_mut() {
        r.reset();
    }
    // Latency jitter from its own stream ("latency").
    let mut latency_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x006c_6174_656e_6379);
    let period = config.control.period_s;
    let ticks = (settings.seconds / period).round() as u64;
    let world = &config.simulator.world;
    let kinematics = Kinematics::from(&config.simulator.kinematics);
    // Commands in flight with their arrival time; control uses each at its moment.
    let mut pending: Vec<(u64, PolicyCommand)> = Vec::new();
    // A chunked policy's chunks in flight, likewise.
    let mut pending_chunks: Vec<(u64, Chunk)> = Vec::new();
    let mut stale_ticks = 0;
    let mut trace = Vec::with_capacity((settings.seconds * 100.0) as usize + 1);
    let mut samples = Vec::with_capacity(ticks as usize);
    let mut delays = FirstUse::new(period);
    for k in 0..ticks {
        let now = harness.now_ns();
        pending.retain(|(arrival, p)| {
            let arrived = *arrival <= now;
            if arrived {
                harness.offer_policy(*p);
                observer.command(p, now);
            }
            !arrived
        });
        let mut refused = None;
        pending_chunks.retain(|(arrival, c)| {
            let arrived = *arrival <= now;
            if arrived {
                if let Err(e) = harness.offer_chunk(*c) {
                    refused = Some(e);
                }
                observer.chunk(c, now);
            }
            !arrived
        });
        if let Some(e) = refused {
            return Err(StepError::Chunk(e.to_string()));
        }
        let (tick, current) = harness.step_with_policies();
        observer.tick(&tick);
        if tick.state.flags & control_flags::POLICY_STALE != 0 {
            stale_ticks += 1;
        }
        if let Some(c) = current.filter(|c| c.header.seq == tick.state.policy_seq) {
            delays.used(&c, tick.state.header.seq, tick.state.header.stamp_ns);
        }
        if let Some(r) = runner.as_deref_mut() {
            if !frozen || k == 0 {
                r.observe(&tick.state);
            }
            // On the states the inference process steps on (`PolicyRunner::steps_on`).
            debug_assert_eq!(tick.state.header.seq, k);
            if r.steps_on(tick.state.header.seq) {
                // It arrives `latency_s` (± jitter) after its input, the newest state.
                let jitter = if c.latency_jitter_s > 0.0 {
                    latency_rng.gen_range(-c.latency_jitter_s..=c.latency_jitter_s)
                } else {
                    0.0
                };
                let latency = nanos_from_seconds((c.latency_s + jitter).max(0.0));
                if r.chunked() {
                    let chunk = r.step_chunk(harness.now_ns())?;
                    pending_chunks.push((chunk.state_stamp_ns + latency, chunk));
                } else {
                    let command = r.step(harness.now_ns())?;
                    pending.push((command.state_stamp_ns + latency, command));
                }
            }
        }
        samples.push((tick.truth.pencil_tip, tick.truth.pencil_on_paper != 0));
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
    let m = measure(world, &samples);
    debug_assert!((m.drawn_m - harness.simulator().drawn_length_m()).abs() < 1e-12);
    let interventions = assisted.then(|| harness.controller_mut().interventions());
    let corrections = harness
        .simulator()
        .corrector()
        .map(|c| c.corrections().to_vec())
        .unwrap_or_default();
    let takeovers = assisted.then_some(corrections.len() as u64);
    let mut o = outcome(
        world,
        angle_deg,
        seed,
        Some(draws),
        &m,
        period,
        harness.controller_mut().safety_stops(),
        stale_ticks,
        &delays,
        trace,
    );
    o.interventions = interventions;
    o.takeovers = takeovers;
    o.corrections = corrections;
    Ok(o)
}

/// The delays from each policy command's input to its first use by control.
#[derive(Debug, Clone)]
pub struct FirstUse {
    /// The control period (ns): a command's horizon in ticks is its horizon over it.
    period_ns: u64,
    /// The last command seen used: (seq, model identity).
    last: Option<(u64, u64)>,
    /// From input to first use, per command (ns).
    pub ns: Vec<u64>,
    /// Commands first used at another tick than their horizon after their state.
    pub off_tick: u64,
}

impl FirstUse {
    /// None seen yet, at a control period of `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self {
            period_ns: shared::units::nanos_from_seconds(period_s).max(1),
            last: None,
            ns: Vec::new(),
            off_tick: 0,
        }
    }

    /// Control used `command` at its tick `tick_seq` (the control state's number), stamped
    /// `tick_ns`.
    pub fn used(&mut self, command: &PolicyCommand, tick_seq: u64, tick_ns: u64) {
        let id = (command.header.seq, command.model_hash);
        if self.last != Some(id) {
            self.last = Some(id);
            self.ns.push(tick_ns.saturating_sub(command.state_stamp_ns));
            let horizon = command.due_ns.saturating_sub(command.state_stamp_ns);
            let ticks = (horizon + self.period_ns / 2) / self.period_ns;
            if tick_seq.checked_sub(command.state_seq) != Some(ticks) {
                self.off_tick += 1;
            }
        }
    }
}

/// Fewest, median and most of `ns`, in ms.
fn spread_ms(ns: &[u64]) -> Option<[f64; 3]> {
    let mut v = ns.to_vec();
    v.sort_unstable();
    let ms = |x: u64| x as f64 / 1e6;
    Some([ms(*v.first()?), ms(v[v.len() / 2]), ms(*v.last()?)])
}

/// The outcome of a run in `world` measured as `m` (samples every `period_s`).
#[allow(clippy::too_many_arguments)]
pub fn outcome(
    world: &WorldConfig,
    angle_deg: f64,
    seed: u64,
    draws: Option<Draws>,
    m: &Measures,
    period_s: f64,
    safety_stops: u64,
    stale_ticks: u64,
    first_use: &FirstUse,
    trace: Vec<TracePoint>,
) -> TrialOutcome {
    let success = m.drawn_m >= world.success_length_m;
    TrialOutcome {
        angle_deg,
        seed,
        draws,
        drawn_m: m.drawn_m,
        success,
        clean: success
            && safety_stops == 0
            && m.stray_m == 0.0
            && m.after_line
                .is_none_or(|(farthest, _)| farthest <= EXCURSION_M),
        stray_m: m.stray_m,
        arc_deg: (world.edge == EdgeKind::Protractor)
            .then(|| (m.drawn_m / world.protractor_radius_m).to_degrees()),
        line_end_s: m.line_end.map(|k| (k + 1) as f64 * period_s),
        after_line_distance_m: m.after_line.map(|a| a.0),
        after_line_stray_m: m.after_line.map(|a| a.1),
        safety_stops,
        stale_ticks,
        command_delay_ms: spread_ms(&first_use.ns),
        commands_off_tick: (!first_use.ns.is_empty()).then_some(first_use.off_tick),
        interventions: None,
        takeovers: None,
        corrections: Vec::new(),
        trace,
    }
}

/// The control mode that runs `runner`'s model.
fn mode_of(runner: &PolicyRunner) -> ControlMode {
    match runner.policy().metadata().model_kind {
        model_kind::TORQUE_REFERENCE => ControlMode::AutonomousModel1,
        _ => ControlMode::AutonomousModel2,
    }
}

/// Over `samples` (from the line's end on): the tip's largest distance from the edge's foot,
/// height above the paper included, and the length of marks farther than the tolerance (m).
fn after_line(edge: &Edge, world: &WorldConfig, samples: &[([f64; 3], bool)]) -> (f64, f64) {
    let mut farthest = 0.0f64;
    let mut stray = 0.0;
    for (i, (tip, marking)) in samples.iter().enumerate() {
        let beside = edge.distance([tip[0], tip[1]]);
        let height = (tip[2] - world.paper_height_m).max(0.0);
        farthest = farthest.max(beside.hypot(height));
        if let Some((prev, was_marking)) = i.checked_sub(1).map(|j| samples[j]) {
            if *marking && was_marking && beside > world.edge_tolerance_m {
                stray += (tip[0] - prev[0]).hypot(tip[1] - prev[1]);
            }
        }
    }
    (farthest, stray)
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
