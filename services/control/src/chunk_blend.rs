//! Turns overlapping *chunks* of policy commands into one command per control tick: the
//! runtime side of a chunked policy (issue 30's model 3, ACT's action chunks), which predicts
//! the next K commands every policy period instead of one.
//!
//! Each chunk holds K commands (for the master: angle, velocity, reaction torque per joint, or
//! any 9 values), one per policy step of `step_ticks` control ticks, the first for the chunk's
//! `first_tick`. At a tick, every chunk that covers it gives its value there, linearly
//! interpolated between the two policy steps around the tick (so the reference moves every
//! tick, not once a policy step), and the values are averaged with ACT's temporal-ensembling
//! weights `exp(-m * i)`, `i = 0` the oldest chunk still covering the tick, each times a fade:
//! a chunk's weight rises linearly over the policy step from the first tick it counts at (its
//! first tick, or the tick it arrived at if it came late; from `1 / step_ticks` there) and falls
//! over its last step before its end or its expiry, whichever comes first. So
//! no chunk enters or leaves the mean at once: where one begins or ends to count, the reference
//! moves by at most the chunks' disagreement over one policy step, as interpolating between two
//! commands that far apart would, and not by a share of it in one tick. A chunk past its
//! expiry (the tick's stamp beyond `expiry_ns`) gives nothing; a tick no live chunk covers gets
//! nothing, and control holds, as it does for an expired single command.
//!
//! Pure and fixed-size: no clock (the tick's number and stamp are passed in), no allocation.

use crate::policy_schedule::PolicySchedule;
use shared::frames::{model_kind, FrameHeader, PolicyChunk, PolicyCommand, MAX_CHUNK_STEPS};
use shared::units::Nanos;

/// Commands in a chunk at most.
pub const MAX_STEPS: usize = MAX_CHUNK_STEPS;
/// Chunks kept at most; a newer one replaces the oldest when all are taken (a chunk of 10
/// commands every policy step covers 10 policy steps, and expires sooner at 100 Hz).
pub const MAX_CHUNKS: usize = 16;

/// One chunk, as the inference process publishes it: `len` commands, `step_ticks` ticks apart,
/// the first for `first_tick`, with the policy step that made it in its header.
pub type Chunk = PolicyChunk;

/// The last tick `chunk` covers.
pub fn last_tick(chunk: &Chunk) -> u64 {
    chunk.first_tick + (u64::from(chunk.len).max(1) - 1) * chunk.step_ticks
}

/// The moment of `chunk`'s first command: its input's stamp plus the ticks from its input to
/// its first tick, at `period_ns` a tick.
pub fn start_ns(chunk: &Chunk, period_ns: Nanos) -> Nanos {
    let ticks = chunk.first_tick.saturating_sub(chunk.state_seq);
    chunk
        .state_stamp_ns
        .saturating_add(ticks.saturating_mul(period_ns))
}

/// `chunk`'s value at `tick`, interpolated between the commands around it; none outside it.
pub fn value_at(chunk: &Chunk, tick: u64) -> Option<[f64; 9]> {
    if chunk.len == 0 || tick < chunk.first_tick || tick > last_tick(chunk) {
        return None;
    }
    let offset = tick - chunk.first_tick;
    let step = chunk.step_ticks.max(1);
    let i = (offset / step) as usize;
    let frac = (offset % step) as f64 / step as f64;
    let a = &chunk.values[i];
    if frac == 0.0 {
        return Some(*a);
    }
    let b = &chunk.values[i + 1];
    let mut v = [0.0; 9];
    for k in 0..9 {
        v[k] = a[k] + (b[k] - a[k]) * frac;
    }
    Some(v)
}

/// Why a chunk was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ChunkError {
    /// No command, or more than [`MAX_STEPS`].
    #[error("a chunk holds 1 to {MAX_STEPS} commands, not {0}")]
    Length(usize),
    /// Commands zero ticks apart.
    #[error("a chunk's commands must be at least one control tick apart")]
    ZeroStep,
    /// A value is NaN or infinite.
    #[error("command {step} of the chunk holds a non-finite value")]
    NonFinite {
        /// The command's index in the chunk.
        step: usize,
    },
}

