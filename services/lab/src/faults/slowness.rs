//! A slow service, the timing verdicts' negative control: a process kept from running for a
//! few milliseconds again and again (SIGSTOP, a short sleep, SIGCONT), or stalled once for
//! hundreds of milliseconds, while nothing tells the verdict. Run beside witnesses one priority
//! above the loops, the host stays on time, so a verdict that excuses what it should not (a
//! stall "the host's" because a witness hiccuped somewhere near it) passes a slow service, and
//! one that judges by the evidence fails it, naming the stall. The fault matrix
//! ([`crate::faults::Case::Slow`]) and the process tests use it.

use nix::sys::signal::Signal;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::clock::Clock;
use std::time::Duration;

/// How the service is made slow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Slowness {
    /// Stopped for 3-5 ms every 50-100 ms (each drawn from `seed`) for `for_ms`.
    Bursts {
        /// How long the bursts go on (ms).
        for_ms: u64,
        /// The draws' seed.
        seed: u64,
    },
    /// Stopped once for `ms`.
    Stall {
        /// The stall (ms).
        ms: u64,
    },
}

/// The bursts' shortest and longest stop (ms).
pub const BURST_STOP_MS: (u64, u64) = (3, 5);
/// The shortest and longest run between two stops (ms).
pub const BURST_GAP_MS: (u64, u64) = (50, 100);

impl Slowness {
    /// The matrix's bursts: 2 s of them.
    pub const BURSTS: Slowness = Slowness::Bursts {
        for_ms: 2000,
        seed: 29,
    };
    /// The hand-made stall: 300 ms.
    pub const STALL: Slowness = Slowness::Stall { ms: 300 };

    /// A short name, e.g. `slowed (SIGSTOP 3-5 ms every 50-100 ms for 2.0 s)`.
    pub fn name(&self) -> String {
        match self {
            Slowness::Bursts { for_ms, .. } => format!(
                "slowed (SIGSTOP {}-{} ms every {}-{} ms for {:.1} s)",
                BURST_STOP_MS.0,
                BURST_STOP_MS.1,
                BURST_GAP_MS.0,
                BURST_GAP_MS.1,
                *for_ms as f64 / 1e3
            ),
            Slowness::Stall { ms } => format!("stalled {ms} ms"),
        }
    }

    /// The stops to make, in order: (run before it, stop), in ms.
    pub fn plan(&self) -> Vec<(u64, u64)> {
        match *self {
            Slowness::Bursts { for_ms, seed } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let mut out = Vec::new();
                let mut at = 0u64;
                while at < for_ms {
                    let gap = rng.gen_range(BURST_GAP_MS.0..=BURST_GAP_MS.1);
                    let stop = rng.gen_range(BURST_STOP_MS.0..=BURST_STOP_MS.1);
                    out.push((gap, stop));
                    at += gap + stop;
                }
                out
            }
            Slowness::Stall { ms } => vec![(0, ms)],
        }
    }

    /// Plays it through `signal` (SIGSTOP, then SIGCONT after the stop); returns each stop as
    /// (SIGSTOP sent, SIGCONT sent) on `clock` (ns). A signal that cannot be sent ends it with
    /// the error, after a SIGCONT so that nothing is left stopped.
    pub fn inflict(
        &self,
        mut signal: impl FnMut(Signal) -> nix::Result<()>,
        clock: &dyn Clock,
    ) -> nix::Result<Vec<(u64, u64)>> {
        let mut stops = Vec::new();
        for (gap, stop) in self.plan() {
            std::thread::sleep(Duration::from_millis(gap));
            let from = clock.now();
            if let Err(e) = signal(Signal::SIGSTOP) {
                let _ = signal(Signal::SIGCONT);
                return Err(e);
            }
            std::thread::sleep(Duration::from_millis(stop));
            let to = clock.now();
            signal(Signal::SIGCONT)?;
            stops.push((from, to));
        }
        Ok(stops)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bursts_are_3_to_5_ms_every_50_to_100_ms_and_repeat_with_their_seed() {
        let plan = Slowness::BURSTS.plan();
        let total: u64 = plan.iter().map(|(g, s)| g + s).sum();
        assert!((2000..2105).contains(&total), "{total}");
        assert!((19..=40).contains(&plan.len()), "{}", plan.len());
        for (gap, stop) in &plan {
            assert!(
                (50..=100).contains(gap) && (3..=5).contains(stop),
                "{gap} {stop}"
            );
        }
        assert_eq!(plan, Slowness::BURSTS.plan());
        let other = Slowness::Bursts {
            for_ms: 2000,
            seed: 30,
        };
        assert_ne!(plan, other.plan());
        assert_eq!(Slowness::STALL.plan(), vec![(0, 300)]);
    }

    #[test]
    fn a_signal_that_cannot_be_sent_leaves_nothing_stopped() {
        let clock = shared::clock::MonotonicClock::new();
        let mut sent = Vec::new();
        let err = Slowness::STALL
            .inflict(
                |s| {
                    sent.push(s);
                    if s == Signal::SIGSTOP {
                        Err(nix::Error::ESRCH)
                    } else {
                        Ok(())
                    }
                },
                &clock,
            )
            .unwrap_err();
        assert_eq!(err, nix::Error::ESRCH);
        assert_eq!(sent, vec![Signal::SIGSTOP, Signal::SIGCONT]);
        let mut sent = Vec::new();
        let stops = Slowness::Stall { ms: 2 }
            .inflict(
                |s| {
                    sent.push(s);
                    Ok(())
                },
                &clock,
            )
            .unwrap();
        assert_eq!(sent, vec![Signal::SIGSTOP, Signal::SIGCONT]);
        assert_eq!(stops.len(), 1);
        assert!(stops[0].1 - stops[0].0 >= 2_000_000);
    }
}
