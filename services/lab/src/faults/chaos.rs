//! Seeded compound chaos (`bilateral faults --chaos --seed N --faults K --seconds S`, and
//! `tests/faults.rs`): one autonomous run of the real processes under the [`Supervisor`] `up`
//! uses, and K faults drawn from the seed (SIGKILL, SIGSTOP of a random length, SIGTERM) on
//! random services at random times, some of them overlapping on different services, as a bad
//! day in a lab has them. The schedule is pure ([`Schedule::draw`]) and printed before the run,
//! so a failing seed can be rerun; [`judge`] checks, on the recorder's frames and the
//! supervisor's events, every invariant the matrix checks of one fault: no torque out of range
//! or NaN, zero torque within 3 ticks of control's last command whenever control is a victim
//! (and zero until it sends again), control answering every device sample unless it is a
//! victim, every restarted or continued service reporting health within 1 s, every fault
//! taking effect, no service exiting that was not a victim, no dead iceoryx2 node left, and the
//! episode complete or cut short and readable.

use super::observe::{Recorder, Seen};
use super::verdict::REJOIN_MS;
use super::Setup;
use nix::sys::signal::Signal;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rig::process::Service;
use rig::supervisor::{Env, Event, EventKind, RestartPolicy, Supervisor};
use rig::topology::{Plan, Topology};
use shared::clock::{Clock, MonotonicClock};
use shared::frames::service_id;
use shared::frames::ControlMode;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A fault of a chaos run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum ChaosFault {
    /// SIGKILL; the supervisor restarts it.
    Kill,
    /// SIGSTOP, then SIGCONT this long after.
    Stop(Duration),
    /// SIGTERM (a clean exit); the supervisor restarts it.
    Term,
}

impl ChaosFault {
    /// Its name in the table, e.g. `SIGSTOP 1.24 s`.
    pub fn name(&self) -> String {
        match self {
            ChaosFault::Kill => "SIGKILL".into(),
            ChaosFault::Stop(d) => format!("SIGSTOP {:.2} s", d.as_secs_f64()),
            ChaosFault::Term => "SIGTERM".into(),
        }
    }

    fn restarts(&self) -> bool {
        !matches!(self, ChaosFault::Stop(_))
    }
}

/// One fault of a schedule.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Planned {
    /// When, after the bench has started.
    pub at: Duration,
    /// On which service.
    pub victim: Service,
    /// What.
    pub fault: ChaosFault,
}

impl Planned {
    /// Until when its victim is taken by it: the SIGCONT and 1 s more for a stop; the exit,
    /// the supervisor's 0.5 s and a start for a kill or a SIGTERM.
    fn busy_until(&self) -> Duration {
        self.at
            + match self.fault {
                ChaosFault::Stop(d) => d + Duration::from_secs(1),
                _ => BUSY_AFTER_RESTART,
            }
    }
}

/// How long a killed or terminated service is left alone before its next fault: its restart
/// 0.5 s later and a start (loading the policy and ONNX Runtime takes the inference process
/// most of a second on a loaded host).
const BUSY_AFTER_RESTART: Duration = Duration::from_secs(3);
/// The run before the first fault, and after the last one's end.
const WARM_UP: Duration = Duration::from_secs(2);
const COOL_DOWN: Duration = Duration::from_secs(3);
/// The restarting faults one service may take within 60 s: with its first start, the 5 starts
/// the supervisor allows (`StartLimitBurst=5`).
const RESTARTS_PER_MINUTE: usize = rig::restart::START_LIMIT_BURST - 1;
/// The services a chaos run picks from: those of the autonomous run.
pub const VICTIMS: [Service; 4] = [
    Service::Device,
    Service::Control,
    Service::Inference,
    Service::Logger,
];

/// The faults of a chaos run, drawn from a seed.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Schedule {
    /// The seed it was drawn from.
    pub seed: u64,
    /// The run's length (s).
    pub seconds: f64,
    /// The faults, in time order.
    pub faults: Vec<Planned>,
    /// A negative control: a service made slow at a time, which the judge is not told of
    /// (none in a drawn schedule).
    pub hidden: Option<Hidden>,
}

/// A service made slow during a chaos run without the judge knowing
/// ([`super::slowness::Slowness`]): the run must then fail.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Hidden {
    /// When, from the run's start.
    pub at: Duration,
    /// The service.
    pub victim: Service,
    /// How.
    pub slowness: super::slowness::Slowness,
}

/// Why a schedule could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    /// The run is too short for its warm-up and cool-down.
    #[error("a chaos run needs at least {min:.0} s (--seconds {seconds})")]
    TooShort {
        /// What was asked for.
        seconds: f64,
        /// The least.
        min: f64,
    },
    /// The faults do not fit.
    #[error(
        "cannot place {faults} faults in {seconds} s: each service takes one fault at a time \
         (a kill or SIGTERM holds it {busy} s, a stop its length and 1 s) and at most \
         {per_minute} restarts a minute; ask for fewer faults or more seconds"
    )]
    DoesNotFit {
        /// Faults asked for.
        faults: usize,
        /// Seconds asked for.
        seconds: f64,
        /// See [`BUSY_AFTER_RESTART`].
        busy: u64,
        /// See [`RESTARTS_PER_MINUTE`].
        per_minute: usize,
    },
}

