//! The control process's loop. With `runtime.wait = "event"` it sleeps on the device's
//! `SAMPLE_READY` event; with `"spin"` (the time-triggered fast path) it sleeps to
//! `runtime.spin_margin_s` before the device's next deadline (known from the newest sample's
//! stamp and wake-up lateness) and polls, falling back to the event when a sample does not
//! come within the device's wait. Either way it then runs one [`Controller::step`] on every
//! device sample waiting, in order (normally one; after a late
//! wake-up a few, so the observers see every 1 ms sample as they assume), each with the policy
//! command due at that sample's time ([`PolicySchedule`]: the one the evaluation would use at
//! that tick; never waiting for one), publishing the torque command to the device
//! (and waking it), then the same command and the full control state for the observers
//! (handed to their publisher thread, [`crate::observer_feed`]), and
//! then reading the newest policy command and every new chunk for the next sample: everything a peer's start can
//! slow (iceoryx2 connects a new peer in a port's next send or receive) comes after the
//! device's answer. It measures its period, compute time, lateness (sample stamp to command
//! published) and the device ticks it missed, and publishes them in health frames.
//!
//! With `control.remote.side = "master"` or `"slave"` (master and slave on two machines) the
//! step is that arm's [`SideController`] instead: it publishes its arm's state on its own
//! `bilateral/remote/*_arm` topic and takes the other side's newest from the other topic (the
//! zenoh bridge carries both), and the torque command drives only its arm (the other's torque
//! is 0). The control state holds this arm as measured and the other as received.

use crate::chunk_blend::PolicyFeed;
use crate::controller::{Controller, Output};
use crate::observer_feed::ObserverFeed;
use crate::split_law::{LinkState, Side, SideController};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::ipc::Service as Shm;
use shared::clock::Clock;
use shared::config::{Config, ControlConfig, TeleopSide, WaitStrategy};
use shared::frames::{
    control_flags, ControlMode, ControlState, DeviceSample, FrameHeader, PolicyChunk,
    PolicyCommand, RemoteArm, TorqueCommand,
};
use shared::ipc::{
    self, Ipc, IpcError, COMMAND_READY, COMMAND_TO_DEVICE, LOOP_BACKLOG, MASTER_ARM, POLICY_CHUNK,
    POLICY_COMMAND, SAMPLE_READY, SAMPLE_TO_CONTROL, SLAVE_ARM,
};
use shared::loop_report::{Counters, LoopReport};
use shared::service::Context;
use shared::units::nanos_from_seconds;
use std::time::Duration;

/// Device samples control can fall behind by and still answer each in order.
const SAMPLE_BACKLOG: usize = LOOP_BACKLOG;

/// Chunks control takes in between two ticks at most (a chunked policy publishes one every
/// policy period, 10 ms for model 3; more would mean the loop was stopped).
const CHUNK_BACKLOG: usize = 8;

/// Longest sleep on the sample event before the loop looks at its shutdown flag again.
const IDLE_WAIT: Duration = Duration::from_millis(20);

/// What a run of the loop did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Ticks computed (device samples answered).
    pub ticks: u64,
    /// Device samples never seen (gaps in their sequence numbers).
    pub missed_ticks: u64,
    /// Times the device restarted (its sequence numbers went back).
    pub device_restarts: u64,
    /// Ticks in autonomous mode without a usable policy command (held instead).
    pub policy_stale_ticks: u64,
    /// Ticks of a split teleoperation's side with the link lost (safe instead).
    pub link_lost_ticks: u64,
    /// Ticks whose state and command never reached the observers (their publisher thread got no
    /// CPU for [`crate::observer_feed::RING_TICKS`] ticks).
    pub observer_ticks_dropped: u64,
}

/// Control's health state while one side of a split teleoperation has lost the other (the
/// control modes are 0 to 4).
pub const LINK_LOST_STATE: u32 = 16;

