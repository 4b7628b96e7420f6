//! The one place that opens iceoryx2 nodes and services, so every process uses identical
//! settings (iceoryx2 refuses to connect ports of a service opened with different ones).
//!
//! - Every topic is publish-subscribe with *safe overflow*: a publisher never blocks, whatever
//!   a subscriber does (even a killed one); a full subscriber buffer loses its oldest frame.
//! - Control-loop readers use a buffer of 1 ([`Topic::newest`]): they always get the newest
//!   value. The logger buffers a topic's whole capacity ([`Topic::recording`]: 4 s of a 1 kHz
//!   topic, less for slow topics, whose segments stay small) and counts gaps by sequence
//!   number.
//! - The loop's own hops are topics of their own with one reader each in a deployment (the
//!   fault recorder also reads the command hop): the device publishes a sample to control on
//!   [`SAMPLE_TO_CONTROL`], control its answer to the device on [`COMMAND_TO_DEVICE`]; every
//!   other reader (logger, viewer, bridge, recorder) gets the same
//!   frames on [`DEVICE_SAMPLE`] and [`TORQUE_COMMAND`], published once the tick's actuation
//!   is done. An iceoryx2 publisher connects a new subscriber inside its next `send` (about
//!   0.4 ms here, measured by `bilateral bench join`), so a logger or viewer that (re)starts
//!   costs an observer copy's send that time, not the hop's send.
//! - Two event services wake the loop: the device notifies `SAMPLE_READY` after publishing a
//!   sample, control notifies `COMMAND_READY` after publishing its command.
//! - All names live under the iceoryx2 `global.prefix`, so two deployments (or two tests) with
//!   different prefixes never see each other. Nodes are created with iceoryx2's signal handling
//!   disabled (processes own their signals, see [`crate::shutdown`]) and clean up the resources
//!   of dead nodes when they start.

use crate::frames::{
    ControlState, DeviceSample, EpisodeRequest, Health, LoopProfile, PolicyChunk, PolicyCommand,
    RemoteArm, SimTruth, TorqueCommand,
};
use crate::model_frames::{ModelRequest, ModelStatus};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::marker::PhantomData;
use std::time::Duration;

/// Default prefix of every iceoryx2 file of a deployment.
pub const DEFAULT_PREFIX: &str = "bilateral_";

/// Frames a recording subscriber can hold: 4 s of a 1 kHz topic.
pub const RECORDING_BUFFER: usize = 4096;

/// Most subscribers per topic (control, inference, logger, the viewer, the bridge, status,
/// the fault matrix's recorder, tests, spares).
const MAX_SUBSCRIBERS: usize = 12;
/// Most publishers per topic: the health topic has one per service (device, control,
/// inference, logger, bridge, viewer), and a restarted service's dead one awaits cleanup.
const MAX_PUBLISHERS: usize = 8;
/// Most nodes per service.
const MAX_NODES: usize = 16;

