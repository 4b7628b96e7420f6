//! A witness of the platform's own timing (cyclictest's method): a bare loop that sleeps to
//! absolute deadlines on `CLOCK_MONOTONIC` and does nothing else, run beside the runtime in the
//! same run, on the same CPU as the loop it vouches for and at a real-time priority one above
//! it ([`Settings::beside_loops`]), so that the loop itself can never delay it: what makes the
//! witness late is the host's (a VM's steal time, interrupts, a higher-priority thread).
//!
//! How a verdict uses it ([`Record::excuses`]): a loss of duration D (a stall, skipped ticks,
//! unanswered samples) is the host's only where the witness was itself late by at least D/2 at
//! a moment overlapping it; small hiccups excuse small losses only. A run whose witness was late
//! for more than [`NOISY_SHARE`] of its deadlines ([`Record::noise`]) is not judged at all: the
//! tests run it again, a bounded number of times, and fail if the host never allows a verdict.
//! Benchmarks report the runtime's missed deadlines as a ratio to the witness's.
//!
//! The witness records every wake-up into memory reserved before it starts, so its loop never
//! allocates; [`Record`] answers the questions the verdicts ask afterwards.

use crate::frames::TimingStats;
use crate::timing::Window;
use crate::units::Nanos;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// A wake-up later than this after its deadline counts as late (ns): the threshold the
/// platform notes use (`timing-on-this-vm.md`), well above a healthy wake-up latency and well
/// below a 1 ms period.
pub const LATE_NS: Nanos = 300_000;

/// A witness late for more than this share of its deadlines (late by more than [`LATE_NS`], or
/// skipped) saw a host too noisy to judge a run on: not a pass, not a failure. One priority
/// above the loops, the witnesses here missed 0.01-0.8 % of their deadlines in quiet runs,
/// 4.2 % beside the fault matrix's far too heavy model (quiet otherwise), and 0.6-4.9 % while
/// another session's real-time tests shared the two cores (21 Dec); minutes of heavy steal
/// reached 11 % (docs/faults.md). Excuses are sized to each loss, so this bound only keeps a
/// host late much of the time from passing anything.
pub const NOISY_SHARE: f64 = 0.10;

/// A loss is the host's when the witness was late by at least this share of the loss's own
/// length at a moment overlapping it.
pub const EXCUSE_SHARE: f64 = 0.5;

/// How the witness runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Settings {
    /// Period of its deadlines (ns), normally the device's.
    pub period_ns: Nanos,
    /// SCHED_FIFO priority (0: normal scheduling), normally the device's.
    pub priority: u8,
    /// CPU to pin the witness to, normally the device's (`None`: wherever the scheduler puts it).
    pub cpu: Option<usize>,
    /// Most ticks it records (memory reserved up front); it stops recording after that.
    pub max_ticks: usize,
}

impl Settings {
    /// A witness with `period_ns`, at `priority` on `cpu`, for runs of up to `seconds`.
    pub fn new(period_ns: Nanos, priority: u8, cpu: Option<usize>, seconds: f64) -> Self {
        let ticks = (seconds.max(0.0) * 1e9 / period_ns.max(1) as f64).ceil() as usize;
        Self {
            period_ns: period_ns.max(1),
            priority,
            cpu,
            max_ticks: ticks + 1000,
        }
    }

    /// A witness beside each real-time loop of `runtime`: on the device's CPU and on
    /// control's (a sample crosses both CPUs, so either one's stall is the host's), at
    /// [`Settings::above`] their priority. Returns (device's, control's).
    pub fn beside_loops(
        period_ns: Nanos,
        runtime: &crate::config::RuntimeConfig,
        seconds: f64,
    ) -> (Self, Self) {
        let priority = Self::above(runtime.realtime_priority);
        let on = |cpu| Self::new(period_ns, priority, cpu, seconds);
        (on(runtime.device_cpu), on(runtime.control_cpu))
    }

    /// The SCHED_FIFO priority of a witness beside a loop at `loop_priority` (0: normal
    /// scheduling): one above it, so the loop cannot delay its witness (the witness sleeps
    /// almost always and takes microseconds when it wakes).
    pub fn above(loop_priority: u8) -> u8 {
        loop_priority.saturating_add(1).min(99)
    }
}

/// One wake-up of the witness.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The deadline it slept to (monotonic ns).
    pub deadline_ns: Nanos,
    /// When it woke (monotonic ns).
    pub wake_ns: Nanos,
}

impl Tick {
    /// How late it woke (ns).
    pub fn lateness_ns(&self) -> Nanos {
        self.wake_ns.saturating_sub(self.deadline_ns)
    }
}

