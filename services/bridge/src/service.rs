//! The bridge's shared-memory loop: the one thread that owns its iceoryx2 ports. Every poll
//! period (or at once when a frame arrives from zenoh) it publishes what arrived, after
//! checking its size and schema version and re-stamping it in this machine's clock
//! ([`crate::freshness`]), and hands every new frame of the exported topics to the zenoh
//! side. It never waits on anything but the arrival queue: subscribers and publishers are
//! iceoryx2's non-blocking safe-overflow ports, and the hand-over to zenoh is a bounded queue
//! used with `try_send`. It counts frames, gaps, drops and refusals per topic and publishes
//! them with its health.

use crate::freshness::{self, Answers, StateRing};
use crate::link::{Incoming, Link, LinkError, Outgoing};
use crate::topics::{self, ExportPort, ImportPort, TopicId, TopicSpec};
use shared::bridge_frames::{bridge_direction, BridgeStats, BridgeTopicStats, MAX_BRIDGED_TOPICS};
use shared::clock::Clock;
use shared::config::Config;
use shared::frames::{service_id, FrameHeader, Health, PolicyCommand};
use shared::ipc::{Ipc, IpcError, BRIDGE_STATS, HEALTH};
use shared::model_frames::ModelStatus;
use shared::shutdown::Shutdown;
use shared::timing::Window;
use shared::units::nanos_from_seconds;
use shared::SCHEMA_VERSION;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{RecvTimeoutError, TrySendError};
use std::time::Duration;

/// Why the bridge could not run.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Shared memory.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// zenoh.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A topic name the configuration check should have refused.
    #[error("unknown topic {0:?} in bridge.export or bridge.import")]
    Topic(String),
}

/// Counters of one topic in one direction.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    frames: u64,
    gaps: u64,
    drops: u64,
    refused: u64,
    last_seq: Option<u64>,
}

impl Counts {
    /// Counts the sequence gap before `seq` (a sequence going back is a restarted publisher).
    fn sequence(&mut self, spec: &TopicSpec, seq: u64) {
        if spec.many_publishers {
            return;
        }
        if let Some(last) = self.last_seq.filter(|l| seq > *l) {
            self.gaps += seq - last - 1;
        }
        self.last_seq = Some(seq);
    }
}

struct Export {
    spec: &'static TopicSpec,
    port: Box<dyn ExportPort>,
    counts: Counts,
    /// The last frame of a topic whose newest value stands until the next one (the model
    /// status), sent again every health period: a far side that connected after it was
    /// published (or lost it) learns the running model all the same.
    last: Option<Vec<u8>>,
}

struct Import {
    spec: &'static TopicSpec,
    port: Box<dyn ImportPort>,
    counts: Counts,
    /// Next sequence number this bridge gives the topic's frames, per publishing service
    /// (health) or for the topic (0); see [`renumbered`].
    next_seq: std::collections::BTreeMap<u32, u64>,
}

/// Whether the bridge numbers the frames it publishes on this topic itself. It is their
/// publisher in this machine's shared memory, so their sequence numbers count up by one per
/// frame it publishes, and frames lost or refused between the machines are counted in the
/// bridge's stats rather than as the local logger's losses. Control states (and device
/// samples, ground truth) keep the lab's numbers: a policy command names the state it
/// answers by them, and the inference process sees a control restart by them going back.
fn renumbered(id: TopicId) -> bool {
    !matches!(
        id,
        TopicId::ControlState | TopicId::DeviceSample | TopicId::SimTruth
    )
}

/// What a run of the bridge did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// Frames exported (sent to zenoh).
    pub exported: u64,
    /// Frames imported (published into shared memory).
    pub imported: u64,
    /// Imported frames refused.
    pub refused: u64,
    /// Frames dropped by the bridge.
    pub dropped: u64,
}

fn specs(names: &[String]) -> Result<Vec<&'static TopicSpec>, BridgeError> {
    names
        .iter()
        .map(|n| topics::by_name(n).ok_or_else(|| BridgeError::Topic(n.clone())))
        .collect()
}