/// Why an iceoryx2 resource could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The prefix is not usable as a file name.
    #[error("invalid iceoryx2 prefix {prefix:?}: {reason}")]
    Prefix {
        /// The prefix.
        prefix: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// iceoryx2 refused to create or open something.
    #[error("cannot {what} `{name}`: {reason}")]
    Open {
        /// What was attempted.
        what: &'static str,
        /// The node or service name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

fn open_error(what: &'static str, name: &str, e: impl Debug) -> IpcError {
    IpcError::Open {
        what,
        name: name.to_owned(),
        reason: format!("{e:?}"),
    }
}

/// A publish-subscribe topic carrying frames of type `T`.
#[derive(Debug)]
pub struct Topic<T> {
    /// Service name under the prefix.
    pub name: &'static str,
    /// Most frames a subscriber of this topic may buffer (it sizes the shared-memory segment
    /// of every publisher: a peer that starts maps it, so a slow topic keeps it small).
    pub capacity: usize,
    _frame: PhantomData<T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    /// A 1 kHz topic: subscribers may buffer [`RECORDING_BUFFER`] frames.
    const fn new(name: &'static str) -> Self {
        Self::with_capacity(name, RECORDING_BUFFER)
    }

    /// A topic whose subscribers buffer at most `capacity` frames.
    const fn with_capacity(name: &'static str, capacity: usize) -> Self {
        Self {
            name,
            capacity,
            _frame: PhantomData,
        }
    }
}

/// Most device samples control may fall behind by on [`SAMPLE_TO_CONTROL`].
pub const LOOP_BACKLOG: usize = 16;

/// Device samples for control alone, 1 kHz, from the device (the loop's hop; observers read
/// [`DEVICE_SAMPLE`]).
pub const SAMPLE_TO_CONTROL: Topic<DeviceSample> = Topic::new("bilateral/device/sample_to_control");
/// Torque commands for the device alone, 1 kHz, from control (the loop's hop; observers read
/// [`TORQUE_COMMAND`]). The fault recorder and the process tests read it too, to judge what
/// the device got: a control killed between its two sends leaves its last command on the hop
/// only. The recorder subscribes before the services start, so its connection is made when
/// they create their ports, not in the loop. A 1 kHz topic's capacity, so that a recorder can
/// buffer it.
pub const COMMAND_TO_DEVICE: Topic<TorqueCommand> =
    Topic::new("bilateral/control/command_to_device");
/// Device samples, 1 kHz, from the device, for every reader but control, sent after the tick's
/// torque is applied (the same frames as [`SAMPLE_TO_CONTROL`]).
pub const DEVICE_SAMPLE: Topic<DeviceSample> = Topic::new("bilateral/device/sample");
/// Simulator ground truth, 1 kHz, from the simulated device.
pub const SIM_TRUTH: Topic<SimTruth> = Topic::new("bilateral/device/sim_truth");
/// Torque commands, 1 kHz, from control, for every reader but the device, sent after the
/// device was answered (the same frames as [`COMMAND_TO_DEVICE`]).
pub const TORQUE_COMMAND: Topic<TorqueCommand> = Topic::new("bilateral/control/torque_command");
/// Control states, 1 kHz, from control.
pub const CONTROL_STATE: Topic<ControlState> = Topic::new("bilateral/control/state");
/// Policy commands, at the policy period (50 Hz), from inference: 5 s of buffer.
pub const POLICY_COMMAND: Topic<PolicyCommand> =
    Topic::with_capacity("bilateral/inference/policy_command", 256);
/// Chunks of a chunked policy (model 3), at its period (100 Hz), from inference: 2.5 s of
/// buffer.
pub const POLICY_CHUNK: Topic<PolicyChunk> =
    Topic::with_capacity("bilateral/inference/policy_chunk", 256);
/// Health of every service, about 10 Hz each: 5 s of five services' frames.
pub const HEALTH: Topic<Health> = Topic::with_capacity("bilateral/health", 256);
/// Loop profiles of the device and control, with their health.
pub const LOOP_PROFILE: Topic<LoopProfile> = Topic::with_capacity("bilateral/loop_profile", 64);
/// Model load requests to the inference process (`bilateral model load`).
pub const MODEL_REQUEST: Topic<ModelRequest> =
    Topic::with_capacity("bilateral/inference/model_request", 16);
/// The inference process's running model and its answer to the last request.
pub const MODEL_STATUS: Topic<ModelStatus> =
    Topic::with_capacity("bilateral/inference/model_status", 16);
/// Episode start/stop requests to the logger.
pub const EPISODE_REQUEST: Topic<EpisodeRequest> =
    Topic::with_capacity("bilateral/logger/episode_request", 16);
/// What the zenoh bridge forwarded, with every health frame of the bridge (10 Hz).
pub const BRIDGE_STATS: Topic<crate::bridge_frames::BridgeStats> =
    Topic::with_capacity("bilateral/bridge/stats", 64);

/// The master's state for the slave side, 1 kHz, from a master-side control
/// (`control.remote.side = "master"`).
pub const MASTER_ARM: Topic<RemoteArm> = Topic::new("bilateral/remote/master_arm");
/// The slave's state for the master side, 1 kHz, from a slave-side control.
pub const SLAVE_ARM: Topic<RemoteArm> = Topic::new("bilateral/remote/slave_arm");

/// Event: the device published a sample.
pub const SAMPLE_READY: &str = "bilateral/device/sample_ready";
/// Event: control published a torque command.
pub const COMMAND_READY: &str = "bilateral/control/command_ready";

/// The iceoryx2 configuration of a deployment with `prefix`.
pub fn iceoryx_config(prefix: &str) -> Result<iceoryx2::config::Config, IpcError> {
    let mut config = iceoryx2::config::Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| IpcError::Prefix {
        prefix: prefix.to_owned(),
        reason: format!("{e:?}"),
    })?;
    config.global.node.cleanup_dead_nodes_on_creation = true;
    Ok(config)
}

/// Nodes under `prefix` whose process is gone and whose resources are still there (a clean
/// deployment has none: every node cleans the dead ones it finds when it starts).
pub fn dead_nodes(prefix: &str) -> Result<usize, IpcError> {
    let config = iceoryx_config(prefix)?;
    let mut dead = 0;
    Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(_) = state {
            dead += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| open_error("list nodes under", prefix, e))?;
    Ok(dead)
}

/// Removes the files under `prefix` left in /dev/shm after every process of a deployment
/// stopped (iceoryx2 keeps a 16-byte management file per prefix): for tests and benches that
/// use a prefix of their own once.
pub fn remove_prefix_files(prefix: &str) {
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// A process's iceoryx2 node.
pub struct Ipc {
    node: Node<ipc::Service>,
}

impl Debug for Ipc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ipc")
            .field("node", self.node.name())
            .finish()
    }
}

