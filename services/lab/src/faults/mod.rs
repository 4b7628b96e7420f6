//! The process-level fault matrix (`bilateral faults`, and `tests/faults.rs`): the real
//! processes in an autonomous run (model 2 on a 15-degree ruler, the simulated device with
//! nobody at the master), and for each service one fault: SIGKILL, SIGSTOP for 2 s then
//! SIGCONT, SIGTERM, or a crash loop (killed again right after each of three restarts), and the
//! live viewer (in its own cases) SIGKILLed and SIGSTOPped; a dead
//! service is started again after 0.5 s by the supervisor `up` uses, as the units do. One more
//! case runs a model far too heavy for the policy period. A [`observe::Recorder`] records every
//! frame meanwhile, a timing witness the platform's own lateness beside the device, and
//! [`verdict`] checks what the design promises.

pub mod chaos;
pub mod observe;
pub mod slowness;
pub mod verdict;

use anyhow::Context;
use nix::sys::signal::Signal;
use rig::process::Service;
use rig::supervisor::{Env, EventKind, RestartPolicy, Supervisor};
use rig::topology::{Plan, Topology};
use shared::clock::{Clock, MonotonicClock};
use shared::frames::ControlMode;
use std::path::{Path, PathBuf};
use std::time::Duration;
pub use verdict::Outcome;

/// What is done to the victim.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// SIGKILL, restarted.
    Kill,
    /// SIGSTOP for 2 s, then SIGCONT.
    Stop,
    /// SIGTERM (a clean exit), restarted.
    Term,
    /// SIGKILL, then killed again right after each of three restarts, then left running.
    CrashLoop,
}

/// One case of the matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Case {
    /// `fault` done to `victim`.
    Inject {
        /// The service.
        victim: Service,
        /// The fault.
        fault: Fault,
    },
    /// The inference process runs a model far too heavy for its period.
    SlowInference,
    /// `victim` made slow ([`slowness::Slowness`]) while the verdict is told of no fault: a
    /// negative control, which must fail ([`negative_controls`]).
    Slow {
        /// The service.
        victim: Service,
        /// How.
        slowness: slowness::Slowness,
    },
}

impl Case {
    /// A short name, e.g. `control SIGKILL`.
    pub fn name(&self) -> String {
        match self {
            Case::Inject { victim, fault } => format!(
                "{} {}",
                victim.binary().trim_start_matches("bilateral-"),
                match fault {
                    Fault::Kill => "SIGKILL",
                    Fault::Stop => "SIGSTOP 2 s",
                    Fault::Term => "SIGTERM",
                    Fault::CrashLoop => "crash loop",
                }
            ),
            Case::SlowInference => "inference too slow".into(),
            Case::Slow { victim, slowness } => format!(
                "{} {} (unannounced)",
                victim.binary().trim_start_matches("bilateral-"),
                slowness.name()
            ),
        }
    }

    fn slug(&self) -> String {
        self.name()
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
            .collect()
    }
}

/// Every case: each service with each fault, and the slow inference process.
pub fn matrix() -> Vec<Case> {
    let mut out = Vec::new();
    for victim in [
        Service::Device,
        Service::Control,
        Service::Inference,
        Service::Logger,
    ] {
        for fault in [Fault::Kill, Fault::Stop, Fault::Term, Fault::CrashLoop] {
            out.push(Case::Inject { victim, fault });
        }
    }
    // The live viewer (started for its own cases only): killed, and stopped.
    for fault in [Fault::Kill, Fault::Stop] {
        out.push(Case::Inject {
            victim: Service::View,
            fault,
        });
    }
    out.push(Case::SlowInference);
    out
}

/// The verdicts' negative controls: control made slow by SIGSTOP bursts of 3-5 ms every
/// 50-100 ms, and stalled once for 300 ms, with nothing telling the verdict. Each must fail
/// (control late or samples unanswered with the host on time); a pass would mean the verdict
/// excuses a slow service.
pub fn negative_controls() -> Vec<Case> {
    [slowness::Slowness::BURSTS, slowness::Slowness::STALL]
        .into_iter()
        .map(|slowness| Case::Slow {
            victim: Service::Control,
            slowness,
        })
        .collect()
}