impl Schedule {
    /// Draws `count` faults on [`VICTIMS`] within a run of `seconds`: times uniform between
    /// the warm-up and the cool-down, a third of them close behind an earlier fault on another
    /// service (within 0.8 s, so faults overlap); kinds SIGKILL 40 %, SIGSTOP 35 % (0.2-2.5 s),
    /// SIGTERM 25 %. A service takes one fault at a time and at most 4 restarting faults a
    /// minute (so the supervisor never gives up on a schedule); a draw that does not fit is
    /// drawn again, and a schedule that cannot be placed is an error. Deterministic in `seed`.
    pub fn draw(seed: u64, count: usize, seconds: f64) -> Result<Schedule, ScheduleError> {
        let min = (WARM_UP + COOL_DOWN + Duration::from_secs(5)).as_secs_f64();
        if !seconds.is_finite() || seconds < min {
            return Err(ScheduleError::TooShort { seconds, min });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let first = WARM_UP.as_secs_f64();
        let last = seconds - COOL_DOWN.as_secs_f64();
        let mut faults: Vec<Planned> = Vec::with_capacity(count);
        let mut attempts = 0;
        while faults.len() < count {
            attempts += 1;
            if attempts > 20_000 {
                return Err(ScheduleError::DoesNotFit {
                    faults: count,
                    seconds,
                    busy: BUSY_AFTER_RESTART.as_secs(),
                    per_minute: RESTARTS_PER_MINUTE,
                });
            }
            let victim = VICTIMS[rng.gen_range(0..VICTIMS.len())];
            let fault = match rng.gen_range(0..100) {
                0..40 => ChaosFault::Kill,
                40..75 => ChaosFault::Stop(Duration::from_millis(rng.gen_range(200..=2500))),
                _ => ChaosFault::Term,
            };
            let near: Vec<&Planned> = faults.iter().filter(|p| p.victim != victim).collect();
            let at = if !near.is_empty() && rng.gen_bool(1.0 / 3.0) {
                near[rng.gen_range(0..near.len())].at.as_secs_f64() + rng.gen_range(0.0..0.8)
            } else {
                rng.gen_range(first..last)
            };
            let candidate = Planned {
                at: Duration::from_secs_f64(at),
                victim,
                fault,
            };
            if at < first || candidate.busy_until().as_secs_f64() > seconds - 1.0 {
                continue;
            }
            let mine: Vec<&Planned> = faults.iter().filter(|p| p.victim == victim).collect();
            let overlaps = mine
                .iter()
                .any(|p| candidate.at < p.busy_until() && p.at < candidate.busy_until());
            let restarts_near = mine
                .iter()
                .filter(|p| {
                    p.fault.restarts() && p.at.abs_diff(candidate.at) < Duration::from_secs(60)
                })
                .count();
            if overlaps || (fault.restarts() && restarts_near >= RESTARTS_PER_MINUTE) {
                continue;
            }
            faults.push(candidate);
        }
        faults.sort_by_key(|p| p.at);
        Ok(Schedule {
            seed,
            seconds,
            faults,
            hidden: None,
        })
    }

    /// Pairs of faults (by index) whose victims are taken at the same time.
    pub fn overlapping(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for (i, a) in self.faults.iter().enumerate() {
            for (j, b) in self.faults.iter().enumerate().skip(i + 1) {
                if b.at < a.busy_until() && a.at < b.busy_until() {
                    out.push((i, j));
                }
            }
        }
        out
    }

    /// The schedule in words, a line per fault, to rerun a failing seed by.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "chaos seed {}: {} faults in {:.0} s (rerun: bilateral faults --chaos --seed {} --faults {} --seconds {})\n",
            self.seed,
            self.faults.len(),
            self.seconds,
            self.seed,
            self.faults.len(),
            self.seconds
        );
        for (i, p) in self.faults.iter().enumerate() {
            s.push_str(&format!(
                "  #{:<2} {:>6.2} s  {:<20} {}\n",
                i + 1,
                p.at.as_secs_f64(),
                p.victim.binary(),
                p.fault.name()
            ));
        }
        if let Some(h) = &self.hidden {
            s.push_str(&format!(
                "  and, not told to the judge: {:>6.2} s  {:<20} {}\n",
                h.at.as_secs_f64(),
                h.victim.binary(),
                h.slowness.name()
            ));
        }
        s
    }
}