/// Describes the control health state (the mode) for logs.
pub fn describe_mode(state: u32) -> String {
    if state == LINK_LOST_STATE {
        return "link lost (slave holds, master floats)".into();
    }
    ControlMode::from_u32(state)
        .map_or_else(|| format!("unknown mode {state}"), |m| m.name().to_owned())
}

/// Runs the control loop in `mode` until the context's shutdown is raised.
pub fn run(ctx: &mut Context, mode: ControlMode, clock: &dyn Clock) -> Result<Summary, IpcError> {
    let ipc = Ipc::open(ctx.prefix(), "control")?;
    let config = &ctx.config.clone();
    let remote = match config.control.remote.side {
        TeleopSide::Both => None,
        TeleopSide::Master => Some(RemotePorts {
            out: ipc.publisher(MASTER_ARM)?,
            inbox: ipc.buffered(SLAVE_ARM, SAMPLE_BACKLOG)?,
        }),
        TeleopSide::Slave => Some(RemotePorts {
            out: ipc.publisher(SLAVE_ARM)?,
            inbox: ipc.buffered(MASTER_ARM, SAMPLE_BACKLOG)?,
        }),
    };
    let mut ports = Ports {
        samples: ipc.buffered(SAMPLE_TO_CONTROL, SAMPLE_BACKLOG)?,
        policies: ipc.newest(POLICY_COMMAND)?,
        chunks: ipc.buffered(POLICY_CHUNK, CHUNK_BACKLOG)?,
        to_device: ipc.publisher(COMMAND_TO_DEVICE)?,
        observers: ObserverFeed::start(ctx.prefix(), &ctx.setup)?,
        command_ready: ipc.notifier(COMMAND_READY)?,
        remote,
    };
    let sample_ready = ipc.listener(SAMPLE_READY)?;

    let strategy = config.runtime.wait;
    let period = nanos_from_seconds(config.control.period_s);
    let margin = nanos_from_seconds(config.runtime.spin_margin_s);
    // Past this after the device's deadline the device no longer waits for an answer: polling
    // longer is pointless, the event path takes over.
    let answer_window = (period as f64 * config.device.command_wait_fraction) as u64;
    let health_every = ctx.health_every(1);
    let mut report = ctx.report(&ipc, health_every, clock.now())?.with_profile(
        &ipc,
        strategy.kind(),
        &ctx.setup,
    )?;
    let shutdown = ctx.shutdown.clone();
    let mut ticker = Ticker {
        law: Law::new(&config.control, mode),
        config,
        mode,
        notify_at_once: strategy == WaitStrategy::Event,
        summary: Summary::default(),
        last_seq: None,
        last_start: None,
        policies: PolicyFeed::new(period, config.control.chunk_ensemble_decay),
        current_mode: ControlMode::SafeHold as u32,
        next_deadline: None,
        period,
    };

    while !shutdown.requested() {
        let expected = match strategy {
            WaitStrategy::Spin => ticker.next_deadline,
            WaitStrategy::Event => None,
        };
        match expected {
            Some(due) => {
                // The fast path: the device's next sample is due at `due`; wake just before it
                // and poll, up to the end of the device's wait for the answer.
                clock.sleep_until(due.saturating_sub(margin));
                let give_up = due + answer_window;
                let served = loop {
                    let served = ticker.serve(&mut ports, clock, &mut report, true);
                    if served > 0 || shutdown.requested() || clock.now() >= give_up {
                        break served;
                    }
                    std::hint::spin_loop();
                };
                if served == 0 {
                    // Late or stopped device: back to the event path until samples flow.
                    ticker.next_deadline = None;
                }
            }
            None => {
                ipc::wait_for_event(&sample_ready, IDLE_WAIT);
                ticker.serve(&mut ports, clock, &mut report, false);
            }
        }
        let now = clock.now();
        if report.due(now) {
            report.publish(
                now,
                Counters {
                    state: ticker.current_mode,
                    ticks: ticker.summary.ticks,
                    missed_ticks: ticker.summary.missed_ticks,
                    faults: ticker.summary.policy_stale_ticks + ticker.summary.link_lost_ticks,
                },
            );
            report.parts[4].record(clock.now() - now);
        }
    }
    ports.observers.finish()?;
    ticker.summary.observer_ticks_dropped = ports.observers.dropped();
    Ok(ticker.summary)
}