/// The chunks received and still of use, and the ensembling weight.
#[derive(Debug, Clone)]
pub struct ChunkBlend {
    /// Kept chunks, oldest first (by arrival); `None` is a free slot at the end.
    chunks: [Option<Chunk>; MAX_CHUNKS],
    /// The first tick each kept chunk counts at: its first, or the next after its arrival.
    counted_from: [u64; MAX_CHUNKS],
    /// ACT's `m`: weight `exp(-m * i)`, `i = 0` the oldest chunk covering the tick.
    decay: f64,
    /// The control period (ns): a chunk fades out over its last policy step before expiry.
    period_ns: Nanos,
}

impl ChunkBlend {
    /// An empty blend with ACT's weight decay `decay` (ACT used 0.01; 0 is a plain mean) for a
    /// loop ticking every `period_ns`.
    pub fn new(decay: f64, period_ns: Nanos) -> Self {
        Self {
            chunks: [None; MAX_CHUNKS],
            counted_from: [0; MAX_CHUNKS],
            decay: if decay.is_finite() {
                decay.max(0.0)
            } else {
                0.0
            },
            period_ns: period_ns.max(1),
        }
    }

    /// The fade of `chunk` at `tick` stamped `now_ns`, in (0, 1]: rising over the policy step
    /// from `counted_from` (the first tick it counted at: its first tick, or its arrival if it
    /// came later), falling over its last before its end or its expiry.
    fn fade(&self, chunk: &Chunk, counted_from: u64, tick: u64, now_ns: Nanos) -> f64 {
        let step = chunk.step_ticks.max(1) as f64;
        let since_start = (tick.saturating_sub(counted_from) + 1) as f64 / step;
        let to_end = (last_tick(chunk) - tick + 1) as f64 / step;
        let to_expiry = (chunk.expiry_ns.saturating_sub(now_ns) + self.period_ns) as f64
            / (step * self.period_ns as f64);
        since_start.min(to_end).min(to_expiry).min(1.0)
    }

    /// Takes in a chunk (checked: its length, step and values) that arrived before control
    /// tick `next_tick`. When every slot is taken the oldest chunk makes room.
    pub fn offer(&mut self, chunk: Chunk, next_tick: u64) -> Result<(), ChunkError> {
        let len = chunk.len as usize;
        if len == 0 || len > MAX_STEPS {
            return Err(ChunkError::Length(len));
        }
        if chunk.step_ticks == 0 {
            return Err(ChunkError::ZeroStep);
        }
        if let Some(step) = chunk.values[..len]
            .iter()
            .position(|v| !v.iter().all(|x| x.is_finite()))
        {
            return Err(ChunkError::NonFinite { step });
        }
        if self.chunks[MAX_CHUNKS - 1].is_some() {
            self.chunks.rotate_left(1);
            self.counted_from.rotate_left(1);
            self.chunks[MAX_CHUNKS - 1] = None;
        }
        let free = self
            .chunks
            .iter()
            .position(Option::is_none)
            .expect("a slot was made free");
        self.counted_from[free] = chunk.first_tick.max(next_tick);
        self.chunks[free] = Some(chunk);
        Ok(())
    }

    /// The blended command for control tick `tick` stamped `now_ns`, or none when no live
    /// chunk covers it. Chunks that ended before the tick, or expired, are forgotten.
    pub fn at(&mut self, tick: u64, now_ns: Nanos) -> Option<[f64; 9]> {
        self.forget(tick, now_ns);
        let (mut sum, mut weight) = ([0.0; 9], 0.0);
        let mut i = 0;
        for slot in 0..MAX_CHUNKS {
            // By reference: a chunk is 2.4 kB, and this runs every tick.
            let Some(chunk) = &self.chunks[slot] else {
                continue;
            };
            let Some(v) = value_at(chunk, tick) else {
                continue;
            };
            let w = (-self.decay * i as f64).exp()
                * self.fade(chunk, self.counted_from[slot], tick, now_ns);
            for k in 0..9 {
                sum[k] += w * v[k];
            }
            weight += w;
            i += 1;
        }
        (weight > 0.0).then(|| sum.map(|s| s / weight))
    }