/// What was done for one planned fault, in `CLOCK_MONOTONIC` ns.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Done {
    /// When its signal was sent: the moment before the call, the earliest at which its effect
    /// can show; `None` if it could not be sent (the reason is in `error`).
    pub sent_ns: Option<u64>,
    /// How long sending it took to return (ns). The victim runs at a real-time priority and
    /// can act on the signal, on the sender's CPU, before the sender runs again: a SIGTERMed
    /// control was seen exiting, and the device zeroing its torque, before a `kill` returned
    /// 3-6 ms later.
    pub send_took_ns: u64,
    /// The SIGCONT of a stop: the moment before the call.
    pub continued_ns: Option<u64>,
    /// Why its signal could not be sent.
    pub error: Option<String>,
}

/// The outcome of one fault.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FaultOutcome {
    /// The fault.
    pub planned: Planned,
    /// Other faults (1-based) its victim's time overlaps.
    pub overlaps: Vec<usize>,
    /// What it did: the exit seen, or how long the victim was quiet.
    pub effect: String,
    /// From the restart or the SIGCONT to the victim's first health (ms).
    pub back_ms: Option<f64>,
    /// For control: device ticks from its last command to zero torque.
    pub safe_torque_ticks: Option<u64>,
    /// How long sending its signal took to return (ms): a real-time victim on the sender's CPU
    /// acts on it before the sender runs again.
    pub send_took_ms: f64,
    /// For control: from the signal to the device's first zero-torque sample (ms; negative
    /// when the zero began before the signal, control having stopped answering first).
    pub zero_after_ms: Option<f64>,
    /// What failed for this fault.
    pub failures: Vec<String>,
}

/// The outcome of a chaos run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ChaosOutcome {
    /// The schedule run.
    pub schedule: Schedule,
    /// Per fault.
    pub faults: Vec<FaultOutcome>,
    /// Failures of the run as a whole (torque, answers, dead nodes, the episode, exits).
    pub failures: Vec<String>,
    /// Device samples seen, and those control did not answer outside its victims' windows.
    pub samples: usize,
    /// Device samples control did not answer while it was not a victim and the host was on
    /// time.
    pub unanswered: u64,
    /// Those a witness excused, by being late itself by at least half as long then (the
    /// host's).
    pub unanswered_host: u64,
    /// Device ticks control answered too late outside its and the device's faults: (its own,
    /// the host's, ticks judged).
    pub late_answers: (u64, u64, u64),
    /// Of the ticks in the 0.5 s after a restart (a reader joining), those control answered
    /// late with the host on time, and the ticks: counted apart, not judged.
    pub late_while_joining: (u64, u64),
    /// The host's noise over the run: the larger share of deadlines the two witnesses missed.
    pub host_noise: f64,
    /// The noise, when it was above [`shared::witness::NOISY_SHARE`]: the run is not judged
    /// (neither a pass nor a failure of the runtime; [`run_judged`] runs it again).
    pub not_judged: Option<f64>,
    /// Largest motor torque applied, as a fraction of its limit.
    pub max_torque_fraction: f64,
    /// Restarts the supervisor made, per service.
    pub restarts: Vec<(String, u32)>,
    /// How the episode ended: complete, or cut short, with its samples and lost frames.
    pub episode: String,
}

impl ChaosOutcome {
    /// Nothing failed.
    pub fn passed(&self) -> bool {
        self.failures.is_empty() && self.faults.iter().all(|f| f.failures.is_empty())
    }

    /// Every failure, the fault's number first where it is one fault's.
    pub fn all_failures(&self) -> Vec<String> {
        let mut out = self.failures.clone();
        for (i, f) in self.faults.iter().enumerate() {
            out.extend(f.failures.iter().map(|r| format!("#{}: {r}", i + 1)));
        }
        out
    }