/// What the witness saw.
#[derive(Debug, Clone, Default)]
pub struct Record {
    /// Its period (ns).
    pub period_ns: Nanos,
    /// Every wake-up, in order.
    pub ticks: Vec<Tick>,
    /// Whether it ran at the priority and on the CPU it was asked for (or why not).
    pub granted: String,
}

impl Record {
    /// Lateness of every wake-up: median, p99, p99.9, max.
    pub fn lateness(&self) -> TimingStats {
        let mut w = Window::new();
        for t in &self.ticks {
            w.record(t.lateness_ns());
        }
        w.stats()
    }

    /// Wake-ups later than `threshold_ns`.
    pub fn late(&self, threshold_ns: Nanos) -> usize {
        self.ticks
            .iter()
            .filter(|t| t.lateness_ns() > threshold_ns)
            .count()
    }

    /// Deadlines it skipped because it woke a whole period or more late.
    pub fn skipped(&self) -> u64 {
        self.ticks
            .windows(2)
            .map(|w| skipped_between(w[0].deadline_ns, w[1].deadline_ns, self.period_ns))
            .sum()
    }

    /// Deadlines of the witness in `[from, to)`.
    pub fn deadlines_in(&self, from: Nanos, to: Nanos) -> usize {
        self.ticks
            .iter()
            .filter(|t| t.deadline_ns >= from && t.deadline_ns < to)
            .count()
    }

    /// Whether the witness was delayed by more than `threshold_ns` at any moment of
    /// `[from, to]`: a wake-up that late whose delay overlaps the interval, or a stretch of
    /// skipped deadlines that does. Moments it did not cover (before it started, after it
    /// stopped) count as not late.
    pub fn late_during(&self, from: Nanos, to: Nanos, threshold_ns: Nanos) -> bool {
        self.worst_lateness_during(from, to) > threshold_ns
    }

    /// How late the witness was at worst at a moment of `[from, to]` (ns): the largest lateness
    /// of a wake-up whose delay (its deadline to its wake-up) overlaps the interval, counted
    /// only as far as it overlaps; 0 where it was on time or did not run.
    pub fn worst_lateness_during(&self, from: Nanos, to: Nanos) -> Nanos {
        // Wake-ups are in order: skip the ticks that ended before `from`.
        let start = self.ticks.partition_point(|t| t.wake_ns < from);
        self.ticks[start..]
            .iter()
            .take_while(|t| t.deadline_ns <= to)
            .map(|t| t.wake_ns.min(to).saturating_sub(t.deadline_ns.max(from)))
            .max()
            .unwrap_or(0)
    }

    /// Whether a loss over `[from, to]` is the host's: a wake-up of the witness was late by at
    /// least [`EXCUSE_SHARE`] of the loss's length (and by more than [`LATE_NS`], so that a
    /// wake-up's ordinary latency excuses nothing), and the stall that made it late overlaps
    /// the loss by as much. The witness sees the CPU only at its deadlines: a stall it found at
    /// a deadline may have begun as early as its previous wake-up, so the stall is taken to span
    /// from then to the late wake-up, and one that began and ended between two deadlines is
    /// invisible to it. A loss shorter than the witness's period is thus judged against the
    /// wake-up after it too (the late answers of the fault matrix: 0.7 ms windows against a
    /// 1 ms witness).
    pub fn excuses(&self, from: Nanos, to: Nanos) -> bool {
        let needed = ((to.saturating_sub(from)) as f64 * EXCUSE_SHARE) as Nanos;
        // Wake-ups are in order: skip the ticks that ended before `from`.
        let start = self.ticks.partition_point(|t| t.wake_ns < from);
        for (i, t) in self.ticks.iter().enumerate().skip(start) {
            let since = match i {
                0 => t.deadline_ns,
                _ => self.ticks[i - 1].wake_ns.min(t.deadline_ns),
            };
            if since > to {
                break;
            }
            let late = t.lateness_ns();
            let overlap = t.wake_ns.min(to).saturating_sub(since.max(from));
            if late > LATE_NS && late >= needed && overlap >= needed {
                return true;
            }
        }
        false
    }

    /// The host's noise over `[from, to)`: the share of the interval's nominal deadlines the
    /// witness missed (woke more than [`LATE_NS`] late for, or skipped), 0 on a quiet host.
    pub fn noise(&self, from: Nanos, to: Nanos) -> f64 {
        1.0 - self.on_time_share(from, to).min(1.0)
    }

    /// The whole record's noise: from its first deadline to its last.
    pub fn noise_overall(&self) -> f64 {
        self.span().map_or(0.0, |(first, last)| {
            self.noise(first, last + self.period_ns)
        })
    }

