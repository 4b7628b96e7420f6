//! When a policy command is used. A command is *for* a moment: its `due_ns`, the stamp of the
//! control state the policy read plus the model's horizon (the paper's policies predict 20 ms
//! ahead, which covers their own latency). Control applies it at the tick nearest that moment
//! (the first tick stamped after `due_ns - period / 2`, so that a tick woken a little earlier
//! or later than its state's tick still counts), and keeps applying it until a newer command
//! falls due; a command that arrives after its moment is used at once, and one that never gets
//! a successor is held until it expires (the controller's own check). The control process,
//! the virtual-time evaluation, the harness and remote runs all go through this one type, so
//! the command the evaluation scores is the command the arms get, at the same tick.
//!
//! Pure and fixed-size: no clock (the tick's stamp is passed in), no allocation.

use shared::frames::PolicyCommand;
use shared::units::Nanos;

/// Commands waiting at most: at a 10 ms policy period and a 20 ms horizon three are in flight;
/// a chunked policy at 1 kHz with its horizon would need more, and keeps the newest.
pub const CAPACITY: usize = 8;

/// The commands received and not yet superseded, and the one in use.
#[derive(Debug, Clone)]
pub struct PolicySchedule {
    /// Waiting commands, not yet due, in no particular order.
    waiting: [Option<PolicyCommand>; CAPACITY],
    /// The command in use: the newest that fell due.
    current: Option<PolicyCommand>,
    /// Half the control period (ns): a command is due at the tick nearest its moment.
    half_period_ns: Nanos,
}

impl PolicySchedule {
    /// An empty schedule for a loop of period `period_ns`.
    pub fn new(period_ns: Nanos) -> Self {
        Self {
            waiting: [None; CAPACITY],
            current: None,
            half_period_ns: period_ns / 2,
        }
    }

    /// Takes in a received command. One that falls due before the command in use (or a
    /// repeat of one already taken) is dropped; when every slot is taken, the command due
    /// soonest makes room, since a newer one will supersede it.
    pub fn offer(&mut self, command: PolicyCommand) {
        if self.current.is_some_and(|c| !newer(&command, &c)) {
            return;
        }
        if self.waiting.iter().flatten().any(|w| *w == command) {
            return;
        }
        let slot = match self.waiting.iter().position(Option::is_none) {
            Some(free) => free,
            None => {
                // Every slot taken: replace the one due soonest (or this one is dropped).
                let (i, soonest) = self
                    .waiting
                    .iter()
                    .enumerate()
                    .filter_map(|(i, w)| w.map(|w| (i, w)))
                    .min_by_key(|(_, w)| w.due_ns)
                    .expect("every slot is taken");
                if command.due_ns <= soonest.due_ns {
                    return;
                }
                i
            }
        };
        self.waiting[slot] = Some(command);
    }

    /// The command to use at the tick stamped `tick_ns`: the newest that has fallen due (its
    /// `due_ns` at most half a period after the tick), which replaces the one in use; the one in
    /// use if none has.
    pub fn at(&mut self, tick_ns: Nanos) -> Option<&PolicyCommand> {
        let horizon = tick_ns.saturating_add(self.half_period_ns);
        for slot in &mut self.waiting {
            if let Some(w) = slot.filter(|w| w.due_ns <= horizon) {
                if self.current.is_none_or(|c| newer(&w, &c)) {
                    self.current = Some(w);
                }
                *slot = None;
            }
        }
        self.current.as_ref()
    }

    /// Commands waiting to fall due.
    pub fn waiting(&self) -> usize {
        self.waiting.iter().flatten().count()
    }

    /// Forgets the command in use (superseded by a chunk); waiting ones still fall due.
    pub fn forget_current(&mut self) {
        self.current = None;
    }

    /// Forgets everything (the control loop restarted its observers, or a new episode).
    pub fn clear(&mut self) {
        self.waiting = [None; CAPACITY];
        self.current = None;
    }
}

