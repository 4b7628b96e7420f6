//! The one place that opens iceoryx2 nodes and services, so every process uses identical
//! settings (iceoryx2 refuses to connect ports of a service opened with different ones).
//!
//! - Every topic is publish-subscribe with *safe overflow*: a publisher never blocks, whatever
//!   a subscriber does (even a killed one); a full subscriber buffer loses its oldest frame.
//! - Control-loop readers use a buffer of 1 ([`Topic::newest`]): they always get the newest
//!   value. The logger uses [`RECORDING_BUFFER`] frames ([`Topic::recording`]) and counts gaps
//!   by sequence number.
//! - Two event services wake the loop: the device notifies `SAMPLE_READY` after publishing a
//!   sample, control notifies `COMMAND_READY` after publishing its command.
//! - All names live under the iceoryx2 `global.prefix`, so two deployments (or two tests) with
//!   different prefixes never see each other. Nodes are created with iceoryx2's signal handling
//!   disabled (processes own their signals, see [`crate::shutdown`]) and clean up the resources
//!   of dead nodes when they start.

use crate::frames::{
    ControlState, DeviceSample, EpisodeRequest, Health, PolicyCommand, SimTruth, TorqueCommand,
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

/// Most subscribers per topic (control, inference, logger, status, tests, a spare).
const MAX_SUBSCRIBERS: usize = 8;
/// Most publishers per topic: one live plus dead ones awaiting cleanup after restarts.
const MAX_PUBLISHERS: usize = 4;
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
    _frame: PhantomData<T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    const fn new(name: &'static str) -> Self {
        Self {
            name,
            _frame: PhantomData,
        }
    }
}

/// Device samples, 1 kHz, from the device.
pub const DEVICE_SAMPLE: Topic<DeviceSample> = Topic::new("bilateral/device/sample");
/// Simulator ground truth, 1 kHz, from the simulated device.
pub const SIM_TRUTH: Topic<SimTruth> = Topic::new("bilateral/device/sim_truth");
/// Torque commands, 1 kHz, from control.
pub const TORQUE_COMMAND: Topic<TorqueCommand> = Topic::new("bilateral/control/torque_command");
/// Control states, 1 kHz, from control.
pub const CONTROL_STATE: Topic<ControlState> = Topic::new("bilateral/control/state");
/// Policy commands, at the policy period, from inference.
pub const POLICY_COMMAND: Topic<PolicyCommand> = Topic::new("bilateral/inference/policy_command");
/// Health of every service, about 10 Hz each.
pub const HEALTH: Topic<Health> = Topic::new("bilateral/health");
/// Model load requests to the inference process (`bilateral model load`).
pub const MODEL_REQUEST: Topic<ModelRequest> = Topic::new("bilateral/inference/model_request");
/// The inference process's running model and its answer to the last request.
pub const MODEL_STATUS: Topic<ModelStatus> = Topic::new("bilateral/inference/model_status");
/// Episode start/stop requests to the logger.
pub const EPISODE_REQUEST: Topic<EpisodeRequest> = Topic::new("bilateral/logger/episode_request");
/// What the zenoh bridge forwarded, with every health frame of the bridge.
pub const BRIDGE_STATS: Topic<crate::bridge_frames::BridgeStats> =
    Topic::new("bilateral/bridge/stats");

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
            .subscriber_max_buffer_size(RECORDING_BUFFER)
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
        self.subscriber(topic, frames.clamp(1, RECORDING_BUFFER))
    }

    /// A subscriber that holds [`RECORDING_BUFFER`] frames (logger, tests).
    pub fn recording<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        topic: Topic<T>,
    ) -> Result<Subscriber<ipc::Service, T, ()>, IpcError> {
        self.subscriber(topic, RECORDING_BUFFER)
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
pub fn wait_for_event(listener: &Listener<ipc::Service>, timeout: Duration) -> bool {
    let mut any = false;
    match listener.timed_wait(|_| any = true, timeout) {
        Ok(n) => any || n > 0,
        Err(_) => false,
    }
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
