//! An autonomous run recorded by the logger, turned into the same [`TrialOutcome`] the
//! virtual-time trials give, so real-time runs are measured and drawn the same way: the pencil
//! path from the simulator's ground truth, the forces from the control states and the policy
//! command each state says control used (`policy_seq`; for a chunked policy, the newest chunk
//! covering the tick, its command there standing for the blend in the force trace).

use crate::trial::{
    commanded_torque, measure, outcome as trial_outcome, tip_force, TracePoint, TrialOutcome,
};
use device::sim::kinematics::Kinematics;
use logger::reader::Episode;
use shared::config::Config;
use shared::frames::{PolicyChunk, PolicyCommand};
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
    // state used is the newest with its number that had arrived by then. Chunks (model 3) are
    // numbered apart: in a run that swapped between the kinds, the newer of the two wins.
    let period_ns = shared::units::nanos_from_seconds(config.control.period_s);
    let mut by_seq: HashMap<u64, Vec<Used<'_>>> = HashMap::new();
    for p in &episode.policy_commands {
        by_seq.entry(p.header.seq).or_default().push(Used {
            command: *p,
            chunk: None,
        });
    }
    for c in &episode.policy_chunks {
        by_seq.entry(c.header.seq).or_default().push(Used {
            command: as_command(c, period_ns),
            chunk: Some(c),
        });
    }
    for copies in by_seq.values_mut() {
        copies.sort_by_key(|u| u.command.header.stamp_ns);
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
                    .find(|u| u.command.header.stamp_ns <= t.header.stamp_ns)
                    .map(|u| u.at(s.header.seq))
            })
        });
        let (force_command, force_response) = match state {
            Some(s) => {
                let q = s.slave.angle;
                let tau = command.as_ref().map_or([0.0; 3], commanded_torque);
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
                .find(|u| u.command.header.stamp_ns <= s.header.stamp_ns + COPY_SLACK_NS)
        });
        if let Some(u) = used {
            delays.used(&u.command, s.header.seq, s.header.stamp_ns);
        }
    }
    let stale_ticks = episode
        .control_states
        .iter()
        .filter(|s| s.flags & shared::frames::control_flags::POLICY_STALE != 0)
        .count() as u64;
    let safety_stops = spans_begun(
        &episode.control_states,
        shared::frames::control_flags::ENVELOPE_STOP,
    ) as u64;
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

/// How many spans of consecutive states with `flag` set begin after the first state (a safety
/// stop, an operator's intervention).
pub fn spans_begun(states: &[shared::frames::ControlState], flag: u32) -> usize {
    states
        .windows(2)
        .filter(|w| w[1].flags & flag != 0 && w[0].flags & flag == 0)
        .count()
}

/// How long after a state's stamp control may have read the command it used: its tick starts
/// after the sample's stamp, late on a stalled host (ns).
const COPY_SLACK_NS: u64 = 5_000_000;

/// A command of the log as a state may have used it: a single command, or a chunk's.
struct Used<'a> {
    /// The command (a chunk's: its first row, due at its start, as control's blend gives it).
    command: PolicyCommand,
    chunk: Option<&'a PolicyChunk>,
}

impl Used<'_> {
    /// The command at control tick `tick`: a chunk's interpolated there.
    fn at(&self, tick: u64) -> PolicyCommand {
        let mut c = self.command;
        if let Some(v) = self
            .chunk
            .and_then(|k| control::chunk_blend::value_at(k, tick))
        {
            c.values = v;
        }
        c
    }
}

/// A chunk as the command control's blend reports for it (`ChunkBlend::command_at`).
fn as_command(c: &PolicyChunk, period_ns: u64) -> PolicyCommand {
    PolicyCommand {
        header: c.header,
        state_seq: c.state_seq,
        state_stamp_ns: c.state_stamp_ns,
        due_ns: control::chunk_blend::start_ns(c, period_ns),
        expiry_ns: c.expiry_ns,
        model_hash: c.model_hash,
        model_kind: shared::frames::model_kind::MASTER_COMMAND,
        reserved: 0,
        values: c.values[0],
    }
}