    /// The witness's share of on-time deadlines in `[from, to)`: its deadlines there that it
    /// woke for within [`LATE_NS`], over the nominal count of the interval (1.0 on a quiet
    /// host).
    pub fn on_time_share(&self, from: Nanos, to: Nanos) -> f64 {
        let nominal = (to.saturating_sub(from) / self.period_ns).max(1);
        let on_time = self
            .ticks
            .iter()
            .filter(|t| t.deadline_ns >= from && t.deadline_ns < to && t.lateness_ns() <= LATE_NS)
            .count();
        on_time as f64 / nominal as f64
    }

    /// The first and last deadline it covered.
    pub fn span(&self) -> Option<(Nanos, Nanos)> {
        Some((
            self.ticks.first()?.deadline_ns,
            self.ticks.last()?.deadline_ns,
        ))
    }
}

/// A loop's timing over an interval, judged against the witness of the same run: each
/// stretch of skipped deadlines is excused only by a witness late by half as long then.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LoopVerdict {
    /// Deadlines the interval holds at the loop's period.
    pub nominal: u64,
    /// Wake-ups of the loop in the interval.
    pub ticks: u64,
    /// Wake-ups of the witness in the interval.
    pub witness_ticks: u64,
    /// Deadlines the loop skipped (woke a whole period or more late).
    pub skipped: u64,
    /// Of those, the ones the witness was also late for (the host's).
    pub excused: u64,
}

impl LoopVerdict {
    /// Whether the loop kept at least `share` of its deadlines: of the nominal count, or of the
    /// witness's where the host itself took ticks away.
    pub fn kept(&self, share: f64) -> bool {
        let ticks = self.ticks as f64;
        ticks >= share * self.nominal as f64 || ticks >= share * self.witness_ticks as f64
    }

    /// Skipped deadlines the witness did not excuse: the loop's own.
    pub fn own_misses(&self) -> u64 {
        self.skipped - self.excused
    }

    /// "1998 of 2000 (witness 2000)".
    pub fn describe(&self) -> String {
        format!(
            "{} of {} (witness {})",
            self.ticks, self.nominal, self.witness_ticks
        )
    }
}

/// Judges a loop whose wake-ups are `ticks` (in order) over `[from, to)` against `witness`.
pub fn judge_loop(
    witness: &Record,
    ticks: &[Tick],
    period_ns: Nanos,
    from: Nanos,
    to: Nanos,
) -> LoopVerdict {
    let inside: Vec<&Tick> = ticks
        .iter()
        .filter(|t| t.deadline_ns >= from && t.deadline_ns < to)
        .collect();
    let mut verdict = LoopVerdict {
        nominal: to.saturating_sub(from) / period_ns.max(1),
        ticks: inside.len() as u64,
        witness_ticks: witness.deadlines_in(from, to) as u64,
        ..LoopVerdict::default()
    };
    for w in inside.windows(2) {
        let skipped = skipped_between(w[0].deadline_ns, w[1].deadline_ns, period_ns);
        if skipped == 0 {
            continue;
        }
        verdict.skipped += skipped;
        // The stretch from the first deadline skipped to the wake-up that ended it: the host's
        // only if the witness was late by half as long at the same time.
        if witness.excuses(w[0].deadline_ns + period_ns, w[1].wake_ns) {
            verdict.excused += skipped;
        }
    }
    verdict
}

/// Deadlines skipped between two consecutive ticks' deadlines.
pub fn skipped_between(previous: Nanos, next: Nanos, period: Nanos) -> u64 {
    (next.saturating_sub(previous) / period.max(1)).saturating_sub(1)
}

/// A running witness thread.
#[derive(Debug)]
pub struct Witness {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Record>,
}

impl Witness {
    /// Starts the witness loop on a thread of its own.
    pub fn start(settings: Settings) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("timing-witness".into())
            .spawn(move || run(settings, &flag))?;
        Ok(Self { stop, thread })
    }

    /// Stops it and returns what it saw.
    pub fn finish(self) -> Record {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap_or_default()
    }
}

/// Runs a witness loop in the calling thread for `duration` and returns its record (for
/// `bilateral doctor` and benches that want it in the foreground).
pub fn run_for(settings: Settings, duration: Duration) -> Record {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let timer = std::thread::spawn(move || {
        std::thread::sleep(duration);
        flag.store(true, Ordering::Relaxed);
    });
    let record = run(settings, &stop);
    let _ = timer.join();
    record
}