    /// [`ChunkBlend::at`] as the master command control applies at the tick: model 2's kind,
    /// with the identity, expiry and input of the newest chunk that covers the tick, so
    /// control's law, its freshness rule and the safety envelope treat it as any other; its
    /// `due_ns` is that chunk's first moment ([`start_ns`]), so a command's first use can be
    /// checked against it as for single commands.
    pub fn command_at(&mut self, tick: u64, now_ns: Nanos) -> Option<PolicyCommand> {
        let values = self.at(tick, now_ns)?;
        let newest = self
            .chunks
            .iter()
            .rev()
            .flatten()
            .find(|c| value_at(c, tick).is_some())?;
        Some(PolicyCommand {
            header: FrameHeader::new(newest.header.seq, newest.header.stamp_ns),
            state_seq: newest.state_seq,
            state_stamp_ns: newest.state_stamp_ns,
            due_ns: start_ns(newest, self.period_ns),
            expiry_ns: newest.expiry_ns,
            model_hash: newest.model_hash,
            model_kind: model_kind::MASTER_COMMAND,
            reserved: 0,
            values,
        })
    }

    /// Chunks kept.
    pub fn len(&self) -> usize {
        self.chunks.iter().flatten().count()
    }

    /// Whether none is kept.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Forgets every chunk (control restarted, a new episode, or a model swap).
    pub fn clear(&mut self) {
        self.chunks = [None; MAX_CHUNKS];
        self.counted_from = [0; MAX_CHUNKS];
    }

    /// Drops chunks that ended before `tick` or expired by `now_ns`, keeping the order.
    fn forget(&mut self, tick: u64, now_ns: Nanos) {
        let mut n = 0;
        for i in 0..MAX_CHUNKS {
            let live = self.chunks[i]
                .as_ref()
                .is_some_and(|c| last_tick(c) >= tick && c.expiry_ns >= now_ns);
            if live {
                if n != i {
                    self.chunks[n] = self.chunks[i].take();
                    self.counted_from[n] = self.counted_from[i];
                }
                n += 1;
            }
        }
        for slot in n..MAX_CHUNKS {
            self.chunks[slot] = None;
            self.counted_from[slot] = 0;
        }
    }
}

/// Everything a loop running a policy receives from it, and the command of each tick: single
/// commands each used at its moment ([`PolicySchedule`]) and chunks blended ([`ChunkBlend`]).
/// A tick uses the blend when a live chunk covers it, unless a single command newer than the
/// newest such chunk has fallen due (a model of single commands was swapped in: the chunks are
/// forgotten, as a single command older than the chunks is); otherwise the single command in
/// use. So a swap from single commands to chunks
/// keeps the last command until the first chunk's first tick, and a swap back keeps the chunks
/// until the first new command falls due: no tick lacks a command for the swap. The control
/// process, the harness and the virtual-time evaluation all go through this one type.
#[derive(Debug, Clone)]
pub struct PolicyFeed {
    schedule: PolicySchedule,
    chunks: ChunkBlend,
}

impl PolicyFeed {
    /// An empty feed for a loop of period `period_ns`, chunks weighted with `decay`
    /// (`control.chunk_ensemble_decay`).
    pub fn new(period_ns: Nanos, decay: f64) -> Self {
        Self {
            schedule: PolicySchedule::new(period_ns),
            chunks: ChunkBlend::new(decay, period_ns),
        }
    }

    /// Takes in a received single command.
    pub fn offer_command(&mut self, command: PolicyCommand) {
        self.schedule.offer(command);
    }

    /// Takes in a chunk received before control tick `next_tick`; refused, changing nothing,
    /// if it is malformed.
    pub fn offer_chunk(&mut self, chunk: Chunk, next_tick: u64) -> Result<(), ChunkError> {
        self.chunks.offer(chunk, next_tick)
    }

    /// The command for control tick `tick` stamped `stamp_ns` (see the type's rule).
    pub fn at(&mut self, tick: u64, stamp_ns: Nanos) -> Option<PolicyCommand> {
        let single = self.schedule.at(stamp_ns).copied();
        let blended = self.chunks.command_at(tick, stamp_ns);
        match (single, blended) {
            (Some(s), Some(b)) if s.header.stamp_ns > b.header.stamp_ns => {
                self.chunks.clear();
                Some(s)
            }
            (Some(_), Some(b)) => {
                // Superseded by the chunks: never used again.
                self.schedule.forget_current();
                Some(b)
            }
            (single, blended) => blended.or(single),
        }
    }

