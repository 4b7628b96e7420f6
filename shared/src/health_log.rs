//! Logging a service's health off its loop: the loop only publishes [`Health`] frames (no
//! allocation, no lock, no I/O); a thread of the same process, with its own iceoryx2 node,
//! reads them back and logs them through `tracing` about once a second, plus every change of
//! the service's state at once. It also tells systemd that the service is ready and feeds its
//! watchdog while the loop is on time ([`crate::systemd`]).

use crate::frames::{Health, TimingStats};
use crate::ipc::{Ipc, HEALTH};
use crate::shutdown::Shutdown;
use crate::timing::format_us;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Starts the thread that logs the health frames of `service` (a [`crate::frames::service_id`])
/// published under `prefix`. It ends when `shutdown` is raised. `describe` turns the frame's
/// `state` into words for the log.
pub fn spawn(
    prefix: &str,
    service: u32,
    name: &'static str,
    describe: fn(u32) -> String,
    shutdown: Shutdown,
) -> std::io::Result<JoinHandle<()>> {
    let prefix = prefix.to_owned();
    std::thread::Builder::new()
        .name(format!("{name}-health-log"))
        .spawn(move || {
            let subscriber = match Ipc::open(&prefix, &format!("{name}-health-log"))
                .and_then(|ipc| ipc.recording(HEALTH).map(|s| (ipc, s)))
            {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!("{name}: health is not logged: {e}");
                    return;
                }
            };
            let (_ipc, subscriber) = subscriber;
            let mut last_state: Option<u32> = None;
            let mut systemd = crate::systemd::Notifier::default();
            let mut last_log = Instant::now() - Duration::from_secs(10);
            while !shutdown.requested() {
                while let Ok(Some(sample)) = subscriber.receive() {
                    let h: Health = *sample.payload();
                    if h.service != service {
                        continue;
                    }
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