    /// The table of what each fault did (Markdown), then the run's line.
    pub fn table(&self) -> String {
        let mut s = String::from(
            "| # | at | victim | fault | overlaps | effect | back after | outcome |\n|---|---|---|---|---|---|---|---|\n",
        );
        for (i, f) in self.faults.iter().enumerate() {
            let back = match (f.back_ms, f.safe_torque_ticks) {
                (Some(ms), Some(t)) => format!("{ms:.0} ms (zero torque after {t} ticks)"),
                (Some(ms), None) => format!("{ms:.0} ms"),
                (None, _) => "-".into(),
            };
            let overlaps = if f.overlaps.is_empty() {
                "-".into()
            } else {
                f.overlaps
                    .iter()
                    .map(|o| format!("#{o}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            s.push_str(&format!(
                "| {} | {:.2} s | {} | {} | {overlaps} | {} | {back} | {} |\n",
                i + 1,
                f.planned.at.as_secs_f64(),
                f.planned.victim.binary().trim_start_matches("bilateral-"),
                f.planned.fault.name(),
                f.effect,
                if f.failures.is_empty() {
                    "pass".to_owned()
                } else {
                    format!("FAIL: {}", f.failures.join("; "))
                }
            ));
        }
        let restarts = self
            .restarts
            .iter()
            .map(|(s, n)| format!("{s} {n}"))
            .collect::<Vec<_>>()
            .join(", ");
        s.push_str(&format!(
            "\nrun: {} device samples, {} unanswered by control outside its faults ({} more excused by a witness late by half as long), {} of {} ticks answered late ({} more excused; {} of {} in the 0.5 s after a restart, not judged), host noise {:.2} % of the witnesses' deadlines, largest torque {:.0} % of its limit, restarts: {}; episode {}; {}\n",
            self.samples,
            self.unanswered,
            self.unanswered_host,
            self.late_answers.0,
            self.late_answers.2,
            self.late_answers.1,
            self.late_while_joining.0,
            self.late_while_joining.1,
            self.host_noise * 100.0,
            self.max_torque_fraction * 100.0,
            if restarts.is_empty() { "none".into() } else { restarts },
            self.episode,
            if self.passed() {
                "every invariant held".to_owned()
            } else {
                format!("FAILED: {}", self.failures.join("; "))
            }
        ));
        s
    }
}

/// How long after a restart control's late answers are counted apart (a reader joining), ns.
const JOIN_NS: u64 = 500_000_000;

/// The episode a chaos run records.
pub const EPISODE: &str = "chaos";

/// Runs `schedule` until it is judged (its witnesses saw a host quiet enough,
/// [`ChaosOutcome::not_judged`]), at most [`super::JUDGE_ATTEMPTS`] times, each attempt in its
/// own directory under `dir`; returns the last outcome, which is "not judged" only if every
/// attempt was.
pub fn run_judged(schedule: &Schedule, setup: &Setup, dir: &Path) -> anyhow::Result<ChaosOutcome> {
    let mut outcome = run(schedule, setup, &dir.join("attempt-1"))?;
    for attempt in 2..=super::JUDGE_ATTEMPTS {
        if outcome.not_judged.is_none() {
            break;
        }
        tracing::warn!(
            "chaos seed {}: {} (attempt {} of {}); running it again",
            schedule.seed,
            outcome.failures.join("; "),
            attempt - 1,
            super::JUDGE_ATTEMPTS
        );
        outcome = run(schedule, setup, &dir.join(format!("attempt-{attempt}")))?;
    }
    Ok(outcome)
}

/// Runs `schedule` on the bench `setup` describes (model 2 on a 15-degree ruler, as the
/// matrix), in `dir` (its episode and the services' log). A run that could not be set up is an
/// error; everything after the bench is up is judged.
pub fn run(schedule: &Schedule, setup: &Setup, dir: &Path) -> anyhow::Result<ChaosOutcome> {
    let prefix = format!("{}c{}_{}_", setup.prefix, std::process::id(), schedule.seed);
    let episodes = dir.join("episodes");
    std::fs::create_dir_all(&episodes)?;
    let log = dir.join("services.log");
    let plan = Plan {
        mode: ControlMode::AutonomousModel2,
        seed: Some(1),
        angle: Some(15.0),
        out: Some(&episodes),
        episode: Some((EPISODE, 0)),
        model: Some(&setup.model),
        view: false,
    };
    let clock = MonotonicClock::new();
    let period = shared::units::nanos_from_seconds(setup.limits.control.period_s);
    let rt = &setup.limits.runtime;
    let seconds = schedule.seconds + 30.0;
    let recorder = Recorder::start(
        &prefix,
        shared::witness::Settings::beside_loops(period, rt, seconds),
    );
    let config = setup.config.as_deref();
    let started_ns = clock.now();
    let mut bench = Supervisor::start(
        Topology::local(&plan),
        Env::local(&prefix, config, Some(&log)),
    )?
    .with_policy(RestartPolicy::Always);
    let origin = std::time::Instant::now();

    // Every signal in time order: a stop is a SIGSTOP and, later, its SIGCONT.
    let mut actions: Vec<(Duration, usize, Signal)> = Vec::new();
    for (i, p) in schedule.faults.iter().enumerate() {
        match p.fault {
            ChaosFault::Kill => actions.push((p.at, i, Signal::SIGKILL)),
            ChaosFault::Term => actions.push((p.at, i, Signal::SIGTERM)),
            ChaosFault::Stop(d) => {
                actions.push((p.at, i, Signal::SIGSTOP));
                actions.push((p.at + d, i, Signal::SIGCONT));
            }
        }
    }
    actions.sort_by_key(|a| a.0);
    let mut done = vec![Done::default(); schedule.faults.len()];
    let mut gave_up = None;
    let mut hidden = schedule.hidden;
    // The negative control's slowness, played when its time comes (the supervisor waits
    // meanwhile); the judge is not told.
    let mut play_hidden =
        |bench: &mut Supervisor, gave_up: &mut Option<String>, before: Duration| {
            let Some(h) = hidden.filter(|h| h.at <= before) else {
                return;
            };
            hidden = None;
            if gave_up.is_none() {
                *gave_up = bench.supervise_until(&shared::shutdown::Shutdown::new(), || {
                    origin.elapsed() >= h.at
                });
            }
            if let Err(e) = h.slowness.inflict(
                |s| bench.signal(h.victim, s).map_err(|_| nix::Error::ESRCH),
                &clock,
            ) {
                tracing::warn!("the hidden slowness of {} stopped: {e}", h.victim.binary());
            }
        };
    for (at, i, signal) in actions {
        play_hidden(&mut bench, &mut gave_up, at);
        if gave_up.is_none() {
            gave_up = bench.supervise_until(&shared::shutdown::Shutdown::new(), || {
                origin.elapsed() >= at
            });
        }
        let victim = schedule.faults[i].victim;
        if signal == Signal::SIGCONT {
            if done[i].sent_ns.is_some() {
                // A stopped process is always there to continue: nothing else is done to
                // its victim meanwhile.
                let before = clock.now();
                let _ = bench.signal(victim, signal);
                done[i].continued_ns = Some(before);
            }
            continue;
        }
        let before = clock.now();
        match bench.signal(victim, signal) {
            Ok(()) => {
                done[i].sent_ns = Some(before);
                done[i].send_took_ns = clock.now() - before;
            }
            Err(e) => done[i].error = Some(e.to_string()),
        }
    }
    play_hidden(&mut bench, &mut gave_up, Duration::MAX);
    if gave_up.is_none() {
        let end = Duration::from_secs_f64(schedule.seconds);
        gave_up = bench.supervise_until(&shared::shutdown::Shutdown::new(), || {
            origin.elapsed() >= end
        });
    }
    let down_at_end: Vec<Service> = VICTIMS
        .iter()
        .copied()
        .filter(|s| !bench.is_running(*s))
        .collect();
    let dead_nodes = shared::ipc::dead_nodes(&prefix).unwrap_or(usize::MAX);
    let seen = recorder.finish().map_err(anyhow::Error::from);
    let events = bench.events().to_vec();
    let restarts = bench
        .restarts()
        .into_iter()
        .map(|(s, n)| (s.binary().to_owned(), n))
        .collect();
    bench.stop();
    shared::ipc::remove_prefix_files(&prefix);
    let run = Run {
        schedule,
        done: &done,
        events: &events,
        started_ns,
        gave_up,
        down_at_end,
        dead_nodes,
        episodes,
        restarts,
    };
    Ok(judge(&run, &seen?, &setup.limits))
}

/// Everything [`judge`] needs besides the recorder's frames.
#[derive(Debug, Clone)]
pub struct Run<'a> {
    /// The schedule.
    pub schedule: &'a Schedule,
    /// What was done, per fault.
    pub done: &'a [Done],
    /// The supervisor's events.
    pub events: &'a [Event],
    /// When the services were first started.
    pub started_ns: u64,
    /// The supervisor's reason, if it gave up on a service.
    pub gave_up: Option<String>,
    /// Services not running at the end.
    pub down_at_end: Vec<Service>,
    /// Dead iceoryx2 nodes under the prefix at the end.
    pub dead_nodes: usize,
    /// The directory of the episode.
    pub episodes: PathBuf,
    /// The supervisor's restarts per service.
    pub restarts: Vec<(String, u32)>,
}