/// How many times [`run_judged`] runs a case the host was too noisy to judge.
pub const JUDGE_ATTEMPTS: usize = 3;

/// Runs `case` until it is judged (its witnesses saw a host quiet enough,
/// [`Outcome::not_judged`]), at most [`JUDGE_ATTEMPTS`] times; returns the last outcome, which
/// is "not judged" only if every attempt was.
pub fn run_judged(case: &Case, setup: &Setup, index: usize) -> Outcome {
    let mut outcome = run_case(case, setup, index);
    for attempt in 1..JUDGE_ATTEMPTS {
        if outcome.not_judged.is_none() {
            break;
        }
        tracing::warn!(
            "{}: {} (attempt {attempt} of {JUDGE_ATTEMPTS}); running it again",
            outcome.case,
            outcome.failures.join("; ")
        );
        outcome = run_case(case, setup, index + 1000 * attempt);
    }
    outcome
}

/// What every case shares.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The policy the run uses (model 2).
    pub model: PathBuf,
    /// The heavy model of [`Case::SlowInference`] (not written for a chaos run).
    pub heavy_model: PathBuf,
    /// Config file for every process (`None`: defaults).
    pub config: Option<PathBuf>,
    /// Scratch directory: one subdirectory per case with its episodes and the services' log.
    pub work_dir: PathBuf,
    /// Prefix the cases' iceoryx2 prefixes start with.
    pub prefix: String,
    /// The configuration (torque limits, period).
    pub limits: shared::Config,
}

/// Config of every process in the matrix when none is given: the defaults, with device and
/// control asking for SCHED_FIFO at 40 and locked memory, each pinned
/// to its own CPU as the deployment pins them, so that each loop's witness runs on its CPU
/// (an unpinned loop has no CPU to be judged beside: a stall of one CPU then looked like the
/// loop's own lateness whenever the witness ran on the other).
pub const MATRIX_CONFIG: &str =
    "[runtime]\nrealtime_priority = 40\ndevice_cpu = 1\ncontrol_cpu = 0\n";

impl Setup {
    /// The set-up of the matrix in `work_dir`: the config file, and the heavy model of
    /// [`Case::SlowInference`] written there if `heavy` (a chaos run does not need it).
    pub fn prepare(
        model: &Path,
        config_path: Option<&Path>,
        config: &shared::Config,
        work_dir: &Path,
        heavy: bool,
    ) -> anyhow::Result<Setup> {
        std::fs::create_dir_all(work_dir)?;
        let heavy_model = work_dir.join("heavy.onnx");
        if heavy {
            // 8 layers of 2048 units: about 900 MB of weights read per step. 3 layers (340 MB) took
            // 16-18 ms a step on a quiet 2-core VM, inside the 20 ms period: the case then tested
            // nothing. 8 layers keep it more than twice the period on that machine.
            crate::fixtures::heavy(model, &heavy_model, 2048, 8)
                .context("cannot write the heavy model")?;
        }
        let config = match config_path {
            Some(p) => (p.to_path_buf(), config.clone()),
            None => {
                let p = work_dir.join("matrix.toml");
                std::fs::write(&p, MATRIX_CONFIG)?;
                let c = shared::Config::load(&p)?;
                (p, c)
            }
        };
        Ok(Setup {
            model: std::path::absolute(model)?,
            heavy_model,
            config: Some(config.0),
            work_dir: work_dir.to_path_buf(),
            prefix: format!("{}faults_", config.1.runtime.prefix),
            limits: config.1,
        })
    }
}

/// Run time before the fault.
const BEFORE: Duration = Duration::from_millis(1500);
/// Run time after the last restart (or SIGCONT).
const AFTER: Duration = Duration::from_millis(2000);

