//! The logger process's loop: every few milliseconds it takes every frame waiting on every
//! topic (its subscribers hold seconds of frames), counts sequence gaps per topic (frames lost
//! before they reached the logger, never silently), and writes the frames of the open episode.
//!
//! An episode starts on a START request (or at start-up, from the command line) and ends on
//! STOP, on SIGTERM/SIGINT, or by itself after `ticks` device samples: then it holds exactly the
//! device samples (and simulator truth) numbered `first .. first + ticks`, and the torque
//! commands and control states answering them (also an answer that came before the sample it
//! answers: answers are taken once the episode's first sample is known).

use crate::episode::{
    summary_metadata, Channel, EpisodeError, EpisodeFile, Recordable, SummaryFacts, WriterSettings,
};
use shared::clock::Clock;

use shared::frames::episode_action;
use shared::ipc::{self, Ipc, IpcError, Topic};
use shared::loop_report::Counters;
use shared::service::Context;

use shared::units::nanos_from_seconds;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Time between polls of the topics.
const POLL: Duration = Duration::from_millis(2);
/// Requests older than this are ignored: a logger that starts late must not act on them (ns).
const REQUEST_MAX_AGE_NS: u64 = 2_000_000_000;
/// How long an episode that has its last device sample waits for control's last answers (ns).
const CLOSE_GRACE_NS: u64 = 200_000_000;

/// Why the logger stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// iceoryx2 could not be set up.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// An episode file failed.
    #[error(transparent)]
    Episode(#[from] EpisodeError),
}

/// An episode to start when the logger starts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodePlan {
    /// File name without `.mcap`.
    pub name: String,
    /// Device samples to record; 0 records until stopped.
    pub ticks: u64,
}

/// What a run of the logger did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Summary {
    /// Episodes finished, in order.
    pub episodes: Vec<PathBuf>,
    /// Frames lost per channel (sequence gaps), over the whole run.
    pub lost: [u64; Channel::COUNT],
}

/// Sequence-gap accounting per channel (and per publishing service on the health topic).
#[derive(Debug, Clone, Default)]
struct Gaps {
    last: BTreeMap<(Channel, u32), u64>,
    lost: [u64; Channel::COUNT],
    restarts: [u64; Channel::COUNT],
}

impl Gaps {
    fn observe(&mut self, channel: Channel, stream: u32, seq: u64) {
        let i = channel as usize;
        match self.last.insert((channel, stream), seq) {
            Some(last) if seq > last + 1 => self.lost[i] += seq - last - 1,
            Some(last) if seq <= last => self.restarts[i] += 1,
            _ => {}
        }
    }

    fn total_lost(&self) -> u64 {
        self.lost.iter().sum()
    }
}

/// The open episode.
#[derive(Debug)]
struct Open {
    file: EpisodeFile,
    name: String,
    ticks: u64,
    first: Option<u64>,
    done_at: Option<u64>,
    answered_last: bool,
    lost_at_start: [u64; Channel::COUNT],
    restarts_at_start: [u64; Channel::COUNT],
    started_ns: u64,
}

impl Open {
    fn in_range(&self, device_seq: u64) -> bool {
        match self.first {
            Some(first) => {
                device_seq >= first && (self.ticks == 0 || device_seq < first + self.ticks)
            }
            None => false,
        }
    }

    /// Whether the episode has not seen its first device sample (or simulator truth) yet.
    fn awaits_first_sample(&self) -> bool {
        self.first.is_none()
    }

    fn should_close(&self, now: u64) -> bool {
        match self.done_at {
            Some(done) => self.answered_last || now.saturating_sub(done) >= CLOSE_GRACE_NS,
            None => false,
        }
    }
}

struct Logger<'a> {
    dir: &'a Path,
    settings: WriterSettings,
    gaps: Gaps,
    open: Option<Open>,
    summary: Summary,
    written: u64,
}

