//! Control's state and torque command for the observers (the inference process, the logger,
//! the viewer, the bridge, recorders), published by a thread of the control process instead of
//! the loop. iceoryx2 connects a new subscriber inside the publisher's next `send`: a reader
//! that (re)starts costs that send a new connection's mapping and first touches, up to
//! milliseconds on a loaded host, and the loop lost ticks to it whenever a logger restarted
//! (issue 29). The loop now hands each tick's pair to this thread through a wait-free
//! single-producer single-consumer ring (rtrb: no allocation, no lock; a full ring drops the
//! pair and counts it) and wakes it (`Thread::unpark`: an atomic, and a futex wake only when
//! the thread sleeps). The thread runs on the loop's CPU one real-time priority below it (normal
//! scheduling when the loop has none or priority 1), so it publishes as soon as the loop sleeps
//! and the loop preempts it whenever the next sample comes.
//!
//! The thread has its own iceoryx2 node (`control-observers`): iceoryx2's ports belong to the
//! thread that made them.

use shared::frames::{ControlState, TorqueCommand};
use shared::ipc::{Ipc, IpcError, CONTROL_STATE, TORQUE_COMMAND};
use shared::realtime::Setup;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::{JoinHandle, Thread};
use std::time::Duration;

/// Ticks the ring holds: half a second of a thread that got no CPU before pairs are dropped.
pub const RING_TICKS: usize = 512;

/// Longest sleep of the thread before it looks whether the loop has gone.
const IDLE_WAIT: Duration = Duration::from_millis(20);

/// One tick for the observers.
#[derive(Debug, Clone, Copy, Default)]
struct Pair {
    state: ControlState,
    command: TorqueCommand,
}

/// The loop's end: hands pairs to the publishing thread.
pub struct ObserverFeed {
    ring: Option<rtrb::Producer<Pair>>,
    thread: Thread,
    join: Option<JoinHandle<Result<(), IpcError>>>,
    dropped: Arc<AtomicU64>,
}

impl std::fmt::Debug for ObserverFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObserverFeed")
            .field("dropped", &self.dropped())
            .finish()
    }
}

/// The real-time priority of the publishing thread for a loop at `loop_priority` (0: none):
/// one below it, or 0 (normal scheduling) when there is none below.
pub fn thread_priority(loop_priority: u32) -> u8 {
    loop_priority.saturating_sub(1).min(99) as u8
}

impl ObserverFeed {
    /// Starts the publishing thread under `prefix`, beside a loop granted `setup`; returns once
    /// its publishers are open (or why they could not be).
    pub fn start(prefix: &str, setup: &Setup) -> Result<Self, IpcError> {
        let (mut tx, mut rx) = rtrb::RingBuffer::<Pair>::new(RING_TICKS);
        prefault(&mut tx, &mut rx);
        let dropped = Arc::new(AtomicU64::new(0));
        let priority = thread_priority(setup.priority());
        let cpu = setup.cpu();
        let prefix = prefix.to_owned();
        let (opened_tx, opened_rx) = mpsc::sync_channel::<Result<(), IpcError>>(1);
        let seen_dropped = dropped.clone();
        let join = std::thread::Builder::new()
            .name("control-observers".into())
            .spawn(move || {
                let granted = shared::realtime::pin_this_thread(priority, cpu);
                let opened = open(&prefix);
                let (ipc, states, commands) = match opened {
                    Ok(ports) => {
                        let _ = opened_tx.send(Ok(()));
                        ports
                    }
                    Err(e) => {
                        // `start` returns it.
                        let _ = opened_tx.send(Err(e));
                        return Ok(());
                    }
                };
                tracing::info!("control: observers' publisher thread, {granted}");
                let mut reported = 0;
                loop {
                    while let Ok(p) = rx.pop() {
                        let _ = commands.send_copy(p.command);
                        let _ = states.send_copy(p.state);
                    }
                    let lost = seen_dropped.load(Ordering::Relaxed);
                    if lost != reported {
                        tracing::warn!(
                            "control: {} ticks not published for the observers (the publisher thread got no CPU for {RING_TICKS} ticks)",
                            lost - reported
                        );
                        reported = lost;
                    }
                    if rx.is_abandoned() {
                        // The loop has ended: what it pushed last is out above.
                        if rx.is_empty() {
                            break;
                        }
                        continue;
                    }
                    std::thread::park_timeout(IDLE_WAIT);
                }
                drop((states, commands));
                drop(ipc);
                Ok(())
            })
            .map_err(|e| IpcError::Open {
                what: "start the observers' publisher thread",
                name: "control-observers".into(),
                reason: e.to_string(),
            })?;
        let thread = join.thread().clone();
        let opened = opened_rx.recv().unwrap_or_else(|_| {
            Err(IpcError::Open {
                what: "start the observers' publisher thread",
                name: "control-observers".into(),
                reason: "the thread ended before opening its publishers".into(),
            })
        });
        if let Err(e) = opened {
            let _ = join.join();
            return Err(e);
        }
        Ok(Self {
            ring: Some(tx),
            thread,
            join: Some(join),
            dropped,
        })
    }