impl Ipc {
    /// Creates the node `name` under `prefix`, iceoryx2 signal handling disabled; dead nodes of
    /// earlier runs under the same prefix are cleaned on the way.
    pub fn open(prefix: &str, name: &str) -> Result<Self, IpcError> {
        let config = iceoryx_config(prefix)?;
        let node_name = NodeName::new(name).map_err(|e| open_error("name node", name, e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| open_error("create node", name, e))?;
        let _ = node.try_cleanup_dead_nodes();
        Ok(Self { node })
    }

    fn service<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let name =
            ServiceName::new(topic.name).map_err(|e| open_error("name service", topic.name, e))?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .history_size(1)
            .subscriber_max_buffer_size(topic.capacity)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_publishers(MAX_PUBLISHERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| open_error("open service", topic.name, e))
    }

    /// A publisher on `topic`; `send` never blocks.
    pub fn publisher<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Publisher<ipc::Service, T, ()>, IpcError> {
        self.service(topic)?
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| open_error("create publisher on", topic.name, e))
    }

    /// A subscriber that holds only the newest frame (control loop, inference, status).
    pub fn newest<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Subscriber<ipc::Service, T, ()>, IpcError> {
        self.subscriber(topic, 1)
    }

    /// A subscriber that holds up to `frames` frames, for a reader that must see every frame
    /// in order but only a few at a time (control on device samples).
    pub fn buffered<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
        frames: usize,
    ) -> Result<Subscriber<ipc::Service, T, ()>, IpcError> {
        self.subscriber(topic, frames.clamp(1, topic.capacity))
    }

    /// A subscriber that holds the topic's whole capacity ([`RECORDING_BUFFER`] frames of a
    /// 1 kHz topic; logger, tests).
    pub fn recording<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Subscriber<ipc::Service, T, ()>, IpcError> {
        self.subscriber(topic, topic.capacity)
    }

    fn subscriber<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
        buffer: usize,
    ) -> Result<Subscriber<ipc::Service, T, ()>, IpcError> {
        self.service(topic)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| open_error("create subscriber on", topic.name, e))
    }

    fn event(
        &self,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let service = ServiceName::new(name).map_err(|e| open_error("name service", name, e))?;
        self.node
            .service_builder(&service)
            .event()
            .max_notifiers(MAX_PUBLISHERS)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| open_error("open event", name, e))
    }

    /// A notifier on event `name` ([`SAMPLE_READY`], [`COMMAND_READY`]).
    pub fn notifier(&self, name: &str) -> Result<Notifier<ipc::Service>, IpcError> {
        self.event(name)?
            .notifier_builder()
            .create()
            .map_err(|e| open_error("create notifier on", name, e))
    }

    /// A listener on event `name`.
    pub fn listener(&self, name: &str) -> Result<Listener<ipc::Service>, IpcError> {
        self.event(name)?
            .listener_builder()
            .create()
            .map_err(|e| open_error("create listener on", name, e))
    }
}

/// Takes every frame waiting in `subscriber` and returns the newest (for newest-value readers
/// whose buffer may hold more, e.g. right after connecting). Never blocks, never allocates.
pub fn take_newest<T: Debug + Copy + ZeroCopySend + 'static>(
    subscriber: &Subscriber<ipc::Service, T, ()>,
) -> Option<T> {
    let mut newest = None;
    while let Ok(Some(sample)) = subscriber.receive() {
        newest = Some(*sample.payload());
    }
    newest
}

/// Waits on `listener` for at most `timeout`, consuming every pending notification. Returns
/// whether any arrived. A listener error counts as nothing arrived.
///
/// The wait is bounded with the resolution of the kernel's high-resolution timers, whatever the
/// notifier does: `ppoll(2)` on the listener's socket, then a non-blocking drain. iceoryx2's own
/// `Listener::timed_wait` is a socket receive with `SO_RCVTIMEO`, which the kernel counts in
/// scheduler ticks: a 300 us timeout returned after 4-8 ms on these machines, so a loop that
/// waited for a peer that did not answer (stopped, dead, late) lost its period to the
/// peer. Here a peer can only make the wait last its `timeout`.
pub fn wait_for_event(listener: &Listener<ipc::Service>, timeout: Duration) -> bool {
    if drain_events(listener) {
        return true;
    }
    if poll_readable(listener, timeout) {
        drain_events(listener)
    } else {
        false
    }
}

