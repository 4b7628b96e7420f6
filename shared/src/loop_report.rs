//! What a service's loop reports about itself, in one place: the timing windows it records
//! into every tick (never allocating), and, once per health period, the [`Health`] frame and,
//! for the real-time loops, the [`LoopProfile`] frame (each part of a tick, the wait strategy,
//! the real-time set-up). The loop calls [`LoopReport::due`] and [`LoopReport::publish`];
//! formatting and logging happen in another thread ([`crate::health_log`]).

use crate::frames::{profile_part, FrameHeader, Health, LoopProfile};
use crate::ipc::{Ipc, IpcError, HEALTH, LOOP_PROFILE};
use crate::realtime::Setup;
use crate::timing::Window;
use crate::units::Nanos;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::service::ipc::Service;

/// The counters of a service that go into its health frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Service-specific state ([`Health::state`]).
    pub state: u32,
    /// Ticks or steps since start.
    pub ticks: u64,
    /// Ticks missed since start.
    pub missed_ticks: u64,
    /// Service-specific fault count.
    pub faults: u64,
}

/// A loop's timing windows and the publishers of its reports.
pub struct LoopReport {
    service: u32,
    every: Nanos,
    next: Nanos,
    seq: u64,
    health: Publisher<Service, Health, ()>,
    log: Option<crate::health_log::Sender>,
    profile: Option<(Publisher<Service, LoopProfile, ()>, LoopProfile)>,
    /// Loop period.
    pub period: Window,
    /// Time spent on a tick.
    pub compute: Window,
    /// Lateness of a tick (see [`Health::lateness`]).
    pub lateness: Window,
    /// Device only: sample published to command received.
    pub round_trip: Window,
    /// Each part of a tick ([`profile_part`]).
    pub parts: [Window; profile_part::COUNT],
}

impl std::fmt::Debug for LoopReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoopReport")
            .field("service", &self.service)
            .field("seq", &self.seq)
            .finish()
    }
}

impl LoopReport {
    /// A report of `service` (a [`crate::frames::service_id`]) every `every` ns from `now`,
    /// publishing through `ipc` and handing each health frame to the process's health-log
    /// thread through `log`, if given.
    pub fn new(
        ipc: &Ipc,
        service: u32,
        every: Nanos,
        now: Nanos,
        log: Option<crate::health_log::Sender>,
    ) -> Result<Self, IpcError> {
        Ok(Self {
            service,
            every: every.max(1),
            next: now + every,
            seq: 0,
            health: ipc.publisher(HEALTH)?,
            log,
            profile: None,
            period: Window::compact(),
            compute: Window::compact(),
            lateness: Window::compact(),
            round_trip: Window::compact(),
            parts: std::array::from_fn(|_| Window::compact()),
        })
    }

    /// Also publishes a [`LoopProfile`] for a real-time loop running with `wait`
    /// ([`crate::frames::wait_kind`]) and the real-time `setup` it got.
    pub fn with_profile(mut self, ipc: &Ipc, wait: u32, setup: &Setup) -> Result<Self, IpcError> {
        let profile = LoopProfile {
            service: self.service,
            wait,
            realtime: setup.bits(),
            priority: setup.priority(),
            cpu: setup.cpu().map_or(-1, |c| c as i32),
            ..LoopProfile::default()
        };
        self.profile = Some((ipc.publisher(LOOP_PROFILE)?, profile));
        Ok(self)
    }

    /// Whether a report is due at `now`.
    pub fn due(&self, now: Nanos) -> bool {
        now >= self.next
    }

    /// Counts a tick served on the fast path (`fast`) or through an event wake-up.
    pub fn count_tick(&mut self, fast: bool) {
        if let Some((_, p)) = &mut self.profile {
            if fast {
                p.fast_ticks += 1;
            } else {
                p.event_ticks += 1;
            }
        }
    }

    /// Publishes the health frame (and the profile) for the window ending at `now`, with
    /// `counters`, and starts a new window. Never blocks: the publishers are safe-overflow.
    pub fn publish(&mut self, now: Nanos, counters: Counters) {
        let header = FrameHeader::new(self.seq, now);
        let frame = Health {
            header,
            service: self.service,
            state: counters.state,
            ticks: counters.ticks,
            missed_ticks: counters.missed_ticks,
            faults: counters.faults,
            period: self.period.stats(),
            compute: self.compute.stats(),
            lateness: self.lateness.stats(),
            round_trip: self.round_trip.stats(),
        };
        let _ = self.health.send_copy(frame);
        if let Some(log) = &mut self.log {
            // A full ring (a stalled log thread) drops the frame: the loop never waits.
            let _ = log.push(frame);
        }
        if let Some((publisher, p)) = &mut self.profile {
            p.header = header;
            for (stats, w) in p.parts.iter_mut().zip(&self.parts) {
                *stats = w.stats();
            }
            let _ = publisher.send_copy(*p);
        }
        self.seq += 1;
        self.next = now + self.every;
        for w in [
            &mut self.period,
            &mut self.compute,
            &mut self.lateness,
            &mut self.round_trip,
        ] {
            w.reset();
        }
        for w in &mut self.parts {
            w.reset();
        }
    }
}