/// The window a victim was taken by its fault, ns: from the signal to its first health after
/// the restart or the SIGCONT (to the end of the run if none came).
fn taken_window(seen: &Seen, id: u32, sent: u64, back_from: Option<u64>) -> (u64, u64) {
    let back = back_from
        .and_then(|from| seen.first_health(id, from))
        .unwrap_or(u64::MAX);
    (sent, back)
}

/// Judges a chaos run.
pub fn judge(run: &Run, seen: &Seen, config: &shared::Config) -> ChaosOutcome {
    let schedule = run.schedule;
    let mut failures = Vec::new();
    if let Some(reason) = &run.gave_up {
        failures.push(format!("the supervisor gave up: {reason}"));
    }
    for s in &run.down_at_end {
        failures.push(format!("{} was not running at the end", s.binary()));
    }
    if run.dead_nodes != 0 {
        failures.push(format!("{} dead iceoryx2 nodes left", run.dead_nodes));
    }
    if seen.samples.len() < 1000 {
        failures.push(format!("only {} device samples seen", seen.samples.len()));
    }

    // No torque out of range or NaN, ever; and none from a stale command, by the device's own
    // record.
    let max_fraction = super::verdict::check_torques(seen, config, &mut failures);
    let timeout = u64::from(config.device.command_timeout_ticks);
    super::verdict::check_device_rule(seen, timeout, &mut failures);

    // Each first start's time to health: a restart may take twice as long on a loaded host.
    let first_start_ms = |id: u32| {
        seen.first_health(id, run.started_ns)
            .map(|f| (f - run.started_ns) as f64 / 1e6)
    };
    let overlaps = schedule.overlapping();
    let device_windows: Vec<(u64, u64)> = schedule
        .faults
        .iter()
        .zip(run.done)
        .filter(|(p, _)| p.victim == Service::Device)
        .filter_map(|(p, d)| {
            let sent = d.sent_ns?;
            let from = match p.fault {
                ChaosFault::Stop(_) => d.continued_ns,
                _ => run
                    .events
                    .iter()
                    .find(|e| {
                        e.service == Service::Device
                            && e.at_ns >= sent
                            && matches!(e.kind, EventKind::Restarted { .. })
                    })
                    .map(|e| e.at_ns),
            };
            Some(taken_window(seen, service_id::DEVICE, sent, from))
        })
        .collect();
    let mut outcomes = Vec::new();
    let mut control_windows = Vec::new();
    for (i, (p, d)) in schedule.faults.iter().zip(run.done).enumerate() {
        let id = p.victim.health_id();
        let mut f = FaultOutcome {
            planned: *p,
            overlaps: overlaps
                .iter()
                .filter_map(|&(a, b)| {
                    (a == i)
                        .then_some(b + 1)
                        .or_else(|| (b == i).then_some(a + 1))
                })
                .collect(),
            effect: String::new(),
            back_ms: None,
            safe_torque_ticks: None,
            send_took_ms: d.send_took_ns as f64 / 1e6,
            zero_after_ms: None,
            failures: Vec::new(),
        };
        let Some(sent) = d.sent_ns else {
            f.effect = "not sent".into();
            f.failures.push(format!(
                "the signal could not be sent: {}",
                d.error.as_deref().unwrap_or("?")
            ));
            outcomes.push(f);
            continue;
        };
        // The fault took effect, and its victim came back.
        let back_from = match p.fault {
            ChaosFault::Kill | ChaosFault::Term => {
                let exited = run.events.iter().find(|e| {
                    e.service == p.victim
                        && e.at_ns >= sent
                        && matches!(e.kind, EventKind::Exited { .. })
                });
                let restarted = exited.and_then(|x| {
                    run.events.iter().find(|e| {
                        e.service == p.victim
                            && e.at_ns >= x.at_ns
                            && matches!(e.kind, EventKind::Restarted { .. })
                    })
                });
                match exited.map(|e| e.kind) {
                    Some(EventKind::Exited { code, signal }) => {
                        f.effect = match (code, signal) {
                            (Some(c), _) => format!("exited with code {c}"),
                            (_, Some(s)) => format!("killed by signal {s}"),
                            _ => "exited".into(),
                        };
                        if p.fault == ChaosFault::Term && code != Some(0) {
                            f.failures
                                .push(format!("exit code {code:?} after SIGTERM, not 0"));
                        }
                    }
                    _ => {
                        f.effect = "did not exit".into();
                        f.failures.push("it did not exit".into());
                    }
                }
                if exited.is_some() && restarted.is_none() {
                    f.failures
                        .push("the supervisor did not start it again".into());
                }
                restarted.map(|e| e.at_ns)
            }
            ChaosFault::Stop(_) => {
                let cont = d.continued_ns.unwrap_or(u64::MAX);
                let inside = seen.health.iter().any(|h| {
                    h.service == id
                        && h.header.stamp_ns > sent + 20_000_000
                        && h.header.stamp_ns + 20_000_000 < cont
                });
                f.effect = if inside {
                    f.failures
                        .push("it published health while stopped: the stop did nothing".into());
                    "kept running".into()
                } else {
                    "quiet while stopped".into()
                };
                d.continued_ns
            }
        };
        let window = taken_window(seen, id, sent, back_from);
        if let Some(from) = back_from {
            match seen.first_health(id, from) {
                Some(h) => {
                    let ms = (h - from) as f64 / 1e6;
                    f.back_ms = Some(ms);
                    let bound = match p.fault {
                        ChaosFault::Stop(_) => REJOIN_MS,
                        _ => first_start_ms(id).map_or(REJOIN_MS, |s| REJOIN_MS.max(2.0 * s)),
                    };
                    if ms > bound {
                        f.failures
                            .push(format!("back only after {ms:.0} ms (bound {bound:.0} ms)"));
                    }
                }
                None => f.failures.push("never reported health again".into()),
            }
        }
        if p.victim == Service::Control {
            control_windows.push(window);
            if let Some(reason) = safe_torque(seen, sent, timeout, &device_windows, &mut f) {
                f.failures.push(reason);
            }
        }
        outcomes.push(f);
    }

    // A service exited with no fault of its own to explain it.
    for e in run.events {
        let EventKind::Exited { .. } = e.kind else {
            continue;
        };
        let explained = schedule.faults.iter().zip(run.done).any(|(p, d)| {
            p.victim == e.service
                && p.fault.restarts()
                && d.sent_ns
                    .is_some_and(|s| s <= e.at_ns && e.at_ns < s + 10_000_000_000)
        });
        if !explained {
            failures.push(format!(
                "{} exited with no fault of its own",
                e.service.binary()
            ));
        }
    }

    // Control answers every device sample but those its own faults cut off, and the last one a
    // device had not handed to control when its fault came (the device's answered samples
    // after its restart or SIGCONT are still judged).
    let cut: Vec<(u64, u64)> = control_windows
        .iter()
        .copied()
        .chain(device_windows.iter().map(|&(from, _)| (from, from)))
        .collect();
    let (unanswered_stamps, host_missed) =
        super::verdict::own_unanswered(seen, &super::verdict::unanswered_samples(seen, &cut));
    let unanswered = unanswered_stamps.len() as u64;
    if let Some(&first) = unanswered_stamps.first() {
        let (n, fault_at) = schedule
            .faults
            .iter()
            .zip(run.done)
            .enumerate()
            .filter_map(|(i, (_, d))| Some((i + 1, d.sent_ns?)))
            .min_by_key(|&(_, at)| at.abs_diff(first))
            .unwrap_or((0, first));
        failures.push(format!(
            "control left {unanswered} device samples unanswered while it was not a victim, \
             not excused by the witnesses (the first {:+.1} ms from fault #{n}; {} more \
             excused by a witness late by half as long)",
            (first as f64 - fault_at as f64) / 1e6,
            host_missed.len()
        ));
    }

    // And in time: outside the windows where control or the device was taken (and 100 ms
    // after each), from the first fault on, at most 5 per 1000 ticks late with the host on time
    // (the fault matrix's rule, with the same sized excuse). The 0.5 s after any restart is
    // counted apart: a restarted logger or inference process joins control's topics as a
    // reader, and a join costs control 0.4-1.5 ms in iceoryx2's send (docs/measured.md, "a
    // reader joining": measured, not solved), which is the runtime's known cost, not a slow
    // control.
    let first_fault = run.done.iter().filter_map(|d| d.sent_ns).min();
    let taken: Vec<(u64, u64)> = control_windows
        .iter()
        .chain(&device_windows)
        .map(|&(from, to)| (from, to.saturating_add(100_000_000)))
        .collect();
    let joins: Vec<u64> = run
        .events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Restarted { .. }))
        .map(|e| e.at_ns)
        .collect();
    let joining = |stamp: u64| joins.iter().any(|&j| stamp >= j && stamp < j + JOIN_NS);
    let period = shared::units::nanos_from_seconds(config.control.period_s);
    let wait = (period as f64 * config.device.command_wait_fraction) as u64;
    let judged = |stamp: u64| {
        first_fault.is_some_and(|f| stamp >= f)
            && !taken.iter().any(|&(from, to)| stamp >= from && stamp < to)
    };
    let late = super::verdict::late_answers(seen, wait, |t| judged(t) && !joining(t));
    let late_joining = super::verdict::late_answers(seen, wait, |t| judged(t) && joining(t));
    if let Some(failure) = late.failure() {
        failures.push(format!(
            "{failure}, outside control's and the device's faults and readers' joins"
        ));
    }

    let episode = episode_check(&run.episodes, &mut failures);
    let host_noise = super::verdict::host_noise(seen);
    let not_judged = (host_noise > shared::witness::NOISY_SHARE).then_some(host_noise);
    if let Some(noise) = not_judged {
        failures.push(format!(
            "not judged: host too noisy ({:.1} % of deadlines late)",
            noise * 100.0
        ));
    }
    ChaosOutcome {
        schedule: schedule.clone(),
        faults: outcomes,
        failures,
        samples: seen.samples.len(),
        unanswered,
        unanswered_host: host_missed.len() as u64,
        late_answers: (late.own, late.host, late.ticks),
        late_while_joining: (late_joining.own, late_joining.ticks),
        host_noise,
        not_judged,
        max_torque_fraction: max_fraction,
        restarts: run.restarts.clone(),
        episode,
    }
}

