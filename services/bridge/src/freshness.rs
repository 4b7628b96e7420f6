//! Freshness across machines: how a policy command computed on another machine gets an expiry
//! in this machine's clock that no clock offset, delay, loss or partition can stretch. Pure
//! functions and plain data, no clock or I/O: the bridge passes the time in.
//!
//! The two machines' `CLOCK_MONOTONIC` are unrelated (each counts from its own boot), so the
//! expiry the inference process writes, in its own clock, means nothing on the lab PC. The
//! design:
//!
//! 1. The lab's bridge remembers, for each control state it exports, the stamp that state
//!    carries (the device sample's time, in the lab's clock): a [`StateRing`] of the last
//!    [`RING`] states by sequence number.
//! 2. The policy host's bridge remembers the same for each state it imports (the stamps as
//!    they were sent, unchanged). When the inference process publishes a command answering
//!    state `N` (`PolicyCommand::state_seq`), its bridge attaches [`Answers`]: `N` and the
//!    lab's stamp of `N`, echoed back. The inference process itself is unchanged.
//! 3. On arrival, the lab's bridge ([`restamp_command`]) accepts the command only if `N` is
//!    in its ring with exactly that stamp (so a command can answer only a state this lab
//!    published in this control run: after a control restart, a command about an earlier
//!    run's state `N` does not match the new run's `N`), and gives it the expiry
//!    `stamp(N) + min(lifetime, bridge.command_max_age_s)`, where `lifetime` is the command's
//!    own `expiry_ns - header.stamp_ns`, a duration, in which any offset cancels. A command
//!    already past that expiry on arrival is refused and counted. Its `state_stamp_ns` becomes
//!    `stamp(N)` and its `due_ns` (the moment it is for) `stamp(N) + (due_ns - state_stamp_ns)`:
//!    the model's horizon, another duration, after the lab's own stamp of the state, so control
//!    applies it at the same tick as when inference runs on the lab PC.
//!
//! Everything is measured from the lab's own stamp of the state the command answers, in the
//! lab's clock: both network legs, the policy's wait for its period and its compute time all
//! count against the command's age, and a command held back by a partition arrives already
//! expired. With the defaults, a command is used until 60 ms after the state it answers, in
//! the lab's clock, as with inference on the lab PC (60 ms after its step, which reads a state
//! under 1 ms old).
//!
//! Every other imported frame is re-stamped on arrival: its `header.stamp_ns` becomes the
//! arrival time in this machine's clock ([`restamp_header`]; a model status's `since_ns` keeps
//! its distance to the stamp, [`restamp_model_status`]).

use shared::frames::{ControlState, FrameHeader, PolicyCommand};
use shared::model_frames::ModelStatus;
use shared::units::Nanos;

/// Control states remembered: one second at 1 kHz, far more than any usable command's age.
pub const RING: usize = 1024;

/// The last [`RING`] control states' stamps by sequence number.
#[derive(Debug, Clone)]
pub struct StateRing {
    entries: Vec<(u64, Nanos)>,
    newest: Option<u64>,
}

impl Default for StateRing {
    fn default() -> Self {
        Self::new()
    }
}

impl StateRing {
    /// An empty ring.
    pub fn new() -> Self {
        Self {
            entries: vec![(u64::MAX, 0); RING],
            newest: None,
        }
    }

    /// Remembers control state `seq` stamped `stamp_ns`. A sequence number that goes back
    /// means control restarted: everything remembered of the earlier run is forgotten, and
    /// `true` is returned.
    pub fn record(&mut self, seq: u64, stamp_ns: Nanos) -> bool {
        let restarted = self.newest.is_some_and(|n| seq < n);
        if restarted {
            self.entries.fill((u64::MAX, 0));
        }
        self.entries[(seq % RING as u64) as usize] = (seq, stamp_ns);
        if restarted || self.newest.is_none_or(|n| seq > n) {
            self.newest = Some(seq);
        }
        restarted
    }

    /// Remembers `state`.
    pub fn record_state(&mut self, state: &ControlState) -> bool {
        self.record(state.header.seq, state.header.stamp_ns)
    }