fn run(settings: Settings, stop: &AtomicBool) -> Record {
    let granted = crate::realtime::pin_this_thread(settings.priority, settings.cpu);
    let clock = crate::clock::MonotonicClock::new();
    use crate::clock::Clock;
    let period = settings.period_ns;
    let mut ticks = Vec::with_capacity(settings.max_ticks);
    let mut deadline = clock.now() + period;
    while !stop.load(Ordering::Relaxed) && ticks.len() < settings.max_ticks {
        clock.sleep_until(deadline);
        let wake = clock.now();
        if wake < deadline {
            continue; // a signal ended the sleep early
        }
        ticks.push(Tick {
            deadline_ns: deadline,
            wake_ns: wake,
        });
        // Like the runtime's loops: deadlines already past are skipped, not run in a burst.
        deadline += period * (1 + (wake - deadline) / period);
    }
    Record {
        period_ns: period,
        ticks,
        granted,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(lateness_us: &[u64]) -> Record {
        let period = 1_000_000;
        let mut ticks = Vec::new();
        let mut deadline = 10 * period;
        for &l in lateness_us {
            let wake = deadline + l * 1000;
            ticks.push(Tick {
                deadline_ns: deadline,
                wake_ns: wake,
            });
            deadline += period * (1 + (wake - deadline) / period);
        }
        Record {
            period_ns: period,
            ticks,
            granted: String::new(),
        }
    }

    #[test]
    fn a_quiet_witness_excuses_nothing() {
        let r = record(&[20; 100]);
        assert_eq!(r.late(LATE_NS), 0);
        assert_eq!(r.skipped(), 0);
        assert!(!r.late_during(0, u64::MAX / 2, LATE_NS));
        assert!((r.on_time_share(10_000_000, 110_000_000) - 1.0).abs() < 1e-9);
        assert_eq!(r.lateness().median_ns / 1000, 20);
    }

    #[test]
    fn a_stalled_witness_marks_the_stall_and_only_the_stall() {
        // Tick 50 wakes 4.5 ms late: deadlines 51..54 are skipped.
        let mut l = vec![20u64; 100];
        l[50] = 4500;
        let r = record(&l);
        assert_eq!(r.late(LATE_NS), 1);
        assert_eq!(r.skipped(), 4);
        let stall = r.ticks[50];
        // The stall covers its deadline to its wake-up.
        assert!(r.late_during(
            stall.deadline_ns + 1_000_000,
            stall.deadline_ns + 2_000_000,
            LATE_NS
        ));
        // Well before and well after it the witness was on time.
        assert!(!r.late_during(0, stall.deadline_ns - 5_000_000, LATE_NS));
        assert!(!r.late_during(stall.wake_ns + 2_000_000, u64::MAX / 2, LATE_NS));
        // 99 of 104 deadlines in its span were met on time.
        let (first, last) = r.span().unwrap();
        let share = r.on_time_share(first, last + 1_000_000);
        assert!((share - 99.0 / 104.0).abs() < 1e-9, "{share}");
    }

    #[test]
    fn an_excuse_is_sized_to_the_loss() {
        // Tick 50 wakes 4.5 ms late.
        let mut l = vec![20u64; 400];
        l[50] = 4500;
        let r = record(&l);
        let stall = r.ticks[50];
        let (d, w) = (stall.deadline_ns, stall.wake_ns);
        assert_eq!(r.worst_lateness_during(d, w), 4_500_000);
        // Overlapping it only in part: as far as it overlaps.
        assert_eq!(
            r.worst_lateness_during(d + 1_000_000, d + 2_000_000),
            1_000_000
        );
        // A loss of up to 9 ms over the stall is the host's, a longer one not, nor one after it.
        assert!(r.excuses(d, d + 9_000_000));
        assert!(!r.excuses(d, d + 10_000_000));
        assert!(!r.excuses(d - 1_000_000, d + 300_000_000));
        assert!(!r.excuses(w + 1_000_000, w + 3_000_000));
        // A wake-up's ordinary latency excuses not even a tiny loss.
        let quiet = r.ticks[10];
        assert!(!r.excuses(quiet.deadline_ns, quiet.deadline_ns + 30_000));
        // The stall may have begun right after the previous wake-up (tick 49's, 20 us after its
        // deadline): a loss that ended before the late deadline is the host's from then on,
        // not before it.
        let before = r.ticks[49].wake_ns;
        assert!(r.excuses(before, before + 700_000));
        assert!(r.excuses(d - 500_000, d + 1_000_000));
        assert!(!r.excuses(before - 2_000_000, before - 1_300_000));
        // One late wake-up and four skipped deadlines of 404: 1.2 % noise.
        let (first, last) = r.span().unwrap();
        let noise = r.noise(first, last + 1_000_000);
        assert!((noise - 5.0 / 404.0).abs() < 1e-9, "{noise}");
        assert!((r.noise_overall() - noise).abs() < 1e-12);
        assert!(noise < NOISY_SHARE);
    }

    #[test]
    fn a_short_stall_between_deadlines_is_seen_at_the_next_one_sized_by_its_lateness() {
        // A late answer: a 0.7 ms window from a device tick 50 us after the witness's on-time
        // wake-up. The stall that held control up is found at the next deadline, 1 ms on.
        for (late_us, excused) in [(900, true), (400, true), (340, false), (250, false)] {
            let mut l = vec![20u64; 100];
            l[51] = late_us;
            let r = record(&l);
            let from = r.ticks[50].wake_ns + 30_000;
            assert_eq!(
                r.excuses(from, from + 700_000),
                excused,
                "the next wake-up {late_us} us late"
            );
        }
        // The late wake-up two deadlines on is no longer this loss's: the on-time wake-up
        // between shows the CPU was free.
        let mut l = vec![20u64; 100];
        l[52] = 900;
        let r = record(&l);
        let from = r.ticks[50].wake_ns + 30_000;
        assert!(!r.excuses(from, from + 700_000));
    }

    #[test]
    fn a_witness_sits_one_priority_above_its_loop() {
        assert_eq!(Settings::above(40), 41);
        assert_eq!(Settings::above(0), 1);
        assert_eq!(Settings::above(99), 99);
        let runtime = crate::config::RuntimeConfig {
            realtime_priority: 40,
            device_cpu: Some(1),
            control_cpu: Some(0),
            ..crate::config::RuntimeConfig::default()
        };
        let (device, control) = Settings::beside_loops(1_000_000, &runtime, 1.0);
        assert_eq!((device.priority, device.cpu), (41, Some(1)));
        assert_eq!((control.priority, control.cpu), (41, Some(0)));
    }

    #[test]
    fn a_loop_is_excused_only_where_the_witness_was_late_too() {
        let mut l = vec![20u64; 100];
        l[50] = 4500;
        let witness = record(&l);
        let stall = witness.ticks[50];
        let period = 1_000_000;
        // A loop on the same grid that stalled at the same moment, and again 20 ms later.
        let mut ticks = Vec::new();
        let mut d = witness.ticks[0].deadline_ns;
        let end = witness.ticks.last().unwrap().deadline_ns;
        while d <= end {
            let own_stall = d == stall.deadline_ns + 20 * period;
            let late = if d == stall.deadline_ns {
                4_500_000
            } else if own_stall {
                3_200_000
            } else {
                15_000
            };
            ticks.push(Tick {
                deadline_ns: d,
                wake_ns: d + late,
            });
            d += period * (1 + late / period);
        }
        let v = judge_loop(
            &witness,
            &ticks,
            period,
            witness.ticks[0].deadline_ns,
            end + period,
        );
        assert_eq!(v.skipped, 4 + 3);
        assert_eq!(v.excused, 4, "{v:?}");
        assert_eq!(v.own_misses(), 3);
        assert_eq!(v.nominal, 104);
        assert_eq!(v.witness_ticks, 100);
        assert!(v.kept(0.95));
        assert!(!v.kept(0.99));
    }

    #[test]
    fn skipped_deadlines_between_ticks() {
        assert_eq!(skipped_between(0, 1_000, 1_000), 0);
        assert_eq!(skipped_between(0, 3_000, 1_000), 2);
        assert_eq!(skipped_between(5_000, 1_000, 1_000), 0);
    }

    #[test]
    fn the_real_witness_ticks_at_its_period() {
        let r = run_for(
            Settings::new(1_000_000, 0, None, 1.0),
            Duration::from_millis(200),
        );
        // A lower bound only: a loaded host may take ticks away, never add them. (The stop
        // comes from a thread of normal priority, which a loaded host may run late, so the
        // run can outlast 200 ms: the upper bound is on the span its deadlines cover.)
        assert!(r.ticks.len() >= 20, "{} ticks in 200 ms", r.ticks.len());
        let (first, last) = (
            r.ticks[0].deadline_ns,
            r.ticks[r.ticks.len() - 1].deadline_ns,
        );
        assert!(r.ticks.len() as u64 <= (last - first) / 1_000_000 + 1);
        // Deadlines on the period's grid, each later than the one before.
        assert!(r.ticks.windows(2).all(|w| {
            let step = w[1].deadline_ns - w[0].deadline_ns;
            step > 0 && step % 1_000_000 == 0
        }));
        assert!(r.ticks.iter().all(|t| t.wake_ns >= t.deadline_ns));
    }
}