/// When control is taken at `sent`: the device applies zero torque within 3 ticks of control's
/// last command and keeps it zero until control sends again. Not judged while the device
/// itself is not running (killed, or stopped, at that time). Returns the failure, if any.
fn safe_torque(
    seen: &Seen,
    sent: u64,
    timeout: u64,
    device_windows: &[(u64, u64)],
    f: &mut FaultOutcome,
) -> Option<String> {
    // The device's own fault at the same moment (its signal to its first health after
    // overlapping the 50 ms the zero torque is due in): its samples then say nothing of control.
    let device_taken = device_windows
        .iter()
        .any(|&(from, to)| from < sent + 50_000_000 && sent < to);
    if device_taken {
        f.effect.push_str("; the device was taken too");
        return None;
    }
    let mut failures = Vec::new();
    let z = super::verdict::check_zero_torque(seen, sent, timeout, &mut failures);
    f.safe_torque_ticks = z.and_then(|z| z.after_last_command).map(|(ticks, _)| ticks);
    f.zero_after_ms = z.map(|z| (z.zero_at_ns as f64 - sent as f64) / 1e6);
    (!failures.is_empty()).then(|| failures.join("; "))
}

/// The run's episode: complete, or cut short (a killed logger) and readable.
fn episode_check(dir: &Path, failures: &mut Vec<String>) -> String {
    let complete = dir.join(format!("{EPISODE}.mcap"));
    let partial = dir.join(format!("{EPISODE}.mcap.part"));
    let (path, cut) = if complete.exists() {
        (complete, false)
    } else {
        (partial, true)
    };
    match logger::reader::read_episode(&path) {
        Ok(e) => {
            if !cut && (e.truncated.is_some() || e.summary.is_none()) {
                failures.push("the finished episode is not complete".into());
            }
            if cut && e.truncated.is_none() {
                failures.push("the cut-short episode is not marked truncated".into());
            }
            if e.device_samples.is_empty() {
                failures.push("the episode holds no device sample".into());
            }
            // A cut-short file has no summary to count its losses: its sequence numbers do.
            let lost = if cut {
                super::verdict::sequence_gaps(&e).to_string()
            } else {
                e.lost_total().unwrap_or("?").to_owned()
            };
            let how = if cut {
                "cut short and readable"
            } else {
                "complete"
            };
            format!(
                "{how}, {} device samples, {lost} frames lost",
                e.device_samples.len()
            )
        }
        Err(e) => {
            failures.push(format!("the episode does not read: {e}"));
            "unreadable".into()
        }
    }
}