    /// The stamp of state `seq`, if it is among the last [`RING`] remembered.
    pub fn stamp_of(&self, seq: u64) -> Option<Nanos> {
        let (s, stamp) = self.entries[(seq % RING as u64) as usize];
        (s == seq).then_some(stamp)
    }

    /// What a command answering state `seq` carries, if that state is remembered.
    pub fn answers(&self, seq: u64) -> Option<Answers> {
        self.stamp_of(seq).map(|stamp| Answers {
            state_seq: seq,
            state_stamp_ns: stamp,
        })
    }
}

/// The control state a policy command answers, as the lab stamped it: the zenoh attachment of
/// every exported policy command (16 bytes, little-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Answers {
    /// `header.seq` of the control state.
    pub state_seq: u64,
    /// Its `header.stamp_ns`, in the clock of the machine that runs control (ns).
    pub state_stamp_ns: Nanos,
}

impl Answers {
    /// Size on the wire.
    pub const BYTES: usize = 16;

    /// The attachment bytes.
    pub fn to_bytes(self) -> [u8; Self::BYTES] {
        let mut out = [0u8; Self::BYTES];
        out[..8].copy_from_slice(&self.state_seq.to_le_bytes());
        out[8..].copy_from_slice(&self.state_stamp_ns.to_le_bytes());
        out
    }

    /// Reads an attachment; `None` unless it is exactly [`Answers::BYTES`] long.
    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        let b: &[u8; Self::BYTES] = bytes.try_into().ok()?;
        let (seq, stamp) = b.split_at(8);
        Some(Self {
            state_seq: u64::from_le_bytes(seq.try_into().ok()?),
            state_stamp_ns: u64::from_le_bytes(stamp.try_into().ok()?),
        })
    }
}

/// Why an imported policy command was not published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// It carries no (or a malformed) [`Answers`] attachment.
    NoAnswers,
    /// The attachment names another state than the command's own `state_seq`.
    Inconsistent,
    /// It answers a state this machine did not publish, or no longer remembers, or that
    /// carried another stamp (an earlier control run).
    UnknownState,
    /// It was past its expiry on arrival: `age_ns` after the state it answers.
    Stale {
        /// From the state's stamp to the arrival (ns).
        age_ns: u64,
    },
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::NoAnswers => write!(f, "no answered-state attachment"),
            Refusal::Inconsistent => write!(f, "attachment and command name different states"),
            Refusal::UnknownState => write!(f, "answers no control state published here"),
            Refusal::Stale { age_ns } => {
                write!(f, "stale on arrival ({:.1} ms)", *age_ns as f64 / 1e6)
            }
        }
    }
}

/// An imported command made usable in this machine's clock, and its age on arrival.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Restamped {
    /// The command with `header.stamp_ns` the arrival time and `expiry_ns` as described in the
    /// module documentation, both in this machine's clock.
    pub command: PolicyCommand,
    /// From the stamp of the state it answers to the arrival (ns).
    pub age_ns: u64,
}

/// Judges an imported policy command (see the module documentation) at `now_ns`, this
/// machine's time of arrival. `max_age_ns` is `bridge.command_max_age_s`.
pub fn restamp_command(
    command: &PolicyCommand,
    answers: Option<Answers>,
    ring: &StateRing,
    max_age_ns: u64,
    now_ns: Nanos,
) -> Result<Restamped, Refusal> {
    let answers = answers.ok_or(Refusal::NoAnswers)?;
    if answers.state_seq != command.state_seq {
        return Err(Refusal::Inconsistent);
    }
    let stamp = ring
        .stamp_of(answers.state_seq)
        .filter(|s| *s == answers.state_stamp_ns)
        .ok_or(Refusal::UnknownState)?;
    let lifetime = command.expiry_ns.saturating_sub(command.header.stamp_ns);
    let expiry = stamp.saturating_add(lifetime.min(max_age_ns));
    let age_ns = now_ns.saturating_sub(stamp);
    if now_ns >= expiry {
        return Err(Refusal::Stale { age_ns });
    }
    let mut out = *command;
    out.header.stamp_ns = now_ns;
    out.expiry_ns = expiry;
    out.due_ns = stamp.saturating_add(command.due_ns.saturating_sub(command.state_stamp_ns));
    out.state_stamp_ns = stamp;
    Ok(Restamped {
        command: out,
        age_ns,
    })
}

