//! A recorded episode in Foxglove with the live view's channels and 3D scene: exported to a new
//! MCAP file (the episode's frames at full rate, plus the scene), or served over the WebSocket
//! protocol at the pace it was recorded. Both feed the frames, in the order of their stamps,
//! through the same [`Feed`] as the live viewer.

use crate::feed::Feed;
use crate::service::{Server, ViewError};
use logger::reader::{read_episode, Episode, ReadError};
use shared::config::{Config, ViewRates};
use shared::shutdown::Shutdown;
use std::net::SocketAddr;
use std::path::Path;
use std::time::{Duration, Instant};

/// Why an episode could not be shown.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The episode could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The episode has no device samples, so nothing to draw.
    #[error("{0}: no device samples to show")]
    Empty(String),
    /// The output file.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: String,
        /// The reason.
        source: foxglove::FoxgloveError,
    },
    /// The server.
    #[error(transparent)]
    View(#[from] ViewError),
}

/// One recorded frame, by reference.
#[derive(Debug, Clone, Copy)]
enum Frame<'a> {
    Device(&'a shared::frames::DeviceSample),
    Truth(&'a shared::frames::SimTruth),
    Torque(&'a shared::frames::TorqueCommand),
    State(&'a shared::frames::ControlState),
    Policy(&'a shared::frames::PolicyCommand),
    Chunk(&'a shared::frames::PolicyChunk),
    Health(&'a shared::frames::Health),
}

/// Every frame of `e` in the order of their stamps (ground truth and control before the
/// device sample of the same instant, as the live loop takes them).
fn in_order(e: &Episode) -> Vec<(u64, Frame<'_>)> {
    let mut out = Vec::new();
    out.extend(
        e.sim_truth
            .iter()
            .map(|f| (f.header.stamp_ns, 0, Frame::Truth(f))),
    );
    out.extend(
        e.control_states
            .iter()
            .map(|f| (f.header.stamp_ns, 1, Frame::State(f))),
    );
    out.extend(
        e.torque_commands
            .iter()
            .map(|f| (f.header.stamp_ns, 2, Frame::Torque(f))),
    );
    out.extend(
        e.policy_commands
            .iter()
            .map(|f| (f.header.stamp_ns, 3, Frame::Policy(f))),
    );
    out.extend(
        e.policy_chunks
            .iter()
            .map(|f| (f.header.stamp_ns, 3, Frame::Chunk(f))),
    );
    out.extend(
        e.health
            .iter()
            .map(|f| (f.header.stamp_ns, 4, Frame::Health(f))),
    );
    out.extend(
        e.device_samples
            .iter()
            .map(|f| (f.header.stamp_ns, 5, Frame::Device(f))),
    );
    out.sort_by_key(|(ns, rank, _)| (*ns, *rank));
    out.into_iter().map(|(ns, _, f)| (ns, f)).collect()
}

fn feed_one(feed: &mut Feed, f: Frame<'_>) {
    match f {
        Frame::Device(f) => feed.device_sample(f),
        Frame::Truth(f) => feed.sim_truth(f),
        Frame::Torque(f) => feed.torque_command(f),
        Frame::State(f) => feed.control_state(f),
        Frame::Policy(f) => feed.policy_command(f),
        Frame::Chunk(f) => feed.policy_chunk(f),
        Frame::Health(f) => feed.health(f),
    }
}

fn read(path: &Path) -> Result<Episode, ReplayError> {
    let e = read_episode(path)?;
    if e.device_samples.is_empty() {
        return Err(ReplayError::Empty(path.display().to_string()));
    }
    Ok(e)
}

/// What an export wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exported {
    /// Frames of the episode written.
    pub frames: u64,
    /// Scene updates written.
    pub scenes: u64,
    /// Points of the pencil trace at the end.
    pub trace_points: usize,
}

/// Writes `episode`'s frames and the 3D scene of the lab `config` describes into a new MCAP
/// file `out`, for Foxglove to open.
pub fn export(config: &Config, episode: &Path, out: &Path) -> Result<Exported, ReplayError> {
    let e = read(episode)?;
    let write_err = |source| ReplayError::Write {
        path: out.display().to_string(),
        source,
    };
    let ctx = foxglove::Context::new();
    let writer = foxglove::McapWriter::new()
        .context(&ctx)
        .create_new_buffered_file(out)
        .map_err(write_err)?;
    let mut feed =
        Feed::new(&ctx, config, &ViewRates::full(config.view.rates_hz.scene)).map_err(write_err)?;
    let frames = in_order(&e);
    let last = frames.last().map_or(0, |(ns, _)| *ns);
    for (_, f) in frames {
        feed_one(&mut feed, f);
    }
    feed.final_scene(last);
    writer.close().map_err(write_err)?;
    Ok(Exported {
        frames: feed.sent.frames.iter().sum(),
        scenes: feed.sent.scenes,
        trace_points: feed.scene().trace.len(),
    })
}

/// Serves `episode` on `addr` as the live viewer would: waits for a client, then plays it at
/// `speed` times the recorded pace; stops early on `shutdown`. `on_listening` is told the
/// address. Returns the frames played.
pub fn serve(
    config: &Config,
    episode: &Path,
    addr: SocketAddr,
    speed: f64,
    shutdown: &Shutdown,
    on_listening: impl FnOnce(SocketAddr),
) -> Result<u64, ReplayError> {
    let e = read(episode)?;
    let server = Server::start(addr, "bilateral replay")?;
    let mut feed = Feed::new(&server.context, config, &config.view.rates_hz)
        .map_err(|source| ViewError::Server { addr, source })?;
    on_listening(server.addr);
    while server.handle.client_count() == 0 {
        if shutdown.requested() {
            server.stop();
            return Ok(0);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // A moment for the client to subscribe to what was advertised.
    std::thread::sleep(Duration::from_millis(500));
    let frames = in_order(&e);
    let first = frames.first().map_or(0, |(ns, _)| *ns);
    let start = Instant::now();
    let mut played = 0;
    let mut last = first;
    for (ns, f) in frames {
        if shutdown.requested() {
            break;
        }
        let due = Duration::from_secs_f64((ns - first) as f64 / 1e9 / speed);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        feed_one(&mut feed, f);
        played += 1;
        last = ns;
    }
    feed.final_scene(last);
    // A moment for the last messages to leave.
    std::thread::sleep(Duration::from_millis(200));
    server.stop();
    Ok(played)
}