impl Logger<'_> {
    fn start(&mut self, name: &str, ticks: u64, now: u64) -> Result<(), ServiceError> {
        self.stop(now)?;
        let file = EpisodeFile::create(self.dir, name, self.settings)?;
        tracing::info!(
            "logger: episode {} started ({} device samples)",
            file.path().display(),
            if ticks == 0 {
                "until stopped".to_owned()
            } else {
                ticks.to_string()
            }
        );
        self.open = Some(Open {
            file,
            name: name.to_owned(),
            ticks,
            first: None,
            done_at: None,
            answered_last: false,
            lost_at_start: self.gaps.lost,
            restarts_at_start: self.gaps.restarts,
            started_ns: now,
        });
        Ok(())
    }

    fn stop(&mut self, now: u64) -> Result<(), ServiceError> {
        let Some(open) = self.open.take() else {
            return Ok(());
        };
        let mut facts = SummaryFacts {
            name: open.name.clone(),
            ticks_requested: open.ticks,
            first_device_seq: open.first,
            started_ns: open.started_ns,
            stopped_ns: now,
            clock: "real-time",
            ..SummaryFacts::default()
        };
        for i in 0..Channel::COUNT {
            facts.lost[i] = self.gaps.lost[i] - open.lost_at_start[i];
            facts.restarts[i] = self.gaps.restarts[i] - open.restarts_at_start[i];
        }
        let lost_total: u64 = facts.lost.iter().sum();
        let meta = summary_metadata(&facts, |c| open.file.count(c));
        let device = open.file.count(Channel::DeviceSample);
        let states = open.file.count(Channel::ControlState);
        let path = open.file.finish(meta)?;
        if lost_total > 0 {
            tracing::warn!("logger: episode {} closed: {device} device samples, {states} control states, {lost_total} frames LOST", path.display());
        } else {
            tracing::info!("logger: episode {} closed: {device} device samples, {states} control states, no loss", path.display());
        }
        self.summary.episodes.push(path);
        Ok(())
    }

    fn take<T: Recordable + Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
        &mut self,
        subscriber: &iceoryx2::port::subscriber::Subscriber<iceoryx2::service::ipc::Service, T, ()>,
        _topic: Topic<T>,
        now: u64,
        range_of: impl Fn(&T) -> Option<(u64, bool)>,
    ) -> Result<(), ServiceError> {
        while let Ok(Some(sample)) = subscriber.receive() {
            let frame: T = *sample.payload();
            drop(sample);
            self.gaps.observe(T::CHANNEL, frame.stream(), frame.seq());
            let Some(open) = self.open.as_mut() else {
                continue;
            };
            // range_of gives (device seq this frame belongs to, whether it may start the episode).
            let keep = match range_of(&frame) {
                None => true,
                Some((device_seq, starts)) => {
                    if starts && open.first.is_none() {
                        open.first = Some(device_seq);
                    }
                    let keep = open.in_range(device_seq);
                    if T::CHANNEL == Channel::DeviceSample
                        && !keep
                        && open.first.is_some_and(|f| device_seq >= f)
                        && open.done_at.is_none()
                    {
                        open.done_at = Some(now);
                    }
                    if T::CHANNEL == Channel::ControlState
                        && open.ticks > 0
                        && open.first.is_some_and(|f| device_seq + 1 == f + open.ticks)
                    {
                        open.answered_last = true;
                    }
                    keep
                }
            };
            if keep {
                open.file.writer().write(&frame, now)?;
                self.written += 1;
            }
        }
        Ok(())
    }
}