/// The timeline of a case, for the verdict (monotonic ns).
#[derive(Debug, Clone, Default)]
pub struct Timeline {
    /// When the services were first started (before any of them).
    pub started_ns: u64,
    /// When the fault was injected.
    pub fault_ns: u64,
    /// When the victim was last started again, if it was.
    pub restarted_ns: Option<u64>,
    /// When the fault's last action happened (the SIGCONT, the last restart).
    pub fault_end_ns: u64,
    /// The victim's exit code after SIGTERM.
    pub term_exit: Option<i32>,
    /// Dead iceoryx2 nodes under the prefix at the end of the run.
    pub dead_nodes: usize,
    /// The logger's episode file and the case's scratch directory.
    pub episodes: PathBuf,
    /// Services other than the victim that exited during the case (the supervisor restarted
    /// them), by binary name.
    pub unexpected_exits: Vec<String>,
    /// The stops of a [`Case::Slow`] victim: (SIGSTOP, SIGCONT) sent (ns), which the verdict
    /// is not told of; the test that runs it compares them with what the verdict found.
    pub stops: Vec<(u64, u64)>,
}

/// Runs one case; a case that could not be run (a service that did not start, a signal that
/// could not be sent) is a failed outcome naming why, so the rest of the matrix still runs.
pub fn run_case(case: &Case, setup: &Setup, index: usize) -> Outcome {
    run_case_inner(case, setup, index).unwrap_or_else(|e| Outcome::not_run(case, &format!("{e:#}")))
}

fn run_case_inner(case: &Case, setup: &Setup, index: usize) -> anyhow::Result<Outcome> {
    let prefix = format!("{}f{}_{index}_", setup.prefix, std::process::id());
    let dir = setup.work_dir.join(case.slug());
    let episodes = dir.join("episodes");
    std::fs::create_dir_all(&episodes)?;
    let log = dir.join("services.log");
    let model = match case {
        Case::SlowInference => &setup.heavy_model,
        Case::Inject { .. } | Case::Slow { .. } => &setup.model,
    };
    let plan = Plan {
        mode: ControlMode::AutonomousModel2,
        seed: Some(1),
        angle: Some(15.0),
        out: Some(&episodes),
        episode: Some(("case", 0)),
        model: Some(model),
        view: matches!(
            case,
            Case::Inject {
                victim: Service::View,
                ..
            }
        ),
    };
    // A dead service is started again as before, but a restarted logger starts idle (the
    // episode of the first one is what is judged): the topology's restart arguments.
    let topology = Topology::local(&plan);
    let clock = MonotonicClock::new();
    let period = shared::units::nanos_from_seconds(setup.limits.control.period_s);
    let seconds = (BEFORE + AFTER).as_secs_f64() + 15.0;
    let rt = &setup.limits.runtime;
    let recorder = observe::Recorder::start(
        &prefix,
        shared::witness::Settings::beside_loops(period, rt, seconds),
    );
    let config = setup.config.as_deref();
    let started_ns = clock.now();
    // The services run under the supervisor `up` uses, restarting on any exit: the matrix's
    // restarts are the supervisor's.
    let mut bench = Supervisor::start(topology, Env::local(&prefix, config, Some(&log)))?
        .with_policy(RestartPolicy::Always);
    let mut injected = bench
        .supervise_for(BEFORE)
        .map_or(Ok(()), |r| Err(anyhow::anyhow!("before the fault: {r}")));
    let mut timeline = Timeline {
        started_ns,
        fault_ns: clock.now(),
        episodes: episodes.clone(),
        ..Timeline::default()
    };
    if injected.is_ok() {
        injected = match case {
            Case::Inject { victim, fault } => inject(&mut bench, *victim, *fault, &mut timeline),
            Case::SlowInference => Ok(()),
            Case::Slow { victim, slowness } => slowness
                .inflict(
                    |s| bench.signal(*victim, s).map_err(|_| nix::Error::ESRCH),
                    &clock,
                )
                .map(|stops| timeline.stops = stops)
                .map_err(|e| anyhow::anyhow!("could not slow {}: {e}", victim.binary())),
        };
    }
    timeline.fault_end_ns = clock.now();
    if let Some(reason) = bench.supervise_for(AFTER) {
        injected = injected.and(Err(anyhow::anyhow!("after the fault: {reason}")));
    }
    timeline.dead_nodes = shared::ipc::dead_nodes(&prefix).unwrap_or(usize::MAX);
    timeline.unexpected_exits = bench
        .events()
        .iter()
        .filter(|e| {
            matches!(e.kind, EventKind::Exited { .. })
                && !matches!(case, Case::Inject { victim, .. } if *victim == e.service)
        })
        .map(|e| e.service.binary().to_owned())
        .collect();
    let seen = recorder.finish().map_err(anyhow::Error::from);
    bench.stop();
    shared::ipc::remove_prefix_files(&prefix);
    injected?;
    Ok(verdict::judge(case, &seen?, &timeline, &setup.limits))
}

