//! The zenoh side of the bridge: the session (from `[bridge]`), one publisher per exported
//! topic driven by its own thread, and one subscriber per imported topic whose callback (on
//! zenoh's threads) stamps each sample's arrival and hands it over. Both hand-overs are
//! bounded queues used with `try_send`: when one is full the frame is dropped and counted,
//! so neither side ever waits for the other.

use crate::topics::{self, TopicSpec};
use shared::clock::{Clock, MonotonicClock};
use shared::config::bridge::BridgeConfig;
use shared::units::Nanos;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// Why the zenoh side could not start.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The session configuration was refused.
    #[error("zenoh refused the configuration key `{key}`: {reason}")]
    Config {
        /// The zenoh configuration key.
        key: &'static str,
        /// zenoh's reason.
        reason: String,
    },
    /// The session did not open (a `listen` endpoint taken or not on this machine, ...).
    #[error("cannot open the zenoh session (check bridge.listen and bridge.connect): {0}")]
    Open(String),
    /// A publisher or subscriber could not be declared.
    #[error("cannot declare zenoh {what} on `{key}`: {reason}")]
    Declare {
        /// Publisher or subscriber.
        what: &'static str,
        /// The key.
        key: String,
        /// zenoh's reason.
        reason: String,
    },
    /// A thread could not be started.
    #[error("cannot start the bridge's zenoh thread: {0}")]
    Thread(std::io::Error),
}

/// A frame going out: its export slot, bytes and optional attachment.
#[derive(Debug)]
pub struct Outgoing {
    /// Index into the export list.
    pub slot: usize,
    /// The frame.
    pub bytes: Vec<u8>,
    /// zenoh attachment (the answered state of a policy command).
    pub attachment: Option<Vec<u8>>,
}

/// A frame that arrived: its import slot, bytes, attachment and arrival time.
#[derive(Debug)]
pub struct Incoming {
    /// Index into the import list.
    pub slot: usize,
    /// The payload.
    pub bytes: Vec<u8>,
    /// The attachment, if any.
    pub attachment: Option<Vec<u8>>,
    /// Arrival in this machine's monotonic clock (ns).
    pub arrival_ns: Nanos,
}

/// Counters the zenoh threads update.
#[derive(Debug, Default)]
pub struct LinkCounters {
    /// Per export slot: frames zenoh refused to send.
    pub export_drops: Vec<AtomicU64>,
    /// Per import slot: frames dropped because the hand-over queue was full.
    pub import_drops: Vec<AtomicU64>,
    /// Peers or routers connected now.
    pub peers: AtomicU32,
}

/// The running zenoh side.
pub struct Link {
    /// Frames to publish (the shared-memory side's end).
    pub outgoing: Option<SyncSender<Outgoing>>,
    /// Frames that arrived.
    pub incoming: Receiver<Incoming>,
    /// Counters of the zenoh threads.
    pub counters: Arc<LinkCounters>,
    publisher_thread: Option<JoinHandle<()>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    session: zenoh::Session,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("zid", &self.session.zid())
            .finish()
    }
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("strings serialise")
}

/// The zenoh configuration of `[bridge]`: its mode and endpoints, no multicast scouting (the
/// bridges find each other only through the configured endpoints, so nothing is sent to
/// addresses nobody configured), connections retried every 0.1 s growing to 1 s.
pub fn zenoh_config(b: &BridgeConfig) -> Result<zenoh::Config, LinkError> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &'static str, value: String| {
        c.insert_json5(key, &value).map_err(|e| LinkError::Config {
            key,
            reason: e.to_string(),
        })
    };
    set(&mut c, "mode", serde_json::to_string(&b.mode).expect("str"))?;
    set(&mut c, "listen/endpoints", json_list(&b.listen))?;
    set(&mut c, "connect/endpoints", json_list(&b.connect))?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "scouting/gossip/enabled", "false".into())?;
    set(
        &mut c,
        "connect/retry",
        "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into(),
    )?;
    Ok(c)
}

/// Where the kernel says which TCP congestion control new connections use.
pub const TCP_CONGESTION_PATH: &str = "/proc/sys/net/ipv4/tcp_congestion_control";

/// A warning when the bridge's links are TCP and the kernel's congestion control is BBR: every
/// 10 s without a new minimum round trip, BBR keeps 4 segments in flight for 200 ms, and a 1 kHz
/// stream over a round trip of more than a few ms then arrives in one burst per round trip,
/// further apart than `control.remote.link_timeout_ms` (measured through the delaying wire:
/// docs/remote-teleoperation.md). `None` otherwise.
pub fn congestion_warning(config: &BridgeConfig, algorithm: &str) -> Option<String> {
    let tcp = config
        .listen
        .iter()
        .chain(&config.connect)
        .any(|e| e.starts_with("tcp/"));
    (tcp && algorithm.trim() == "bbr").then(|| {
        format!(
            "this machine's TCP congestion control is bbr ({TCP_CONGESTION_PATH}): its RTT probe \
             every 10 s bunches 1 kHz frames into one burst per round trip for 200 ms, which a \
             split teleoperation over a delaying network sees as link losses; set cubic \
             (`sysctl -w net.ipv4.tcp_congestion_control=cubic`, and deploy/sysctl.d/ to keep it)"
        )
    })
}