    /// Forgets every command and chunk (the loop restarted its observers or its tick count).
    pub fn clear(&mut self) {
        self.schedule.clear();
        self.chunks.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// A chunk for `first_tick`, `len` commands `step` ticks apart, joint 0's angle following
    /// `f(tick)` and every other value a copy of it; expiring at `expiry_ms`.
    fn chunk(
        first_tick: u64,
        step: u64,
        len: usize,
        f: impl Fn(u64) -> f64,
        expiry_ms: u64,
    ) -> Chunk {
        let mut values = [[0.0; 9]; MAX_STEPS];
        for (i, v) in values.iter_mut().take(len).enumerate() {
            *v = [f(first_tick + i as u64 * step); 9];
        }
        Chunk {
            header: FrameHeader::new(first_tick, first_tick * MS),
            first_tick,
            step_ticks: step,
            len: len as u32,
            values,
            expiry_ns: expiry_ms * MS,
            ..Chunk::default()
        }
    }

    #[test]
    fn the_tick_command_is_model_2s_kind_from_the_newest_chunk_due_at_its_start() {
        let mut b = ChunkBlend::new(0.0, MS);
        b.offer(chunk(0, 10, 8, |_| 1.0, 1_000), 0).unwrap();
        b.offer(chunk(10, 10, 8, |_| 3.0, 900), 0).unwrap();
        let c = b.command_at(25, 25 * MS).unwrap();
        assert_eq!(c.model_kind, model_kind::MASTER_COMMAND);
        // The helper's chunks read state 0, stamped 0: the newest starts at tick 10.
        assert_eq!(
            (c.due_ns, c.expiry_ns, c.header.seq),
            (10 * MS, 900 * MS, 10)
        );
        assert_eq!(c.values, [2.0; 9]);
        assert!(b.command_at(200, 200 * MS).is_none());
    }

    #[test]
    fn one_chunk_is_interpolated_between_its_steps() {
        let mut b = ChunkBlend::new(0.01, MS);
        b.offer(chunk(100, 10, 5, |t| t as f64, 1_000), 0).unwrap();
        assert_eq!(b.at(99, 0), None, "before the chunk");
        for tick in 100..=140 {
            let v = b.at(tick, tick * MS).unwrap()[0];
            assert!((v - tick as f64).abs() < 1e-9, "tick {tick}: {v}");
        }
        assert_eq!(b.at(141, 141 * MS), None, "after its last command: hold");
        assert!(b.is_empty(), "an ended chunk is forgotten");
    }

    #[test]
    fn overlapping_chunks_are_weighted_oldest_first() {
        let mut b = ChunkBlend::new(1.0, MS);
        b.offer(chunk(0, 10, 8, |_| 1.0, 1_000), 0).unwrap();
        b.offer(chunk(10, 10, 8, |_| 2.0, 1_000), 0).unwrap();
        // Tick 5: only the first covers it.
        assert_eq!(b.at(5, 0).unwrap()[0], 1.0);
        // Tick 20: both, weights 1 and e^-1.
        let w = (-1.0f64).exp();
        let expected = (1.0 + 2.0 * w) / (1.0 + w);
        assert!((b.at(20, 0).unwrap()[0] - expected).abs() < 1e-12);
        // A plain mean at decay 0.
        let mut m = ChunkBlend::new(0.0, MS);
        m.offer(chunk(0, 10, 8, |_| 1.0, 1_000), 0).unwrap();
        m.offer(chunk(10, 10, 8, |_| 2.0, 1_000), 0).unwrap();
        assert_eq!(m.at(20, 0).unwrap()[0], 1.5);
    }

    /// A policy every 10 ticks whose chunks disagree with one another by up to 1 (each predicts
    /// the same ramp shifted by its own offset in [-0.5, 0.5]). Put in charge at once, each new
    /// chunk steps the reference by its disagreement with the last; blended, with each chunk
    /// fading in over its first step and out over its last, the reference moves no more in a
    /// tick than interpolating between two commands that far apart, one policy step apart,
    /// would move it (the disagreement over 10 ticks), plus the ramp.
    #[test]
    fn a_new_chunk_brings_no_step_into_the_reference() {
        let (step, len, slope) = (10u64, 10usize, 0.001);
        // Offsets from a fixed linear congruential sequence.
        let mut state = 12345u64;
        let mut offsets = Vec::new();
        for _ in 0..40 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            offsets.push((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
        }
        let largest_step = |blend: bool| {
            let mut b = ChunkBlend::new(0.01, MS);
            let (mut previous, mut largest) = (None::<f64>, 0.0f64);
            for tick in 0..400u64 {
                if tick % step == 0 {
                    let shift = offsets[(tick / step) as usize];
                    if !blend {
                        b.clear();
                    }
                    b.offer(
                        chunk(tick, step, len, move |t| slope * t as f64 + shift, 10_000),
                        0,
                    )
                    .unwrap();
                }
                let v = b.at(tick, tick * MS).unwrap()[0];
                // From tick 100 on, once ten chunks cover every tick.
                if let Some(p) = previous.filter(|_| tick >= 100) {
                    largest = largest.max((v - p).abs());
                }
                previous = Some(v);
            }
            largest
        };
        let (blended, alone) = (largest_step(true), largest_step(false));
        let disagreement = offsets.iter().copied().fold(f64::MIN, f64::max)
            - offsets.iter().copied().fold(f64::MAX, f64::min);
        assert!(
            alone > 0.5,
            "the chunks disagree by {alone} at most: no test"
        );
        let interpolation = disagreement / step as f64 + slope;
        assert!(
            blended <= interpolation,
            "the blended reference stepped by {blended}, more than interpolation's {interpolation} (each chunk alone: {alone})"
        );
        assert!(blended > slope * 0.5, "it moved");
    }

    #[test]
    fn a_chunk_fades_in_over_its_first_step_and_out_before_its_expiry() {
        let mut b = ChunkBlend::new(0.0, MS);
        b.offer(chunk(0, 10, 10, |_| 0.0, 1_000), 0).unwrap();
        b.offer(chunk(10, 10, 10, |_| 1.0, 55), 0).unwrap();
        // Its first tick: weight 1/10 beside 1.
        let at = |b: &mut ChunkBlend, tick: u64| b.at(tick, tick * MS).unwrap()[0];
        assert!((at(&mut b, 10) - 0.1 / 1.1).abs() < 1e-12);
        assert!((at(&mut b, 14) - 0.5 / 1.5).abs() < 1e-12);
        assert_eq!(at(&mut b, 19), 0.5);
        // 55 ms expiry: from 45 ms its weight falls, 1/10 at the expiry's tick itself.
        assert_eq!(at(&mut b, 45), 0.5);
        assert!((at(&mut b, 50) - 0.6 / 1.6).abs() < 1e-12);
        assert!((at(&mut b, 55) - 0.1 / 1.1).abs() < 1e-12);
        assert_eq!(at(&mut b, 56), 0.0, "expired");
        // Towards the end of what it covers (tick 90), the first one fades too: alone, its
        // value is used whatever its weight.
        assert_eq!(at(&mut b, 90), 0.0);
    }

    #[test]
    fn a_chunk_that_arrives_late_fades_in_from_its_arrival() {
        let mut b = ChunkBlend::new(0.0, MS);
        b.offer(chunk(0, 10, 10, |_| 0.0, 1_000), 0).unwrap();
        let at = |b: &mut ChunkBlend, tick: u64| b.at(tick, tick * MS).unwrap()[0];
        assert_eq!(at(&mut b, 24), 0.0);
        // For tick 10 on, but offered at tick 25: weight 1/10 there, as on time at its first.
        b.offer(chunk(10, 10, 10, |_| 1.0, 1_000), 25).unwrap();
        assert!((at(&mut b, 25) - 0.1 / 1.1).abs() < 1e-12);
        assert_eq!(at(&mut b, 34), 0.5);
    }

    #[test]
    fn an_expired_chunk_gives_nothing_and_the_tick_falls_back_to_hold() {
        let mut b = ChunkBlend::new(0.01, MS);
        b.offer(chunk(0, 10, 10, |_| 3.0, 50), 0).unwrap();
        assert_eq!(b.at(40, 40 * MS).unwrap()[0], 3.0);
        assert_eq!(
            b.at(51, 51 * MS),
            None,
            "expired at 50 ms though it covers tick 51"
        );
        assert!(b.is_empty());
        // A fresh one is used again.
        b.offer(chunk(60, 10, 10, |_| 4.0, 200), 0).unwrap();
        assert_eq!(b.at(60, 60 * MS).unwrap()[0], 4.0);
    }

    #[test]
    fn bad_chunks_are_refused_and_change_nothing() {
        let mut b = ChunkBlend::new(0.01, MS);
        b.offer(chunk(0, 10, 4, |_| 1.0, 1_000), 0).unwrap();
        let mut nan = chunk(0, 10, 4, |_| 9.0, 1_000);
        nan.values[2][4] = f64::NAN;
        assert_eq!(b.offer(nan, 0), Err(ChunkError::NonFinite { step: 2 }));
        assert_eq!(
            b.offer(chunk(0, 0, 4, |_| 9.0, 1_000), 0),
            Err(ChunkError::ZeroStep)
        );
        let mut long = chunk(0, 10, 4, |_| 9.0, 1_000);
        long.len = MAX_STEPS as u32 + 1;
        assert_eq!(b.offer(long, 0), Err(ChunkError::Length(MAX_STEPS + 1)));
        long.len = 0;
        assert_eq!(b.offer(long, 0), Err(ChunkError::Length(0)));
        assert_eq!(b.len(), 1);
        assert_eq!(b.at(10, 0).unwrap()[0], 1.0);
        // A NaN past the chunk's length is not looked at.
        let mut tail = chunk(0, 10, 4, |_| 1.0, 1_000);
        tail.values[10][0] = f64::NAN;
        assert_eq!(b.offer(tail, 0), Ok(()));
    }

    #[test]
    fn when_every_slot_is_taken_the_oldest_chunk_makes_room() {
        let mut b = ChunkBlend::new(0.0, MS);
        for k in 0..MAX_CHUNKS as u64 + 2 {
            b.offer(chunk(0, 1, 20, move |_| k as f64, 1_000), 0)
                .unwrap();
        }
        assert_eq!(b.len(), MAX_CHUNKS);
        // Chunks 2..=9 remain: their mean.
        let mean = (2..MAX_CHUNKS as u64 + 2).sum::<u64>() as f64 / MAX_CHUNKS as f64;
        assert_eq!(b.at(5, 0).unwrap()[0], mean);
        b.clear();
        assert_eq!(b.at(5, 0), None);
    }

    fn single(seq: u64, stamp_ms: u64, due_ms: u64, value: f64) -> PolicyCommand {
        PolicyCommand {
            header: FrameHeader::new(seq, stamp_ms * MS),
            due_ns: due_ms * MS,
            expiry_ns: (due_ms + 100) * MS,
            model_kind: model_kind::MASTER_COMMAND,
            values: [value; 9],
            ..PolicyCommand::default()
        }
    }

    #[test]
    fn a_swap_between_single_commands_and_chunks_leaves_no_tick_without_a_command() {
        let mut f = PolicyFeed::new(MS, 0.01);
        // Model 2's command, made at 19 ms for 39 ms.
        f.offer_command(single(0, 19, 39, 1.0));
        assert!(f.at(38, 38 * MS).is_none(), "not due yet");
        assert_eq!(f.at(39, 39 * MS).unwrap().values[0], 1.0);
        // Swapped to chunks: the first, made at 45 ms, covers ticks 50 to 140. Until then
        // model 2's last command stays in use.
        f.offer_chunk(chunk(50, 10, 10, |_| 2.0, 1_000), 0).unwrap();
        for tick in 40..50 {
            assert_eq!(f.at(tick, tick * MS).unwrap().values[0], 1.0, "tick {tick}");
        }
        for tick in 50..=140 {
            assert_eq!(f.at(tick, tick * MS).unwrap().values[0], 2.0, "tick {tick}");
        }
        // Back to single commands: a command made at 130 ms for 150 ms; the chunk (made at
        // 50 ms in this helper) is used until it falls due, then forgotten.
        f.offer_chunk(chunk(100, 10, 10, |_| 3.0, 1_000), 0)
            .unwrap();
        f.offer_command(single(1, 130, 150, 4.0));
        for tick in 141..150 {
            assert_eq!(f.at(tick, tick * MS).unwrap().values[0], 3.0, "tick {tick}");
        }
        for tick in 150..250 {
            assert_eq!(f.at(tick, tick * MS).unwrap().values[0], 4.0, "tick {tick}");
        }
        f.clear();
        assert!(f.at(250, 250 * MS).is_none());
    }

    #[test]
    fn an_older_single_command_does_not_displace_the_chunks() {
        let mut f = PolicyFeed::new(MS, 0.01);
        f.offer_command(single(0, 5, 25, 1.0));
        f.offer_chunk(chunk(20, 10, 10, |_| 2.0, 1_000), 0).unwrap();
        // The command falls due at 25 ms, while the chunk (made at 20 ms) covers the ticks.
        for tick in 20..=110 {
            assert_eq!(f.at(tick, tick * MS).unwrap().values[0], 2.0, "tick {tick}");
        }
        // After the chunk nothing: the older command was superseded, control holds.
        assert!(f.at(111, 111 * MS).is_none());
    }
}