/// Runs the logger until the context's shutdown is raised, writing episodes into `dir`.
pub fn run(
    ctx: &mut Context,
    dir: &Path,
    initial: Option<EpisodePlan>,
    clock: &dyn Clock,
) -> Result<Summary, ServiceError> {
    let ipc = Ipc::open(ctx.prefix(), "logger")?;
    let config = &ctx.config.clone();
    let shutdown = ctx.shutdown.clone();
    let device = ipc.recording(ipc::DEVICE_SAMPLE)?;
    let truth = ipc.recording(ipc::SIM_TRUTH)?;
    let commands = ipc.recording(ipc::TORQUE_COMMAND)?;
    let states = ipc.recording(ipc::CONTROL_STATE)?;
    let policies = ipc.recording(ipc::POLICY_COMMAND)?;
    let chunks = ipc.recording(ipc::POLICY_CHUNK)?;
    let healths = ipc.recording(ipc::HEALTH)?;
    let requests = ipc.recording(ipc::EPISODE_REQUEST)?;

    let mut logger = Logger {
        dir,
        settings: WriterSettings::from_config(&config.logger),
        gaps: Gaps::default(),
        open: None,
        summary: Summary::default(),
        written: 0,
    };
    if let Some(plan) = initial {
        logger.start(&plan.name, plan.ticks, clock.now())?;
    }
    let flush_every = nanos_from_seconds(config.logger.flush_period_s);
    let mut next_flush = clock.now() + flush_every;
    let mut report = ctx.report(&ipc, ctx.health_every(1), clock.now())?;
    let mut last_poll: Option<u64> = None;

    loop {
        let stopping = shutdown.requested();
        let now = clock.now();
        if let Some(last) = last_poll {
            report.period.record(now - last);
        }
        last_poll = Some(now);
        while let Ok(Some(sample)) = requests.receive() {
            let request = *sample.payload();
            if now.saturating_sub(request.header.stamp_ns) > REQUEST_MAX_AGE_NS {
                tracing::warn!(
                    "logger: ignored a request {:.1} s old",
                    (now - request.header.stamp_ns) as f64 / 1e9
                );
                continue;
            }
            match (request.action, request.name()) {
                (episode_action::START, Some(name)) => {
                    if let Err(e) = logger.start(name, request.ticks, now) {
                        tracing::error!("logger: cannot start episode {name}: {e}");
                    }
                }
                (episode_action::STOP, _) => logger.stop(now)?,
                (action, name) => tracing::warn!("logger: ignored request {action} for {name:?}"),
            }
        }
        logger.take(&device, ipc::DEVICE_SAMPLE, now, |f| {
            Some((f.header.seq, true))
        })?;
        logger.take(&truth, ipc::SIM_TRUTH, now, |f| Some((f.header.seq, true)))?;
        // Control's answers wait in their subscribers while the open episode has no device
        // sample yet: the device publishes its sample for the observers after control answered
        // it, so the answer to an episode's first sample may come first (it did when the device's
        // first send was still connecting its readers), and taken now it would be dropped as
        // out of the episode.
        if !logger.open.as_ref().is_some_and(Open::awaits_first_sample) {
            logger.take(&commands, ipc::TORQUE_COMMAND, now, |f| {
                Some((f.sample_seq, false))
            })?;
            logger.take(&states, ipc::CONTROL_STATE, now, |f| {
                Some((f.sample_seq, false))
            })?;
        }
        logger.take(&policies, ipc::POLICY_COMMAND, now, |_| None)?;
        logger.take(&chunks, ipc::POLICY_CHUNK, now, |_| None)?;
        logger.take(&healths, ipc::HEALTH, now, |_| None)?;
        if logger.open.as_ref().is_some_and(|o| o.should_close(now)) || stopping {
            logger.stop(now)?;
        }
        if now >= next_flush {
            if let Some(open) = logger.open.as_mut() {
                open.file.writer().flush()?;
            }
            next_flush = now + flush_every;
        }
        report.compute.record(clock.now() - now);
        if report.due(now) {
            report.publish(
                now,
                Counters {
                    state: u32::from(logger.open.is_some()),
                    ticks: logger.written,
                    missed_ticks: 0,
                    faults: logger.gaps.total_lost(),
                },
            );
        }
        if stopping {
            break;
        }
        std::thread::sleep(POLL);
    }
    logger.summary.lost = logger.gaps.lost;
    Ok(logger.summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::clock::MonotonicClock;
    use shared::frames::{ControlState, DeviceSample, FrameHeader, TorqueCommand};
    use std::time::Instant;

    /// The logger's answers to an episode's first samples, published before those samples (as
    /// control's are when the device's first send to the observers is still connecting them),
    /// are in the episode.
    #[test]
    fn answers_that_come_before_their_samples_are_recorded() {
        let prefix = format!("tlogger{}_", std::process::id());
        let dir = tempfile::tempdir().unwrap();
        let mut config = shared::config::Config::default();
        config.runtime.prefix = prefix.clone();
        let spec = shared::service::Spec {
            name: "logger",
            id: shared::frames::service_id::LOGGER,
            describe: shared::health_state::LoggerState::describe,
            realtime_cpu: None,
        };
        let mut ctx = Context::detached(config, spec);
        let shutdown = ctx.shutdown.clone();
        let out = dir.path().to_owned();
        let logger = std::thread::spawn(move || {
            let plan = EpisodePlan {
                name: "answers_first".into(),
                ticks: 3,
            };
            run(&mut ctx, &out, Some(plan), &MonotonicClock::new())
        });

        let ipc = Ipc::open(&prefix, "test").unwrap();
        // The logger's first health frame comes after its subscribers exist.
        let health = ipc.recording(ipc::HEALTH).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while health.receive().unwrap().is_none() {
            assert!(Instant::now() < deadline, "the logger sent no health frame");
            std::thread::sleep(Duration::from_millis(1));
        }
        let states = ipc.publisher(ipc::CONTROL_STATE).unwrap();
        let commands = ipc.publisher(ipc::TORQUE_COMMAND).unwrap();
        let samples = ipc.publisher(ipc::DEVICE_SAMPLE).unwrap();
        for seq in 0..3 {
            let header = FrameHeader::new(seq, 1_000_000 * (seq + 1));
            states
                .send_copy(ControlState {
                    header,
                    sample_seq: seq,
                    ..ControlState::default()
                })
                .unwrap();
            commands
                .send_copy(TorqueCommand {
                    header,
                    sample_seq: seq,
                    ..TorqueCommand::default()
                })
                .unwrap();
        }
        // Many of the logger's polls see the answers without their samples (a logger that took
        // them now would drop them).
        std::thread::sleep(POLL * 25);
        // The fourth is past the episode: it tells the logger the episode has all its samples.
        for seq in 0..4 {
            samples
                .send_copy(DeviceSample {
                    header: FrameHeader::new(seq, 1_000_000 * (seq + 1)),
                    ..DeviceSample::default()
                })
                .unwrap();
        }
        let path = dir.path().join("answers_first.mcap");
        let deadline = Instant::now() + Duration::from_secs(10);
        let episode = loop {
            if logger.is_finished() {
                panic!("the logger stopped: {:?}", logger.join());
            }
            // The episode closes by itself once the answer to its last sample is in.
            if let Some(e) = crate::reader::read_episode(&path)
                .ok()
                .filter(|e| e.summary.is_some())
            {
                break e;
            }
            assert!(Instant::now() < deadline, "the episode never closed");
            std::thread::sleep(Duration::from_millis(5));
        };
        shutdown.request();
        logger.join().unwrap().unwrap();
        drop((states, commands, samples, health, ipc));
        shared::ipc::remove_prefix_files(&prefix);
        assert_eq!(
            episode
                .device_samples
                .iter()
                .map(|s| s.header.seq)
                .collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
        assert_eq!(
            episode
                .control_states
                .iter()
                .map(|s| s.sample_seq)
                .collect::<Vec<_>>(),
            vec![0, 1, 2],
            "the answers that came first are in the episode"
        );
        assert_eq!(
            episode
                .torque_commands
                .iter()
                .map(|s| s.sample_seq)
                .collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
    }
}