/// Runs the bridge under `prefix` until `shutdown` is raised.
pub fn run(
    config: &Config,
    prefix: &str,
    clock: &dyn Clock,
    shutdown: &Shutdown,
    mut log: Option<&mut shared::health_log::Sender>,
) -> Result<Summary, BridgeError> {
    let b = &config.bridge;
    let export_specs = specs(&b.export)?;
    let import_specs = specs(&b.import)?;
    let ipc = Ipc::open(prefix, "bridge")?;
    let mut exports = Vec::new();
    for spec in &export_specs {
        exports.push(Export {
            spec,
            port: topics::export_port(&ipc, spec.id)?,
            counts: Counts::default(),
            last: None,
        });
    }
    let mut imports = Vec::new();
    for spec in &import_specs {
        imports.push(Import {
            spec,
            port: topics::import_port(&ipc, spec.id)?,
            counts: Counts::default(),
            next_seq: Default::default(),
        });
    }
    // One publisher on the health topic: when the other machine's health frames are imported,
    // the bridge's own go out through the same port (a topic has room for few publishers, and
    // every service on this machine has one).
    let health_import = imports.iter().position(|i| i.spec.id == TopicId::Health);
    let health = match health_import {
        Some(_) => None,
        None => Some(ipc.publisher(HEALTH)?),
    };
    let stats_pub = ipc.publisher(BRIDGE_STATS)?;
    if let Some(warning) = std::fs::read_to_string(crate::link::TCP_CONGESTION_PATH)
        .ok()
        .and_then(|algorithm| crate::link::congestion_warning(b, &algorithm))
    {
        tracing::warn!("bridge: {warning}");
    }
    let mut link = Link::open(b, &export_specs, &import_specs)?;
    let outgoing = link.outgoing.take().expect("a fresh link has its queue");
    tracing::info!(
        "bridge: prefix {prefix}, zenoh keys {}/v{SCHEMA_VERSION}/..., export [{}], import [{}], listen {:?}, connect {:?}",
        b.key_prefix,
        b.export.join(", "),
        b.import.join(", "),
        b.listen,
        b.connect
    );

    let poll = Duration::from_secs_f64(b.poll_period_s);
    let poll_ns = nanos_from_seconds(b.poll_period_s);
    let max_age_ns = nanos_from_seconds(b.command_max_age_s);
    let health_every = nanos_from_seconds(config.runtime.health_period_s);
    let mut ring = StateRing::new();
    let mut next_health = clock.now() + health_every;
    let mut health_seq = 0u64;
    let mut age = Window::new();
    let mut lateness = Window::new();
    let mut period = Window::new();
    let mut buf = Vec::with_capacity(1024);
    let mut last_start = clock.now();
    let mut last_refusal: Option<freshness::Refusal> = None;

    while !shutdown.requested() {
        // Imports: wait for the first at most one poll period, then take all waiting.
        let mut next = match link.incoming.recv_timeout(poll) {
            Ok(m) => Some(m),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let start = clock.now();
        period.record(start - last_start);
        lateness.record((start - last_start).saturating_sub(poll_ns));
        last_start = start;
        while let Some(m) = next {
            let i = &mut imports[m.slot];
            match import(i, &m, &mut ring, max_age_ns, clock.now()) {
                Ok(Some(a)) => age.record(a),
                Ok(None) => {}
                Err(r) => {
                    if last_refusal != Some(r) {
                        tracing::warn!("bridge: refused an imported {}: {r}", i.spec.name);
                        last_refusal = Some(r);
                    }
                }
            }
            next = link.incoming.try_recv().ok();
        }

        // Exports: every frame waiting in shared memory.
        for (slot, e) in exports.iter_mut().enumerate() {
            while e.port.next(&mut buf) {
                let Some(h) = topics::header(&buf) else {
                    continue;
                };
                e.counts.sequence(e.spec, h.seq);
                let attachment = match e.spec.id {
                    TopicId::ControlState => {
                        ring.record(h.seq, h.stamp_ns);
                        None
                    }
                    TopicId::Health => {
                        // Each machine shows its own bridge; the other's stays there.
                        let frame: Health = bytemuck::pod_read_unaligned(&buf);
                        if frame.service == service_id::BRIDGE {
                            continue;
                        }
                        None
                    }
                    TopicId::PolicyCommand => {
                        let c: PolicyCommand = bytemuck::pod_read_unaligned(&buf);
                        match ring.answers(c.state_seq) {
                            Some(a) => Some(a.to_bytes().to_vec()),
                            None => {
                                // Not a state that came through this bridge: the other side
                                // could not judge its age.
                                e.counts.refused += 1;
                                continue;
                            }
                        }
                    }
                    TopicId::ModelStatus => {
                        e.last = Some(buf.clone());
                        None
                    }
                    _ => None,
                };
                let out = Outgoing {
                    slot,
                    bytes: buf.clone(),
                    attachment,
                };
                hand_over(&outgoing, out, &mut e.counts)?;
            }
        }

        let now = clock.now();
        if now >= next_health {
            for (slot, e) in exports.iter_mut().enumerate() {
                if let Some(mut bytes) = e.last.clone() {
                    // Stamped now, in this machine's clock, as the receiver expects of a
                    // frame just sent (a model status's running time is counted from it).
                    if let Some(h) = topics::header(&bytes) {
                        let h = freshness::restamp_header(&h, now);
                        bytes[..std::mem::size_of::<FrameHeader>()]
                            .copy_from_slice(bytemuck::bytes_of(&h));
                    }
                    let out = Outgoing {
                        slot,
                        bytes,
                        attachment: None,
                    };
                    hand_over(&outgoing, out, &mut e.counts)?;
                }
            }
            let (stats, totals) = stats(&exports, &imports, &link, &age, health_seq, now);
            let _ = stats_pub.send_copy(stats);
            let frame = Health {
                header: FrameHeader::new(health_seq, now),
                service: service_id::BRIDGE,
                state: link.peers(),
                ticks: totals.exported + totals.imported,
                missed_ticks: stats.topics.iter().map(|t| t.gaps).sum(),
                faults: totals.refused + totals.dropped,
                period: period.stats(),
                lateness: lateness.stats(),
                ..Health::default()
            };
            if let Some(log) = log.as_mut() {
                // A full ring drops the frame: the log is a courtesy, never a wait.
                let _ = log.push(frame);
            }
            match (&health, health_import) {
                (Some(publisher), _) => {
                    let _ = publisher.send_copy(frame);
                }
                (None, Some(k)) => {
                    imports[k].port.publish(bytemuck::bytes_of(&frame));
                }
                (None, None) => {}
            }
            health_seq += 1;
            next_health = now + health_every;
            age.reset();
            lateness.reset();
            period.reset();
        }
    }
    let (_, totals) = stats(&exports, &imports, &link, &age, health_seq, clock.now());
    Ok(totals)
}

/// Hands a frame to the zenoh side without waiting: a full queue drops it and counts.
fn hand_over(
    outgoing: &std::sync::mpsc::SyncSender<Outgoing>,
    out: Outgoing,
    counts: &mut Counts,
) -> Result<(), BridgeError> {
    match outgoing.try_send(out) {
        Ok(()) => counts.frames += 1,
        Err(TrySendError::Full(_)) => counts.drops += 1,
        Err(TrySendError::Disconnected(_)) => return Err(publisher_gone()),
    }
    Ok(())
}

fn publisher_gone() -> BridgeError {
    BridgeError::Link(LinkError::Thread(std::io::Error::other(
        "the zenoh publishing thread ended",
    )))
}

/// Publishes one arrived frame into shared memory; the command age if it was a policy
/// command, or why it was refused.
fn import(
    i: &mut Import,
    m: &Incoming,
    ring: &mut StateRing,
    max_age_ns: u64,
    now: u64,
) -> Result<Option<u64>, freshness::Refusal> {
    let header = topics::header(&m.bytes).filter(|_| m.bytes.len() == i.spec.size);
    let Some(header) = header.filter(|h| h.schema_version == SCHEMA_VERSION) else {
        // Not a frame of this build's layout: count it, say nothing more specific.
        i.counts.refused += 1;
        return Ok(None);
    };
    i.counts.sequence(i.spec, header.seq);
    let mut age = None;
    let bytes: Vec<u8> = match i.spec.id {
        TopicId::PolicyCommand => {
            let c: PolicyCommand = bytemuck::pod_read_unaligned(&m.bytes);
            let answers = m.attachment.as_deref().and_then(Answers::from_bytes);
            match freshness::restamp_command(&c, answers, ring, max_age_ns, now) {
                Ok(r) => {
                    age = Some(r.age_ns);
                    bytemuck::bytes_of(&r.command).to_vec()
                }
                Err(e) => {
                    i.counts.refused += 1;
                    return Err(e);
                }
            }
        }
        TopicId::ModelStatus => {
            let s: ModelStatus = bytemuck::pod_read_unaligned(&m.bytes);
            bytemuck::bytes_of(&freshness::restamp_model_status(&s, now)).to_vec()
        }
        id => {
            if id == TopicId::ControlState {
                // The stamp as the lab gave it, for the answers of the commands to come.
                ring.record(header.seq, header.stamp_ns);
            }
            let mut b = m.bytes.clone();
            let h = freshness::restamp_header(&header, now);
            b[..std::mem::size_of::<FrameHeader>()].copy_from_slice(bytemuck::bytes_of(&h));
            b
        }
    };
    let mut bytes = bytes;
    if renumbered(i.spec.id) {
        let stream = match i.spec.id {
            TopicId::Health => bytemuck::pod_read_unaligned::<Health>(&bytes).service,
            _ => 0,
        };
        let next = i.next_seq.entry(stream).or_insert(0);
        bytes[..8].copy_from_slice(&next.to_le_bytes());
        *next += 1;
    }
    if i.port.publish(&bytes) {
        i.counts.frames += 1;
    } else {
        i.counts.refused += 1;
    }
    Ok(age)
}

fn stats(
    exports: &[Export],
    imports: &[Import],
    link: &Link,
    age: &Window,
    seq: u64,
    now: u64,
) -> (BridgeStats, Summary) {
    let mut s = BridgeStats {
        header: FrameHeader::new(seq, now),
        peers: link.peers(),
        command_age: age.stats(),
        ..BridgeStats::default()
    };
    let mut totals = Summary::default();
    let rows = exports
        .iter()
        .enumerate()
        .map(|(slot, e)| {
            let zenoh_drops = link.counters.export_drops[slot].load(Ordering::Relaxed);
            (e.spec, bridge_direction::EXPORT, e.counts, zenoh_drops)
        })
        .chain(imports.iter().enumerate().map(|(slot, i)| {
            let queue_drops = link.counters.import_drops[slot].load(Ordering::Relaxed);
            (i.spec, bridge_direction::IMPORT, i.counts, queue_drops)
        }));
    for (k, (spec, direction, c, more_drops)) in rows.enumerate() {
        let row = BridgeTopicStats {
            topic: spec.id as u32,
            direction,
            frames: c.frames,
            gaps: c.gaps,
            drops: c.drops + more_drops,
            refused: c.refused,
        };
        if direction == bridge_direction::EXPORT {
            totals.exported += row.frames;
        } else {
            totals.imported += row.frames;
        }
        totals.refused += row.refused;
        totals.dropped += row.drops;
        if k < MAX_BRIDGED_TOPICS {
            s.topics[k] = row;
            s.topics_used = k as u32 + 1;
        }
    }
    (s, totals)
}