/// Consumes every pending notification of `listener` without blocking; returns whether there
/// was any.
pub fn drain_events(listener: &Listener<ipc::Service>) -> bool {
    let mut any = false;
    match listener.try_wait(|_| any = true) {
        Ok(n) => any || n > 0,
        Err(_) => false,
    }
}

/// Whether `listener`'s socket became readable within `timeout` (`ppoll(2)`, high-resolution
/// timeout; a signal ends the wait early, as any spurious wake-up the callers re-check).
#[allow(unsafe_code)]
fn poll_readable(listener: &Listener<ipc::Service>, timeout: Duration) -> bool {
    // SAFETY: the descriptor belongs to `listener`, which outlives this call; it is only polled,
    // never closed or read here.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    poll_raw(fd, timeout)
}

/// Whether `fd` became readable within `timeout`, with `ppoll(2)`'s high-resolution timeout
/// (not `SO_RCVTIMEO`, which the kernel rounds up to its scheduler tick). For the socket
/// baseline of `bilateral bench ipc`, so both transports wait the same way.
pub fn wait_readable(fd: &impl std::os::fd::AsFd, timeout: Duration) -> bool {
    use std::os::fd::AsRawFd;
    poll_raw(fd.as_fd().as_raw_fd(), timeout)
}

#[allow(unsafe_code)]
fn poll_raw(fd: std::os::fd::RawFd, timeout: Duration) -> bool {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `pfd` and `ts` are valid for the duration of the call; one descriptor is passed
    // and no signal mask.
    let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    rc > 0 && pfd.revents & libc::POLLIN != 0
}

/// Removes the iceoryx2 resources of dead processes under `prefix`; returns how many dead
/// nodes were found.
pub fn clean_dead_nodes(prefix: &str) -> Result<usize, IpcError> {
    let config = iceoryx_config(prefix)?;
    let mut dead = 0;
    Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            dead += 1;
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    })
    .map_err(|e| open_error("list nodes under", prefix, e))?;
    Ok(dead)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::{Clock, MonotonicClock};

    fn prefix(name: &str) -> String {
        format!("u{}_{name}_", std::process::id())
    }

    fn median(mut v: Vec<u64>) -> u64 {
        v.sort_unstable();
        v[v.len() / 2]
    }

    #[test]
    fn a_wait_nobody_answers_ends_at_its_timeout_not_at_a_kernel_tick() {
        let prefix = prefix("wait");
        let ipc = Ipc::open(&prefix, "waiter").unwrap();
        let listener = ipc.listener(COMMAND_READY).unwrap();
        let clock = MonotonicClock::new();
        let timeout = Duration::from_micros(300);
        // The platform's own cost of a 300 us timed sleep, measured beside the waits.
        let mut sleeps = Vec::new();
        let mut waits = Vec::new();
        for _ in 0..60 {
            let t = clock.now();
            clock.sleep_until(t + 300_000);
            sleeps.push(clock.now() - t);
            let t = clock.now();
            assert!(!wait_for_event(&listener, timeout), "nobody notified");
            waits.push(clock.now() - t);
        }
        let (sleep, wait) = (median(sleeps), median(waits));
        assert!(wait >= 300_000, "returned before its timeout: {wait} ns");
        // iceoryx2's SO_RCVTIMEO wait took 4-8 ms here; a high-resolution wait costs what a
        // high-resolution sleep costs.
        assert!(
            wait < sleep + 1_000_000,
            "wait median {wait} ns against a 300 us sleep's {sleep} ns"
        );
        drop(listener);
        drop(ipc);
        remove_prefix_files(&prefix);
    }

    #[test]
    fn a_notification_ends_the_wait_and_is_consumed() {
        let prefix = prefix("notify");
        let ipc = Ipc::open(&prefix, "both").unwrap();
        let listener = ipc.listener(SAMPLE_READY).unwrap();
        let notifier = ipc.notifier(SAMPLE_READY).unwrap();
        notifier.notify().unwrap();
        notifier.notify().unwrap();
        assert!(wait_for_event(&listener, Duration::from_secs(5)));
        // Both notifications were consumed by that one wait.
        assert!(!drain_events(&listener));
        notifier.notify().unwrap();
        assert!(drain_events(&listener));
        drop((listener, notifier, ipc));
        remove_prefix_files(&prefix);
    }
}