/// The loop's iceoryx2 ports on the sample-to-command path.
struct Ports {
    /// The device's samples, control their only reader.
    samples: Subscriber<Shm, DeviceSample, ()>,
    policies: Subscriber<Shm, PolicyCommand, ()>,
    /// A chunked policy's chunks, every one in order.
    chunks: Subscriber<Shm, PolicyChunk, ()>,
    /// The answer to the device, its only reader.
    to_device: Publisher<Shm, TorqueCommand, ()>,
    /// The same commands and the control state for the observers (inference, logger, viewer,
    /// bridge, recorders), published from a thread.
    observers: ObserverFeed,
    command_ready: Notifier<Shm>,
    /// The split law's exchange with the other side, when this is one side of it.
    remote: Option<RemotePorts>,
}

/// This side's arm out, the other side's in.
struct RemotePorts {
    out: Publisher<Shm, RemoteArm, ()>,
    inbox: Subscriber<Shm, RemoteArm, ()>,
}

/// The controller of this process: both arms, or one side of the split law.
// One of them lives in the loop for the process's life: the size difference costs nothing, a
// box would cost an indirection every tick.
#[allow(clippy::large_enum_variant)]
enum Law {
    Both(Controller),
    Side(SideController),
}

impl Law {
    fn new(config: &ControlConfig, mode: ControlMode) -> Self {
        let side = match config.remote.side {
            TeleopSide::Both => {
                let mut c = Controller::new(config);
                c.set_mode(mode);
                return Law::Both(c);
            }
            TeleopSide::Master => Side::Master,
            TeleopSide::Slave => Side::Slave,
        };
        Law::Side(SideController::new(side, config))
    }

    /// The number of the next tick a policy command is for: the controller's; none for one
    /// side of the split law, which runs no policy.
    fn policy_tick(&self) -> Option<u64> {
        match self {
            Law::Both(c) => Some(c.ticks()),
            Law::Side(_) => None,
        }
    }

    /// One tick on `sample`.
    fn step(
        &mut self,
        sample: &DeviceSample,
        policy: Option<&PolicyCommand>,
        now: u64,
        remote: Option<&mut RemotePorts>,
    ) -> Output {
        let side = match self {
            Law::Both(c) => return c.step(sample, policy, now),
            Law::Side(side) => side,
        };
        // This tick's number: the side counts its ticks (its frames carry the same).
        let n = side.ticks();
        let master = side.side() == Side::Master;
        let own = if master {
            &sample.master_angle
        } else {
            &sample.slave_angle
        };
        let report = side.observe(own, sample.header.stamp_ns);
        if let Some(ports) = remote {
            if let Some(r) = report {
                let _ = ports.out.send_copy(r);
            }
            while let Ok(Some(r)) = ports.inbox.receive() {
                side.receive(r.payload());
            }
        }
        let o = side.command();
        let header = FrameHeader::new(n, sample.header.stamp_ns);
        let (own_arm, other_arm) = (o.arm_state(), o.remote_arm_state());
        let (master_arm, slave_arm) = if master {
            (own_arm, other_arm)
        } else {
            (other_arm, own_arm)
        };
        let (master_torque, slave_torque) = if master {
            (o.motor, [0.0; 3])
        } else {
            ([0.0; 3], o.motor)
        };
        Output {
            state: ControlState {
                header,
                sample_seq: sample.header.seq,
                policy_seq: u64::MAX,
                mode: if o.link == LinkState::Up {
                    ControlMode::Teleoperation as u32
                } else {
                    ControlMode::SafeHold as u32
                },
                flags: o.flags,
                master: master_arm,
                slave: slave_arm,
            },
            command: TorqueCommand {
                header,
                sample_seq: sample.header.seq,
                master_torque,
                slave_torque,
            },
        }
    }
}

