//! Logging a service's health off its loop: the loop hands each [`Health`] frame it publishes
//! to a thread of the same process through a wait-free single-producer single-consumer ring
//! (rtrb: no allocation, no lock, no system call on the loop's side; a full ring drops the
//! frame); the thread logs it through `tracing` about once a second, plus every change of the
//! service's state at once. It also tells systemd that the service is ready and feeds its
//! watchdog while the loop is on time ([`crate::systemd`]).
//!
//! The thread deliberately has no iceoryx2 node of its own: a subscriber to the health topic
//! would map every other service's publisher into this process, and with all memory locked
//! (`mlockall(MCL_FUTURE)`) each new peer's segment was populated page by page while the loop
//! thread waited on the process's memory-map lock (control lost 5-18 ms whenever the logger
//! or the inference process restarted).

use crate::frames::{Health, TimingStats};
use crate::shutdown::Shutdown;
use crate::timing::format_us;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Frames the ring holds: 6 s of health at the default 10 Hz, far more than the thread's
/// 50 ms polling needs.
pub const RING_FRAMES: usize = 64;

/// The loop's end of the ring.
pub type Sender = rtrb::Producer<Health>;

/// The health-log thread's end of the ring.
pub type Receiver = rtrb::Consumer<Health>;

/// A ring from the loop to its health-log thread.
pub fn channel() -> (Sender, Receiver) {
    rtrb::RingBuffer::new(RING_FRAMES)
}

/// Starts the thread that logs the health frames arriving on `frames`, as the service `name`.
/// It ends when `shutdown` is raised. `describe` turns the frame's `state` into words for the
/// log.
pub fn spawn(
    mut frames: Receiver,
    name: &'static str,
    describe: fn(u32) -> String,
    shutdown: Shutdown,
) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name(format!("{name}-health-log"))
        .spawn(move || {
            let mut last_state: Option<u32> = None;
            let mut systemd = crate::systemd::Notifier::default();
            let mut last_log = Instant::now() - Duration::from_secs(10);
            while !shutdown.requested() {
                while let Ok(h) = frames.pop() {
                    systemd.frame(&h);
                    if last_state != Some(h.state) {
                        tracing::info!("{name}: state {}", describe(h.state));
                        last_state = Some(h.state);
                    }
                    if last_log.elapsed() >= Duration::from_secs(1) {
                        log(name, &h);
                        last_log = Instant::now();
                    }
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            systemd.stopping();
        })
}

fn log(name: &str, h: &Health) {
    let show = |s: &TimingStats| {
        if s.max_ns == 0 {
            "-".to_owned()
        } else {
            format_us(s)
        }
    };
    tracing::info!(
        "{name}: ticks {} missed {} faults {} | period {} | compute {} | lateness {} | round trip {}",
        h.ticks,
        h.missed_ticks,
        h.faults,
        show(&h.period),
        show(&h.compute),
        show(&h.lateness),
        show(&h.round_trip)
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_drops_frames_instead_of_blocking_the_loop() {
        let (mut tx, mut rx) = channel();
        for i in 0..RING_FRAMES as u64 + 10 {
            let h = Health {
                ticks: i,
                ..Health::default()
            };
            // The loop ignores the refusal: it never waits for the log.
            let _ = tx.push(h);
        }
        let got: Vec<u64> = std::iter::from_fn(|| rx.pop().ok().map(|h| h.ticks)).collect();
        assert_eq!(got.len(), RING_FRAMES);
        assert_eq!(got[0], 0);
    }
}