/// How long a restarted service may take to be started again by the supervisor (its 0.5 s
/// delay, and the exit noticed first).
const RESTART_WAIT: Duration = Duration::from_secs(5);

/// Does `fault` to `victim` through the supervisor, which restarts what dies.
fn inject(
    bench: &mut Supervisor,
    victim: Service,
    fault: Fault,
    timeline: &mut Timeline,
) -> anyhow::Result<()> {
    // Kills the victim and waits for the supervisor to start it again.
    let kill_and_restart = |bench: &mut Supervisor, timeline: &mut Timeline| {
        bench.signal(victim, Signal::SIGKILL)?;
        bench
            .wait_for_event(RESTART_WAIT, |e| {
                e.service == victim && matches!(e.kind, EventKind::Exited { .. })
            })
            .map_err(|e| anyhow::anyhow!("{} did not exit after SIGKILL: {e}", victim.binary()))?;
        restarted(bench, victim, timeline)
    };
    match fault {
        Fault::Kill => kill_and_restart(bench, timeline)?,
        Fault::Stop => {
            bench.signal(victim, Signal::SIGSTOP)?;
            if let Some(reason) = bench.supervise_for(Duration::from_secs(2)) {
                anyhow::bail!("while {} was stopped: {reason}", victim.binary());
            }
            bench.signal(victim, Signal::SIGCONT)?;
        }
        Fault::Term => {
            bench.signal(victim, Signal::SIGTERM)?;
            let exited = bench
                .wait_for_event(Duration::from_secs(5), |e| {
                    e.service == victim && matches!(e.kind, EventKind::Exited { .. })
                })
                .map_err(|e| {
                    anyhow::anyhow!("{} did not exit after SIGTERM: {e}", victim.binary())
                })?;
            if let EventKind::Exited { code, .. } = exited.kind {
                timeline.term_exit = code;
            }
            restarted(bench, victim, timeline)?;
        }
        Fault::CrashLoop => {
            for _ in 0..4 {
                kill_and_restart(bench, timeline)?;
            }
        }
    }
    Ok(())
}

/// Waits for the supervisor to start `victim` again and notes when it did.
fn restarted(
    bench: &mut Supervisor,
    victim: Service,
    timeline: &mut Timeline,
) -> anyhow::Result<()> {
    let e = bench
        .wait_for_event(RESTART_WAIT, |e| {
            e.service == victim && matches!(e.kind, EventKind::Restarted { .. })
        })
        .map_err(|e| anyhow::anyhow!("{} was not started again: {e}", victim.binary()))?;
    timeline.restarted_ns = Some(e.at_ns);
    Ok(())
}

/// The matrix as a Markdown table.
pub fn table(outcomes: &[Outcome]) -> String {
    let mut s = String::from(
        "| case | outcome | device ticks during the fault | worst control lateness / compute (part) | control ticks missed | control late, own / host's | time to safe torque | victim back after | frames lost |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for o in outcomes {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            o.case,
            if o.passed() {
                "pass".to_owned()
            } else {
                format!("FAIL: {}", o.failures.join("; "))
            },
            o.device_ticks.as_ref().map_or("-".into(), |v| v.describe()),
            match (o.worst_control_lateness_us, o.worst_control_compute_us) {
                (Some(l), Some(c)) => format!(
                    "{l:.0} / {c:.0} us{}",
                    o.worst_control_part
                        .as_ref()
                        .map_or(String::new(), |(p, us)| format!(" ({p}: {us:.0} us)"))
                ),
                _ => "-".into(),
            },
            o.control_missed.map_or("-".into(), |v| v.to_string()),
            o.control_late
                .map_or("-".into(), |(own, host)| format!("{own} / {host}")),
            o.safe_torque.map_or("-".into(), |(ticks, ms)| format!(
                "{ticks} ticks ({ms:.0} ms)"
            )),
            o.rejoin_ms.map_or("-".into(), |v| format!("{v:.0} ms")),
            o.frames_lost
        );
    }
    s
}