/// `header` with the arrival time `now_ns` (this machine's clock) as its stamp.
pub fn restamp_header(header: &FrameHeader, now_ns: Nanos) -> FrameHeader {
    FrameHeader {
        stamp_ns: now_ns,
        ..*header
    }
}

/// A model status re-stamped on arrival: `since_ns` keeps its distance before the stamp.
pub fn restamp_model_status(status: &ModelStatus, now_ns: Nanos) -> ModelStatus {
    let running_for = status.header.stamp_ns.saturating_sub(status.since_ns);
    ModelStatus {
        header: restamp_header(&status.header, now_ns),
        since_ns: now_ns.saturating_sub(running_for),
        ..*status
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frames::model_kind;

    const MS: u64 = 1_000_000;

    /// The policy host's clock is the lab's plus `offset` (ns, either sign).
    fn remote(lab_ns: u64, offset: i64) -> u64 {
        (lab_ns as i64 + offset) as u64
    }

    /// A command the inference process made at `step_lab` (lab time) for state `seq`, with
    /// its own 60 ms expiry in its own clock; the state arrived there 2 ms before the step, and
    /// the command is for 20 ms after that arrival (the model's horizon).
    fn command(seq: u64, step_lab: u64, offset: i64) -> PolicyCommand {
        let step = remote(step_lab, offset);
        PolicyCommand {
            header: FrameHeader::new(7, step),
            state_seq: seq,
            state_stamp_ns: step - 2 * MS,
            due_ns: step + 18 * MS,
            expiry_ns: step + 60 * MS,
            model_kind: model_kind::MASTER_COMMAND,
            ..PolicyCommand::default()
        }
    }

    /// The lab's ring with states 0..2000, state k stamped at 1 s + k ms.
    fn ring() -> StateRing {
        let mut r = StateRing::new();
        for k in 0..2000 {
            r.record(k, 1_000 * MS + k * MS);
        }
        r
    }

    fn stamp(k: u64) -> u64 {
        1_000 * MS + k * MS
    }

    #[test]
    fn the_expiry_is_the_answered_states_stamp_plus_the_lifetime_whatever_the_offset() {
        let r = ring();
        for offset in [-50 * MS as i64, 0, 50 * MS as i64, 3_600_000 * MS as i64] {
            // State 1990 answered after 3 ms, arriving 12 ms after its stamp.
            let c = command(1990, stamp(1990) + 3 * MS, offset);
            let a = r.answers(1990);
            let out = restamp_command(&c, a, &r, 60 * MS, stamp(1990) + 12 * MS).unwrap();
            assert_eq!(
                out.command.expiry_ns,
                stamp(1990) + 60 * MS,
                "offset {offset}"
            );
            assert_eq!(out.command.header.stamp_ns, stamp(1990) + 12 * MS);
            // For the horizon after the lab's own stamp of the state, as if run on the lab PC.
            assert_eq!(out.command.state_stamp_ns, stamp(1990), "offset {offset}");
            assert_eq!(out.command.due_ns, stamp(1990) + 20 * MS, "offset {offset}");
            assert_eq!(out.age_ns, 12 * MS);
            assert_eq!(out.command.values, c.values);
        }
    }

    #[test]
    fn the_remote_expiry_itself_would_be_wrong_by_the_offset() {
        // What control would judge if the command crossed unchanged: with the policy host's
        // clock 50 ms ahead, a command 100 ms old still looks fresh; 50 ms behind, a command
        // 15 ms old already looks expired.
        let ahead = command(1900, stamp(1900) + MS, 50 * MS as i64);
        assert!(stamp(1900) + 100 * MS < ahead.expiry_ns);
        let behind = command(1900, stamp(1900) + MS, -50 * (MS as i64));
        assert!(stamp(1900) + 15 * MS >= behind.expiry_ns);
        // Re-stamped, both are judged by the lab's stamp of state 1900.
        let r = ring();
        for c in [ahead, behind] {
            let late = restamp_command(&c, r.answers(1900), &r, 60 * MS, stamp(1900) + 100 * MS);
            assert_eq!(late, Err(Refusal::Stale { age_ns: 100 * MS }));
            let ok = restamp_command(&c, r.answers(1900), &r, 60 * MS, stamp(1900) + 15 * MS);
            assert!(ok.is_ok());
        }
    }

    #[test]
    fn the_shorter_of_lifetime_and_max_age_counts() {
        let r = ring();
        let mut c = command(1990, stamp(1990), 0);
        let out = restamp_command(&c, r.answers(1990), &r, 30 * MS, stamp(1990) + MS).unwrap();
        assert_eq!(out.command.expiry_ns, stamp(1990) + 30 * MS);
        c.expiry_ns = c.header.stamp_ns + 10 * MS;
        let out = restamp_command(&c, r.answers(1990), &r, 60 * MS, stamp(1990) + MS).unwrap();
        assert_eq!(out.command.expiry_ns, stamp(1990) + 10 * MS);
        // A lifetime of nothing (expiry before the stamp) is stale at once.
        c.expiry_ns = c.header.stamp_ns - 1;
        assert!(matches!(
            restamp_command(&c, r.answers(1990), &r, 60 * MS, stamp(1990)),
            Err(Refusal::Stale { .. })
        ));
    }

    #[test]
    fn commands_without_a_matching_answered_state_are_refused() {
        let r = ring();
        let c = command(1990, stamp(1990), 0);
        let now = stamp(1990) + 5 * MS;
        assert_eq!(
            restamp_command(&c, None, &r, 60 * MS, now),
            Err(Refusal::NoAnswers)
        );
        assert_eq!(
            restamp_command(&c, r.answers(1989), &r, 60 * MS, now),
            Err(Refusal::Inconsistent)
        );
        // A stamp the lab never gave state 1990 (a forged or earlier-run echo).
        let forged = Answers {
            state_seq: 1990,
            state_stamp_ns: now,
        };
        assert_eq!(
            restamp_command(&c, Some(forged), &r, 60 * MS, now),
            Err(Refusal::UnknownState)
        );
        // Older than the ring remembers.
        let old = command(5, stamp(5), 0);
        let a = Answers {
            state_seq: 5,
            state_stamp_ns: stamp(5),
        };
        assert_eq!(
            restamp_command(&old, Some(a), &r, 60 * MS, now),
            Err(Refusal::UnknownState)
        );
    }

    #[test]
    fn a_control_restart_forgets_the_earlier_run() {
        let mut r = ring();
        let before = r.answers(1500).unwrap();
        // Control restarts: its states count from 0 again, with later stamps.
        assert!(r.record(0, stamp(5000)));
        for k in 1..=1600 {
            assert!(!r.record(k, stamp(5000 + k)));
        }
        // A command about the earlier run's state 1500, delivered late, names the new
        // run's 1500 with the old stamp: refused.
        let c = command(1500, before.state_stamp_ns, 0);
        assert_eq!(
            restamp_command(&c, Some(before), &r, 60 * MS, stamp(6501)),
            Err(Refusal::UnknownState)
        );
        assert_eq!(r.stamp_of(1500), Some(stamp(6500)));
        // A repeated sequence number is not a restart.
        assert!(!r.record(1600, stamp(6600)));
    }

    #[test]
    fn answers_round_trip_through_bytes() {
        let a = Answers {
            state_seq: 0x0102_0304_0506_0708,
            state_stamp_ns: u64::MAX - 3,
        };
        assert_eq!(Answers::from_bytes(&a.to_bytes()), Some(a));
        assert_eq!(Answers::from_bytes(&[0u8; 15]), None);
        assert_eq!(Answers::from_bytes(&[0u8; 17]), None);
    }

    #[test]
    fn model_status_keeps_how_long_the_model_ran() {
        // Both clocks well past the model's two seconds of running.
        let sent = remote(stamp(5_000), 50 * MS as i64);
        let s = ModelStatus {
            header: FrameHeader::new(1, sent),
            since_ns: sent - 2_000 * MS,
            ..ModelStatus::default()
        };
        let out = restamp_model_status(&s, stamp(5_000) + 3 * MS);
        assert_eq!(out.header.stamp_ns, stamp(5_000) + 3 * MS);
        assert_eq!(out.header.stamp_ns - out.since_ns, 2_000 * MS);
    }
}
