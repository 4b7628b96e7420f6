//! The viewer's live loop: every `view.poll_period_s` it takes the frames waiting in shared
//! memory (buffered subscribers of the iceoryx2 topics, safe-overflow: a slow or stopped viewer
//! loses its oldest frames, no publisher ever waits for it) and hands them to the
//! [`Feed`](crate::feed::Feed), whose channels the Foxglove WebSocket server serves. The server
//! runs on a tokio runtime of one worker thread of its own; this loop only logs into its
//! channels, which queue messages per client and drop them for a client that cannot keep up.

use crate::feed::Feed;
use foxglove::{WebSocketServer, WebSocketServerHandle};
use shared::clock::Clock;
use shared::config::Config;
use shared::ipc::{self, Ipc, IpcError};
use shared::loop_report::Counters;
use shared::service::Context;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

/// Frames each subscriber holds between two polls: 0.25 s of a 1 kHz topic.
const BUFFER_FRAMES: usize = 256;

/// Why the viewer could not run.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// Shared memory.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The configuration's address.
    #[error(transparent)]
    Config(#[from] shared::ConfigError),
    /// The Foxglove server or a channel.
    #[error("foxglove server on {addr}: {source}")]
    Server {
        /// The address.
        addr: SocketAddr,
        /// The reason.
        source: foxglove::FoxgloveError,
    },
    /// The tokio runtime of the server.
    #[error("cannot start the server's runtime: {0}")]
    Runtime(std::io::Error),
}

/// A running Foxglove server with its runtime and context.
pub struct Server {
    /// The server.
    pub handle: WebSocketServerHandle,
    /// The channels' context.
    pub context: Arc<foxglove::Context>,
    /// Where it listens (the port actually bound when the config said 0).
    pub addr: SocketAddr,
    runtime: Option<tokio::runtime::Runtime>,
}

impl std::fmt::Debug for Server {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Server").field("addr", &self.addr).finish()
    }
}

impl Server {
    /// Starts a server on `addr` with a context of its own.
    pub fn start(addr: SocketAddr, name: &str) -> Result<Self, ViewError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("view-server")
            .enable_all()
            .build()
            .map_err(ViewError::Runtime)?;
        let context = foxglove::Context::new();
        let handle = WebSocketServer::new()
            .name(name)
            .bind(addr.ip().to_string(), addr.port())
            .context(&context)
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|source| ViewError::Server { addr, source })?;
        let addr = SocketAddr::new(addr.ip(), handle.port());
        Ok(Self {
            handle,
            context,
            addr,
            runtime: Some(runtime),
        })
    }

    /// Stops the server, closing its clients' connections (at most 1 s), and its runtime.
    pub fn stop(mut self) {
        let tasks = self.handle.stop();
        if let Some(rt) = self.runtime.take() {
            let _ = rt.block_on(async {
                tokio::time::timeout(Duration::from_secs(1), tasks.wait()).await
            });
            rt.shutdown_timeout(Duration::from_secs(1));
        }
    }
}

/// What a run of the viewer did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// Frames taken from shared memory.
    pub received: u64,
    /// Frames forwarded to the channels (after thinning).
    pub forwarded: u64,
    /// Scene updates sent.
    pub scenes: u64,
    /// Where the server listened.
    pub addr: Option<SocketAddr>,
}

/// Runs the viewer on `config.view.address` under the context's prefix until shutdown.
/// `on_listening` is told the address once the server accepts connections.
pub fn run(
    ctx: &mut Context,
    clock: &dyn Clock,
    on_listening: impl FnOnce(SocketAddr),
) -> Result<Summary, ViewError> {
    let config: Config = ctx.config.clone();
    let addr = config.view.socket_address()?;
    let ipc = Ipc::open(ctx.prefix(), "view")?;
    let device = ipc.buffered(ipc::DEVICE_SAMPLE, BUFFER_FRAMES)?;
    let truth = ipc.buffered(ipc::SIM_TRUTH, BUFFER_FRAMES)?;
    let commands = ipc.buffered(ipc::TORQUE_COMMAND, BUFFER_FRAMES)?;
    let states = ipc.buffered(ipc::CONTROL_STATE, BUFFER_FRAMES)?;
    let policies = ipc.buffered(ipc::POLICY_COMMAND, BUFFER_FRAMES)?;
    let chunks = ipc.buffered(ipc::POLICY_CHUNK, BUFFER_FRAMES)?;
    let healths = ipc.buffered(ipc::HEALTH, BUFFER_FRAMES)?;
    let server = Server::start(addr, "bilateral")?;
    let mut feed = Feed::new(&server.context, &config, &config.view.rates_hz)
        .map_err(|source| ViewError::Server { addr, source })?;
    if !addr.ip().is_loopback() {
        tracing::warn!(
            "view: serving on {} — every machine that reaches it can watch the run",
            server.addr
        );
    }
    tracing::info!(
        "view: Foxglove WebSocket server on ws://{} (Foxglove: Open connection)",
        server.addr
    );
    on_listening(server.addr);
    let poll = Duration::from_secs_f64(config.view.poll_period_s);
    let mut report = ctx.report(&ipc, ctx.health_every(1), clock.now())?;
    let mut summary = Summary {
        addr: Some(server.addr),
        ..Summary::default()
    };
    let mut last_poll: Option<u64> = None;
    let mut polls = 0u64;
    while !ctx.shutdown.requested() {
        let now = clock.now();
        if let Some(last) = last_poll {
            report.period.record(now - last);
        }
        last_poll = Some(now);
        macro_rules! drain {
            ($sub:expr, $method:ident) => {
                while let Ok(Some(sample)) = $sub.receive() {
                    let frame = *sample.payload();
                    drop(sample);
                    summary.received += 1;
                    feed.$method(&frame);
                }
            };
        }
        // Ground truth and control before the samples: the scene drawn at a sample shows the
        // newest of each.
        drain!(truth, sim_truth);
        drain!(states, control_state);
        drain!(commands, torque_command);
        drain!(policies, policy_command);
        drain!(chunks, policy_chunk);
        drain!(healths, health);
        drain!(device, device_sample);
        polls += 1;
        report.compute.record(clock.now() - now);
        if report.due(now) {
            report.publish(
                now,
                Counters {
                    state: server.handle.client_count() as u32,
                    ticks: polls,
                    missed_ticks: 0,
                    faults: 0,
                },
            );
        }
        std::thread::sleep(poll);
    }
    summary.forwarded = feed.sent.frames.iter().sum();
    summary.scenes = feed.sent.scenes;
    server.stop();
    Ok(summary)
}