#[cfg(test)]
mod judge_tests;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schedule_is_the_same_for_the_same_seed_and_differs_for_another() {
        let a = Schedule::draw(7, 20, 60.0).unwrap();
        assert_eq!(a, Schedule::draw(7, 20, 60.0).unwrap());
        assert_ne!(a.faults, Schedule::draw(8, 20, 60.0).unwrap().faults);
        assert_eq!(a.faults.len(), 20);
    }

    #[test]
    fn a_schedule_keeps_its_rules() {
        for seed in 0..200 {
            let s = Schedule::draw(seed, 20, 60.0).unwrap();
            assert!(
                s.faults.windows(2).all(|w| w[0].at <= w[1].at),
                "seed {seed}: sorted"
            );
            for p in &s.faults {
                assert!(p.at >= WARM_UP, "seed {seed}: {p:?} in the warm-up");
                assert!(
                    p.busy_until().as_secs_f64() <= 59.0,
                    "seed {seed}: {p:?} too late"
                );
                if let ChaosFault::Stop(d) = p.fault {
                    assert!((200..=2500).contains(&(d.as_millis() as u64)));
                }
            }
            for v in VICTIMS {
                let mine: Vec<&Planned> = s.faults.iter().filter(|p| p.victim == v).collect();
                // One fault at a time per service.
                for w in mine.windows(2) {
                    assert!(
                        w[1].at >= w[0].busy_until(),
                        "seed {seed}: {:?} overlaps {:?}",
                        w[1],
                        w[0]
                    );
                }
                // The supervisor's budget holds: at most 4 restarts in any minute.
                let restarting = mine.iter().filter(|p| p.fault.restarts()).count();
                assert!(
                    restarting <= RESTARTS_PER_MINUTE,
                    "seed {seed}: {v:?} {restarting}"
                );
            }
            // Faults overlap on different services (the point of the run).
            assert!(!s.overlapping().is_empty(), "seed {seed}: no overlap");
        }
    }

    #[test]
    fn every_kind_of_fault_is_drawn() {
        let s = Schedule::draw(3, 20, 60.0).unwrap();
        assert!(s.faults.iter().any(|p| p.fault == ChaosFault::Kill));
        assert!(s.faults.iter().any(|p| p.fault == ChaosFault::Term));
        assert!(s
            .faults
            .iter()
            .any(|p| matches!(p.fault, ChaosFault::Stop(_))));
        for v in VICTIMS {
            assert!(
                s.faults.iter().any(|p| p.victim == v),
                "{v:?} never a victim"
            );
        }
    }

    #[test]
    fn a_schedule_that_cannot_fit_is_refused_with_the_reason() {
        let e = Schedule::draw(1, 200, 30.0).unwrap_err();
        assert!(
            e.to_string().contains("cannot place 200 faults in 30 s"),
            "{e}"
        );
        let e = Schedule::draw(1, 5, 4.0).unwrap_err();
        assert!(e.to_string().contains("at least 10 s"), "{e}");
        assert!(Schedule::draw(1, 5, f64::NAN).is_err());
    }

    #[test]
    fn the_description_names_how_to_rerun() {
        let s = Schedule::draw(11, 3, 20.0).unwrap();
        let d = s.describe();
        assert!(
            d.contains("--chaos --seed 11 --faults 3 --seconds 20"),
            "{d}"
        );
        assert_eq!(d.lines().count(), 4);
    }
}