/// Whether `a` supersedes `b`: it is due later, or as late and computed later.
fn newer(a: &PolicyCommand, b: &PolicyCommand) -> bool {
    (a.due_ns, a.header.stamp_ns) > (b.due_ns, b.header.stamp_ns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frames::FrameHeader;

    const MS: u64 = 1_000_000;

    /// Command `seq`, computed 1 ms after the state stamped `state` ms, for `due` ms.
    fn command(seq: u64, state: u64, due: u64) -> PolicyCommand {
        PolicyCommand {
            header: FrameHeader::new(seq, (state + 1) * MS),
            state_seq: state,
            state_stamp_ns: state * MS,
            due_ns: due * MS,
            expiry_ns: (due + 60) * MS,
            values: [seq as f64; 9],
            ..PolicyCommand::default()
        }
    }

    fn used(s: &mut PolicySchedule, tick_ms: u64) -> Option<u64> {
        s.at(tick_ms * MS).map(|c| c.header.seq)
    }

    #[test]
    fn a_command_is_used_from_the_tick_its_horizon_names_until_the_next_falls_due() {
        let mut s = PolicySchedule::new(MS);
        // Computed from the state of tick 19, arriving at once, for tick 39.
        s.offer(command(0, 19, 39));
        assert_eq!(used(&mut s, 20), None);
        assert_eq!(used(&mut s, 38), None);
        assert_eq!(used(&mut s, 39), Some(0));
        // The next, from tick 39 for tick 59, arrives while 0 is in use.
        s.offer(command(1, 39, 59));
        assert_eq!(used(&mut s, 40), Some(0));
        assert_eq!(used(&mut s, 58), Some(0));
        assert_eq!(used(&mut s, 59), Some(1));
        assert_eq!(s.waiting(), 0);
    }

    #[test]
    fn the_tick_nearest_the_due_time_counts_whatever_its_wake_up_jitter() {
        let mut s = PolicySchedule::new(MS);
        // Due 0.4 ms after the tick woken at 39 ms (its state's tick woke 0.4 ms late): used
        // at that tick, not one later.
        let mut c = command(0, 19, 39);
        c.due_ns += 400_000;
        s.offer(c);
        assert_eq!(used(&mut s, 38), None);
        assert_eq!(s.at(39 * MS).map(|c| c.header.seq), Some(0));
        // Due 0.6 ms after a tick: the next one.
        let mut s = PolicySchedule::new(MS);
        c.due_ns = 39 * MS + 600_000;
        s.offer(c);
        assert_eq!(used(&mut s, 39), None);
        assert_eq!(used(&mut s, 40), Some(0));
    }

    #[test]
    fn a_command_arriving_after_its_moment_is_used_at_once_and_an_older_one_never() {
        let mut s = PolicySchedule::new(MS);
        s.offer(command(0, 19, 39));
        assert_eq!(used(&mut s, 45), Some(0));
        // Late: due at 59, offered at 70.
        s.offer(command(1, 39, 59));
        assert_eq!(used(&mut s, 70), Some(1));
        // An older command arriving afterwards (reordered) does not replace it.
        s.offer(command(0, 19, 39));
        assert_eq!(used(&mut s, 71), Some(1));
        assert_eq!(s.waiting(), 0);
    }

    #[test]
    fn with_every_slot_taken_the_soonest_makes_room_and_the_rest_keep_their_order() {
        let mut s = PolicySchedule::new(MS);
        for k in 0..CAPACITY as u64 + 3 {
            s.offer(command(k, 10 * k, 10 * k + 20));
        }
        assert_eq!(s.waiting(), CAPACITY);
        // The three due soonest were dropped; the rest fall due in turn.
        assert_eq!(used(&mut s, 49), None);
        assert_eq!(used(&mut s, 50), Some(3));
        assert_eq!(used(&mut s, 60), Some(4));
        assert_eq!(used(&mut s, 1000), Some(CAPACITY as u64 + 2));
        // A repeat of the command in use, or of one waiting, is not taken again.
        let last = CAPACITY as u64 + 2;
        s.offer(command(last, 10 * last, 10 * last + 20));
        s.offer(command(last + 1, 10 * last + 10, 10 * last + 30));
        s.offer(command(last + 1, 10 * last + 10, 10 * last + 30));
        assert_eq!(s.waiting(), 1);
        assert_eq!(used(&mut s, 2000), Some(last + 1));
        assert_eq!(s.waiting(), 0);
        s.clear();
        assert_eq!(used(&mut s, 2000), None);
    }
}