/// The loop's state between ticks.
struct Ticker<'a> {
    law: Law,
    config: &'a Config,
    mode: ControlMode,
    /// Wake the device right after the command (it sleeps on the event); on the fast path the
    /// device polls, and the notification follows the state, off the device's path.
    notify_at_once: bool,
    summary: Summary,
    last_seq: Option<u64>,
    last_start: Option<u64>,
    /// The policy commands and chunks received, each used at its moment.
    policies: PolicyFeed,
    current_mode: u32,
    /// The device's next deadline, from the newest sample's stamp and wake-up lateness.
    next_deadline: Option<u64>,
    period: u64,
}

impl Ticker<'_> {
    /// Runs one controller step on every device sample waiting, in order; returns how many.
    fn serve(
        &mut self,
        ports: &mut Ports,
        clock: &dyn Clock,
        report: &mut LoopReport,
        fast: bool,
    ) -> usize {
        let mut served = 0;
        while let Ok(Some(received)) = ports.samples.receive() {
            let sample = *received.payload();
            drop(received);
            let seq = sample.header.seq;
            match self.last_seq {
                Some(last) if seq == last => continue,
                Some(last) if seq < last => {
                    // The device restarted: start the observers afresh.
                    self.summary.device_restarts += 1;
                    self.law = Law::new(&self.config.control, self.mode);
                    // Chunks are for ticks of the old count.
                    self.policies.clear();
                }
                Some(last) => self.summary.missed_ticks += seq - last - 1,
                None => {}
            }
            self.last_seq = Some(seq);
            let start = clock.now();
            if let Some(last) = self.last_start {
                report.period.record(start - last);
            }
            self.last_start = Some(start);
            let policy = self
                .law
                .policy_tick()
                .and_then(|tick| self.policies.at(tick, sample.header.stamp_ns));
            let out = self
                .law
                .step(&sample, policy.as_ref(), start, ports.remote.as_mut());
            let stepped = clock.now();
            let _ = ports.to_device.send_copy(out.command);
            let sent = clock.now();
            if self.notify_at_once {
                let _ = ports.command_ready.notify();
            }
            let woken = clock.now();
            // Off the sample-to-command path: the observers' copies go to their thread (a
            // logger or viewer that (re)started is connected there, not here), and a new
            // inference process is connected in the receives below (iceoryx2 connects a new
            // peer in the port's next send or receive); the policy command read now falls due
            // later.
            ports.observers.offer(out.state, out.command);
            if let Some(p) = ipc::take_newest(&ports.policies) {
                self.policies.offer_command(p);
            }
            let next_tick = self.law.policy_tick();
            while let Ok(Some(chunk)) = ports.chunks.receive() {
                // A malformed chunk is not used (the inference process checks what it sends;
                // this guards the motors against anything else on the topic).
                if let Some(tick) = next_tick {
                    let _ = self.policies.offer_chunk(*chunk.payload(), tick);
                }
            }
            let published = clock.now();
            if !self.notify_at_once {
                let _ = ports.command_ready.notify();
            }
            let end = clock.now();
            report.compute.record(end - start);
            report
                .lateness
                .record(sent.saturating_sub(sample.header.stamp_ns));
            report.parts[0].record(stepped - start);
            report.parts[1].record(sent - stepped);
            report.parts[2].record((woken - sent) + (end - published));
            report.parts[3].record(published - woken);
            report.count_tick(fast);
            self.summary.ticks += 1;
            if out.state.flags & control_flags::POLICY_STALE != 0 {
                self.summary.policy_stale_ticks += 1;
            }
            self.current_mode = if out.state.flags & control_flags::LINK_LOST != 0 {
                self.summary.link_lost_ticks += 1;
                LINK_LOST_STATE
            } else {
                out.state.mode
            };
            self.next_deadline = Some(
                sample
                    .header
                    .stamp_ns
                    .saturating_sub(sample.wake_lateness_ns)
                    + self.period,
            );
            served += 1;
        }
        served
    }
}