    /// Hands one tick's state and command to the thread; wait-free. A full ring drops the pair
    /// (counted in [`ObserverFeed::dropped`]).
    pub fn offer(&mut self, state: ControlState, command: TorqueCommand) {
        let Some(ring) = self.ring.as_mut() else {
            return;
        };
        if ring.push(Pair { state, command }).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        self.thread.unpark();
    }

    /// Pairs dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Publishes what is left, closes the thread's publishers and ends it.
    pub fn finish(&mut self) -> Result<(), IpcError> {
        self.ring = None;
        self.thread.unpark();
        match self.join.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(IpcError::Open {
                what: "end the observers' publisher thread",
                name: "control-observers".into(),
                reason: "the thread panicked".into(),
            }),
            None => Ok(()),
        }
    }
}

impl Drop for ObserverFeed {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// Touches every slot of the ring once, so that the loop's pushes never fault a page in (the
/// process locks memory on first touch, and a fault can wait on the memory-map lock that a new
/// connection in the thread holds).
fn prefault(tx: &mut rtrb::Producer<Pair>, rx: &mut rtrb::Consumer<Pair>) {
    for _ in 0..2 {
        while tx.push(Pair::default()).is_ok() {}
        while rx.pop().is_ok() {}
    }
}

type Ports = (
    Ipc,
    iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, ControlState, ()>,
    iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, TorqueCommand, ()>,
);

fn open(prefix: &str) -> Result<Ports, IpcError> {
    let ipc = Ipc::open(prefix, "control-observers")?;
    let states = ipc.publisher(CONTROL_STATE)?;
    let commands = ipc.publisher(TORQUE_COMMAND)?;
    Ok((ipc, states, commands))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frames::FrameHeader;

    #[test]
    fn the_thread_sits_one_priority_below_the_loop_or_at_normal_scheduling() {
        assert_eq!(thread_priority(40), 39);
        assert_eq!(thread_priority(2), 1);
        assert_eq!(thread_priority(1), 0);
        assert_eq!(thread_priority(0), 0);
    }

    #[test]
    fn every_tick_offered_reaches_a_reader_in_order_and_the_last_ones_on_finish() {
        let prefix = format!("bilateral_observer_feed_{}_", std::process::id());
        let reader = Ipc::open(&prefix, "reader").unwrap();
        let mut feed = ObserverFeed::start(&prefix, &shared::realtime::prepare(0, None)).unwrap();
        let states = reader.recording(CONTROL_STATE).unwrap();
        let commands = reader.recording(TORQUE_COMMAND).unwrap();
        // The subscribers exist before the first send: the history of one would hide a loss.
        for seq in 0..300u64 {
            let header = FrameHeader::new(seq, 1_000_000 * seq);
            feed.offer(
                ControlState {
                    header,
                    ..ControlState::default()
                },
                TorqueCommand {
                    header,
                    sample_seq: seq,
                    ..TorqueCommand::default()
                },
            );
            if seq % 50 == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        feed.finish().unwrap();
        let mut got_states = Vec::new();
        while let Ok(Some(s)) = states.receive() {
            got_states.push(s.payload().header.seq);
        }
        let mut got_commands = Vec::new();
        while let Ok(Some(c)) = commands.receive() {
            got_commands.push(c.payload().sample_seq);
        }
        let expected: Vec<u64> = (0..300).collect();
        assert_eq!(feed.dropped(), 0);
        assert_eq!(got_states, expected);
        assert_eq!(got_commands, expected);
    }

    #[test]
    fn a_full_ring_drops_and_counts_instead_of_waiting() {
        // A feed whose reader never takes anything (the thread that would is this one).
        let (tx, rx) = rtrb::RingBuffer::<Pair>::new(RING_TICKS);
        let mut feed = ObserverFeed {
            ring: Some(tx),
            thread: std::thread::current(),
            join: None,
            dropped: Arc::new(AtomicU64::new(0)),
        };
        for _ in 0..RING_TICKS + 5 {
            feed.offer(ControlState::default(), TorqueCommand::default());
        }
        assert_eq!(feed.dropped(), 5);
        assert_eq!(rx.slots(), RING_TICKS);
        feed.finish().unwrap();
    }
}