fn priority(topic: &TopicSpec) -> Priority {
    match topic.id {
        topics::TopicId::ControlState
        | topics::TopicId::PolicyCommand
        | topics::TopicId::MasterArm
        | topics::TopicId::SlaveArm => Priority::RealTime,
        _ => Priority::Data,
    }
}

impl Link {
    /// Opens the session, declares a publisher per `exports` topic and a subscriber per
    /// `imports` topic, and starts the publishing thread.
    pub fn open(
        config: &BridgeConfig,
        exports: &[&'static TopicSpec],
        imports: &[&'static TopicSpec],
    ) -> Result<Self, LinkError> {
        let session = zenoh::open(zenoh_config(config)?)
            .wait()
            .map_err(|e| LinkError::Open(e.to_string()))?;
        let counters = Arc::new(LinkCounters {
            export_drops: exports.iter().map(|_| AtomicU64::new(0)).collect(),
            import_drops: imports.iter().map(|_| AtomicU64::new(0)).collect(),
            peers: AtomicU32::new(0),
        });

        let mut publishers = Vec::new();
        for t in exports {
            let key = topics::key(&config.key_prefix, t);
            let p = session
                .declare_publisher(key.clone())
                .congestion_control(CongestionControl::Drop)
                .priority(priority(t))
                .express(true)
                .wait()
                .map_err(|e| LinkError::Declare {
                    what: "publisher",
                    key,
                    reason: e.to_string(),
                })?;
            publishers.push(p);
        }

        let (in_tx, incoming) = mpsc::sync_channel::<Incoming>(config.queue_frames);
        let mut subscribers = Vec::new();
        for (slot, t) in imports.iter().enumerate() {
            let key = topics::key(&config.key_prefix, t);
            let tx = in_tx.clone();
            let c = Arc::clone(&counters);
            let clock = MonotonicClock::new();
            let s = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    let arrival_ns = clock.now();
                    let frame = Incoming {
                        slot,
                        bytes: sample.payload().to_bytes().into_owned(),
                        attachment: sample.attachment().map(|a| a.to_bytes().into_owned()),
                        arrival_ns,
                    };
                    if let Err(TrySendError::Full(_)) = tx.try_send(frame) {
                        c.import_drops[slot].fetch_add(1, Ordering::Relaxed);
                    }
                })
                .wait()
                .map_err(|e| LinkError::Declare {
                    what: "subscriber",
                    key,
                    reason: e.to_string(),
                })?;
            subscribers.push(s);
        }

        let (out_tx, out_rx) = mpsc::sync_channel::<Outgoing>(config.queue_frames);
        let c = Arc::clone(&counters);
        let s = session.clone();
        let publisher_thread = std::thread::Builder::new()
            .name("bridge-zenoh-pub".into())
            .spawn(move || publish_loop(&s, &publishers, &out_rx, &c))
            .map_err(LinkError::Thread)?;
        Ok(Self {
            outgoing: Some(out_tx),
            incoming,
            counters,
            publisher_thread: Some(publisher_thread),
            _subscribers: subscribers,
            session,
        })
    }

    /// Peers (or routers) connected now, as last counted by the publishing thread.
    pub fn peers(&self) -> u32 {
        self.counters.peers.load(Ordering::Relaxed)
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        // Closing the queue ends the publishing thread.
        self.outgoing = None;
        if let Some(t) = self.publisher_thread.take() {
            let _ = t.join();
        }
        let _ = self.session.close().wait();
    }
}

/// How often the publishing thread counts the connected peers.
const PEER_CHECK: Duration = Duration::from_millis(100);

fn count_peers(session: &zenoh::Session) -> u32 {
    let info = session.info();
    let peers = info.peers_zid().wait().count();
    let routers = info.routers_zid().wait().count();
    (peers + routers) as u32
}

fn publish_loop(
    session: &zenoh::Session,
    publishers: &[zenoh::pubsub::Publisher<'static>],
    queue: &Receiver<Outgoing>,
    counters: &LinkCounters,
) {
    let mut last_check = Instant::now() - PEER_CHECK;
    let mut peers = 0;
    loop {
        match queue.recv_timeout(PEER_CHECK) {
            Ok(o) => {
                let put = publishers[o.slot].put(o.bytes);
                let put = match o.attachment {
                    Some(a) => put.attachment(a),
                    None => put,
                };
                if put.wait().is_err() {
                    counters.export_drops[o.slot].fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
        if last_check.elapsed() >= PEER_CHECK {
            last_check = Instant::now();
            let now = count_peers(session);
            if now != peers {
                if now > 0 {
                    tracing::info!("bridge: connected to {now} zenoh peer(s)");
                } else {
                    tracing::warn!("bridge: no zenoh peer connected");
                }
                peers = now;
            }
            counters.peers.store(now, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bbr_under_tcp_links_is_warned_about_and_nothing_else_is() {
        let mut c = BridgeConfig {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            connect: vec![],
            ..BridgeConfig::default()
        };
        let w = congestion_warning(&c, "bbr\n").expect("a warning");
        assert!(w.contains("bbr") && w.contains("cubic"), "{w}");
        assert_eq!(congestion_warning(&c, "cubic\n"), None);
        c.listen = vec![];
        c.connect = vec!["tcp/198.18.1.1:7447".into()];
        assert!(congestion_warning(&c, "bbr").is_some());
        c.connect = vec![];
        assert_eq!(congestion_warning(&c, "bbr"), None, "no TCP link");
    }
}
