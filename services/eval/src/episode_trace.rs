//! An autonomous run recorded by the logger, turned into the same [`TrialOutcome`] the
//! virtual-time trials give, so real-time runs are measured and drawn the same way: the pencil
//! path from the simulator's ground truth, the forces from the control states and the policy
//! command each state says control used (`policy_seq`).

use crate::trial::{
    commanded_torque, measure, outcome as trial_outcome, tip_force, TracePoint, TrialOutcome,
};
use device::sim::kinematics::Kinematics;
use logger::reader::Episode;
use shared::config::Config;
use std::collections::HashMap;

/// The outcome of the run in `episode` under `config` (its world is the run's).
pub fn outcome(config: &Config, episode: &Episode, seed: u64) -> TrialOutcome {
    let world = &config.simulator.world;
    let kinematics = Kinematics::from(&config.simulator.kinematics);
    let states: HashMap<u64, usize> = episode
        .control_states
        .iter()
        .enumerate()
        .map(|(i, s)| (s.sample_seq, i))
        .collect();
    let start = episode.sim_truth.first().map_or(0, |t| t.header.stamp_ns);
    // Commands by number; a restarted inference process numbers from 0 again, so the copy a
    // state used is the newest with its number that had arrived by then.
    let mut by_seq: HashMap<u64, Vec<&shared::frames::PolicyCommand>> = HashMap::new();
    for p in &episode.policy_commands {
        by_seq.entry(p.header.seq).or_default().push(p);
    }
    let mut trace = Vec::new();
    for (k, t) in episode.sim_truth.iter().enumerate() {
        if k % 10 != 9 {
            continue;
        }
        let state = states
            .get(&t.header.seq)
            .map(|i| &episode.control_states[*i]);
        let command = state.and_then(|s| {
            by_seq.get(&s.policy_seq).and_then(|copies| {
                copies
                    .iter()
                    .rev()
                    .find(|p| p.header.stamp_ns <= t.header.stamp_ns)
                    .copied()
            })
        });
        let (force_command, force_response) = match state {
            Some(s) => {
                let q = s.slave.angle;
                let tau = command.map_or([0.0; 3], commanded_torque);
                (
                    tip_force(&kinematics, &q, &tau),
                    tip_force(&kinematics, &q, &s.slave.reaction_torque),
                )
            }
            None => ([0.0; 3], [0.0; 3]),
        };
        trace.push(TracePoint {
            time_s: t.header.stamp_ns.saturating_sub(start) as f64 / 1e9,
            tip: t.pencil_tip,
            marking: t.pencil_on_paper != 0,
            on_edge: t.touching_edge != 0,
            force_command,
            force_response,
        });
    }
    let samples: Vec<([f64; 3], bool)> = episode
        .sim_truth
        .iter()
        .map(|t| (t.pencil_tip, t.pencil_on_paper != 0))
        .collect();
    let m = measure(world, &samples);
    // From each command's input to the first state that used it.
    let mut delays = crate::trial::FirstUse::new(config.control.period_s);
    for s in &episode.control_states {
        let used = by_seq.get(&s.policy_seq).and_then(|copies| {
            copies
                .iter()
                .rev()
                .find(|p| p.header.stamp_ns <= s.header.stamp_ns + COPY_SLACK_NS)
        });
        if let Some(p) = used {
            delays.used(p, s.header.seq, s.header.stamp_ns);
        }
    }
    let stale_ticks = episode
        .control_states
        .iter()
        .filter(|s| s.flags & shared::frames::control_flags::POLICY_STALE != 0)
        .count() as u64;
    let safety_stops = episode
        .control_states
        .windows(2)
        .filter(|w| {
            let stop = shared::frames::control_flags::ENVELOPE_STOP;
            w[1].flags & stop != 0 && w[0].flags & stop == 0
        })
        .count() as u64;
    trial_outcome(
        world,
        world.ruler_angle_deg,
        seed,
        None,
        &m,
        config.control.period_s,
        safety_stops,
        stale_ticks,
        &delays,
        trace,
    )
}

/// How long after a state's stamp control may have read the command it used: its tick starts
/// after the sample's stamp, late on a stalled host (ns).
const COPY_SLACK_NS: u64 = 5_000_000;
