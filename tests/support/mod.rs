//! Starting the real service processes for a test under an iceoryx2 prefix of its own (so
//! tests never see each other or a lab's deployment), reading their topics, and cleaning up
//! after them. Tests that run processes take [`exclusive`] so they do not compete for the two
//! cores at once.
#![allow(dead_code)]

use ::rig::process::{self as supervise, Launch, Running, Service};
use shared::ipc::{Ipc, Topic};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

static EXCLUSIVE: Mutex<()> = Mutex::new(());

/// The configuration every test process gets: the defaults, with device and control asking for
/// SCHED_FIFO at 40 and locked memory (CI runs as root; elsewhere the refusal is logged and they
/// run on), so a loaded 2-core machine does not make control miss device ticks.
pub const BENCH_CONFIG: &str = "[runtime]\nrealtime_priority = 40\n";
static NEXT: AtomicU32 = AtomicU32::new(0);

/// The SCHED_FIFO priority of device and control in [`BENCH_CONFIG`]; the timing witness runs
/// one above it ([`shared::witness::Settings::above`]).
pub const BENCH_PRIORITY: u8 = 40;

/// Starts a timing witness for runs of up to `seconds`: a bare 1 kHz loop one priority above
/// the device's, so a test can tell the host's lateness from the runtime's
/// (`shared::witness`).
pub fn witness(seconds: f64) -> shared::witness::Witness {
    let config = shared::Config::default();
    let period = shared::units::nanos_from_seconds(config.control.period_s);
    shared::witness::Witness::start(shared::witness::Settings::new(
        period,
        shared::witness::Settings::above(BENCH_PRIORITY),
        None,
        seconds,
    ))
    .expect("witness thread")
}

/// How many times a timing test runs before it gives up on a host too noisy to judge it.
pub const JUDGE_ATTEMPTS: usize = 3;

/// Whether the witnesses saw a host quiet enough to judge a run on over `[from, to)`: `Err`
/// naming the noise ("not judged: host too noisy (x % of deadlines late)") when one of them
/// missed more than [`shared::witness::NOISY_SHARE`] of its deadlines. Returns the worst
/// share, for the test to print.
pub fn host_quiet_enough(
    records: &[&shared::witness::Record],
    from: u64,
    to: u64,
) -> Result<f64, String> {
    let noise = records
        .iter()
        .map(|r| r.noise(from, to))
        .fold(0.0f64, f64::max);
    println!(
        "host noise: {:.2} % of the witnesses' deadlines late (a run is judged up to {:.0} %)",
        noise * 100.0,
        shared::witness::NOISY_SHARE * 100.0
    );
    if noise > shared::witness::NOISY_SHARE {
        Err(format!(
            "not judged: host too noisy ({:.1} % of deadlines late)",
            noise * 100.0
        ))
    } else {
        Ok(noise)
    }
}

/// [`host_quiet_enough`] over each record's whole span (from its first deadline to its last).
pub fn host_quiet_overall(records: &[&shared::witness::Record]) -> Result<f64, String> {
    let (from, to) = records
        .iter()
        .filter_map(|r| r.span().map(|(a, b)| (a, b + r.period_ns)))
        .fold((u64::MAX, 0), |(a, b), (x, y)| (a.min(x), b.max(y)));
    if from >= to {
        return Err("not judged: the witnesses recorded nothing".into());
    }
    host_quiet_enough(records, from, to)
}

/// Runs `attempt` until it returns a verdict (`Some`): `None` means the host kept that run from
/// one (too noisy to judge, [`host_quiet_enough`], or a loss it made, excused, that leaves the
/// rest of the test nothing to check; the attempt says which). Panics, saying so, if no attempt of
/// [`JUDGE_ATTEMPTS`] was judged: a pass must mean the runtime was seen doing its job.
pub fn until_judged<T>(what: &str, mut attempt: impl FnMut(usize) -> Option<T>) -> T {
    for i in 1..=JUDGE_ATTEMPTS {
        if let Some(v) = attempt(i) {
            return v;
        }
        println!(
            "{what}: attempt {i} of {JUDGE_ATTEMPTS} not judged (the host's doing, said above)"
        );
    }
    panic!("{what}: the host allowed no verdict in {JUDGE_ATTEMPTS} attempts")
}

/// The wake-ups of the device, from its samples: each sample is stamped at the device's
/// wake-up and says how late after its deadline that was.
pub fn device_ticks(samples: &[shared::frames::DeviceSample]) -> Vec<shared::witness::Tick> {
    samples
        .iter()
        .map(|s| shared::witness::Tick {
            deadline_ns: s.header.stamp_ns - s.wake_lateness_ns,
            wake_ns: s.header.stamp_ns,
        })
        .collect()
}

/// Of the moments `[from, to]` where the runtime fell short (a sample not answered, a pause),
/// how many are the runtime's own: all but those a witness excuses, by being late itself by at
/// least half the shortfall's length at a moment overlapping it
/// ([`shared::witness::Record::excuses`]; a small hiccup excuses a small loss only).
pub fn own_shortfalls(
    records: &[&shared::witness::Record],
    moments: impl IntoIterator<Item = (u64, u64)>,
) -> (usize, usize) {
    let mut own = 0;
    let mut all = 0;
    for (from, to) in moments {
        all += 1;
        if !records.iter().any(|r| r.excuses(from, to)) {
            own += 1;
        }
    }
    (own, all)
}

/// A witness on each loop's CPU of a [`Bench::pinned`] bench (device CPU 1, control CPU 0, at
/// their priority), as the fault matrix runs them: a sample crosses both CPUs, so a stall of
/// either is the host's.
pub struct PinnedWitnesses {
    device: shared::witness::Witness,
    control: shared::witness::Witness,
}

/// Starts [`PinnedWitnesses`] for `seconds`.
pub fn pinned_witnesses(seconds: f64) -> PinnedWitnesses {
    let config = shared::Config::parse(::lab::faults::MATRIX_CONFIG, None).unwrap();
    let period = shared::units::nanos_from_seconds(config.control.period_s);
    let (device, control) =
        shared::witness::Settings::beside_loops(period, &config.runtime, seconds);
    let start = |s| shared::witness::Witness::start(s).expect("witness thread");
    PinnedWitnesses {
        device: start(device),
        control: start(control),
    }
}

impl PinnedWitnesses {
    /// Stops both; returns the device CPU's record and control's.
    pub fn finish(self) -> (shared::witness::Record, shared::witness::Record) {
        (self.device.finish(), self.control.finish())
    }
}

/// Serialises process tests within one test binary.
pub fn exclusive() -> MutexGuard<'static, ()> {
    EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// A set of service processes under a private prefix, with a scratch directory. Dropping it
/// stops every process (SIGTERM, then SIGKILL) and removes the prefix's shared memory.
pub struct Bench {
    /// The iceoryx2 prefix.
    pub prefix: String,
    /// Scratch directory (episodes, logs).
    pub dir: tempfile::TempDir,
    /// Running processes, in start order.
    pub running: Vec<Running>,
    /// This test's own iceoryx2 node, to read topics.
    pub ipc: Ipc,
}

impl Bench {
    /// An empty bench named after `test`.
    pub fn new(test: &str) -> Self {
        let prefix = format!(
            "t{}_{}_",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::SeqCst)
        );
        let dir = tempfile::Builder::new()
            .prefix(&format!("bilateral-{test}-"))
            .tempdir()
            .unwrap();
        let ipc = Ipc::open(&prefix, "test").expect("test node");
        std::fs::write(dir.path().join("bench.toml"), BENCH_CONFIG).unwrap();
        Self {
            prefix,
            dir,
            running: Vec::new(),
            ipc,
        }
    }

    /// A bench whose device and control are pinned as the fault matrix pins them
    /// (`lab::faults::MATRIX_CONFIG`: device CPU 1, control CPU 0), for [`pinned_witnesses`].
    pub fn pinned(test: &str) -> Self {
        Self::with_config(test, ::lab::faults::MATRIX_CONFIG)
    }

    /// A pinned bench with `extra` TOML after the fault matrix's config (keys of sections it
    /// does not set).
    pub fn pinned_with(test: &str, extra: &str) -> Self {
        Self::with_config(test, &format!("{}\n{extra}", ::lab::faults::MATRIX_CONFIG))
    }

    /// A pinned bench whose logger writes episodes in JSON (full precision), so that a replay
    /// of the logged states sees what the processes saw.
    pub fn pinned_full_precision(test: &str) -> Self {
        Self::with_config(
            test,
            &format!(
                "{}\n[logger]\nencoding = \"json\"\n",
                ::lab::faults::MATRIX_CONFIG
            ),
        )
    }

    /// A bench whose processes get [`BENCH_CONFIG`] followed by `runtime_keys` (more keys of
    /// its `[runtime]` section).
    pub fn with_runtime(test: &str, runtime_keys: &str) -> Self {
        Self::with_config(test, &format!("{BENCH_CONFIG}{runtime_keys}"))
    }

    /// A bench whose processes get `config` instead of [`BENCH_CONFIG`].
    fn with_config(test: &str, config: &str) -> Self {
        let bench = Self::new(test);
        std::fs::write(bench.dir.path().join("bench.toml"), config).unwrap();
        bench
    }

    /// The episodes directory.
    pub fn episodes(&self) -> PathBuf {
        self.dir.path().join("episodes")
    }

    /// Where the processes' output goes.
    pub fn log(&self) -> PathBuf {
        self.dir.path().join("services.log")
    }

    /// Starts `service` with `args`; returns its index in `running`.
    pub fn start(&mut self, service: Service, args: &[&str]) -> usize {
        self.start_with_env(service, args, &[])
    }

    /// Starts `service` with `args` and extra environment variables `env`.
    pub fn start_with_env(
        &mut self,
        service: Service,
        args: &[&str],
        env: &[(&str, &str)],
    ) -> usize {
        let mut launch = Launch::new(service, args);
        launch.env = env
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let log = self.log();
        let config = self.dir.path().join("bench.toml");
        let r = supervise::start(&launch, &self.prefix, Some(&config), Some(&log))
            .unwrap_or_else(|e| panic!("{e}"));
        self.running.push(r);
        self.running.len() - 1
    }

    /// Waits until the services with these health ids report, or panics with the log.
    pub fn wait_ready(&self, ids: &[u32]) {
        if let Err(e) = ::rig::health::wait_ready(&self.prefix, ids, Duration::from_secs(15)) {
            panic!("{e}\n--- service log ---\n{}", self.log_text());
        }
    }

    /// The services' output so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(self.log()).unwrap_or_default()
    }

    /// Stops process `index` with SIGTERM (SIGKILL after 5 s) and returns whether it exited 0.
    pub fn stop(&mut self, index: usize) -> bool {
        self.running[index]
            .stop(Duration::from_secs(5))
            .is_some_and(|s| s.success())
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        for r in self.running.iter_mut().rev() {
            r.stop(Duration::from_secs(5));
        }
        shared::ipc::remove_prefix_files(&self.prefix);
    }
}

/// Collects every frame of `topic` arriving within `duration`.
pub fn collect<T>(ipc: &Ipc, topic: Topic<T>, duration: Duration) -> Vec<T>
where
    T: std::fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend + 'static,
{
    let sub = ipc.recording(topic).unwrap();
    drain_for(&sub, duration)
}

/// Takes frames from `sub` for `duration` (polling every millisecond).
pub fn drain_for<T>(
    sub: &iceoryx2::port::subscriber::Subscriber<iceoryx2::service::ipc::Service, T, ()>,
    duration: Duration,
) -> Vec<T>
where
    T: std::fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend + 'static,
{
    let start = Instant::now();
    let mut out = Vec::new();
    while start.elapsed() < duration {
        while let Ok(Some(s)) = sub.receive() {
            out.push(*s.payload());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    out
}

/// Waits until a path exists, at most a timeout: the bench's own wait.
#[allow(unused_imports)] // not every test file waits for one
pub use ::lab::remote::wait_for as wait_for_file;

pub mod nspawn;
pub mod rig;

/// Runs `cmd` to its end, at most `limit` (killed and failing the test beyond it); its output.
pub fn run_bounded(cmd: &mut std::process::Command, limit: Duration) -> std::process::Output {
    use std::process::Stdio;
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    // Drain the pipes on threads so a chatty child cannot block on a full pipe.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let o = std::thread::spawn(move || {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut out, &mut v).map(|_| v)
    });
    let e = std::thread::spawn(move || {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut err, &mut v).map(|_| v)
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{cmd:?} ran longer than {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    std::process::Output {
        status,
        stdout: o.join().unwrap().unwrap_or_default(),
        stderr: e.join().unwrap().unwrap_or_default(),
    }
}

/// The repository's root.
pub fn repo() -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The value of `key=` in a systemd unit's text (its first such line).
pub fn unit_value<'a>(unit: &'a str, key: &str) -> Option<&'a str> {
    unit.lines()
        .find_map(|l| l.trim().strip_prefix(key)?.strip_prefix('='))
        .map(str::trim)
}

/// Runs the interop environment's Python (`bash deploy/setup.sh --tests` puts it at
/// target/python) on `args` from the repository's root, at most 5 min, and fails the test
/// with its output unless it succeeds.
pub fn interop_python(args: &[&str]) -> std::process::Output {
    let python = repo().join("target/python/bin/python");
    assert!(
        python.is_file(),
        "no {}: run `bash deploy/setup.sh --tests` (PyTorch, LeRobot's dataset package, onnxruntime)",
        python.display()
    );
    let out = run_bounded(
        std::process::Command::new(&python)
            .args(args)
            .current_dir(repo()),
        Duration::from_secs(300),
    );
    assert!(
        out.status.success(),
        "{} {args:?} failed:\n{}{}",
        python.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs the `bilateral` binary beside the test's services (target/release) on `args`, at most
/// `limit`.
pub fn bilateral(args: &[&str], limit: Duration) -> std::process::Output {
    let exe = std::env::current_exe().unwrap();
    let bin = exe
        .ancestors()
        .skip(1)
        .take(2)
        .map(|d| d.join("bilateral"))
        .find(|p| p.is_file())
        .expect("the bilateral binary (cargo builds it with the workspace)");
    run_bounded(std::process::Command::new(bin).args(args), limit)
}

/// A run of device samples control never answered: the first one's sequence number, how many,
/// and the stamps of the answered samples around it (monotonic ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SkippedRun {
    /// The first skipped sample's number.
    pub first: u64,
    /// Samples skipped.
    pub count: u64,
    /// Stamp of the answered sample before the run (ns).
    pub from_ns: u64,
    /// Stamp of the answered sample after it (ns).
    pub to_ns: u64,
}

/// The stamp of device sample `seq`, which control answered, from `samples` (ns).
fn answered_stamp(samples: &[shared::frames::DeviceSample], seq: u64) -> u64 {
    samples
        .iter()
        .find(|s| s.header.seq == seq)
        .map(|s| s.header.stamp_ns)
        .unwrap_or_else(|| panic!("the log lacks device sample {seq}, which control answered"))
}

/// The runs of samples that `states` (in order) skip, with the stamps from `samples`.
pub fn skipped_runs(
    states: &[shared::frames::ControlState],
    samples: &[shared::frames::DeviceSample],
) -> Vec<SkippedRun> {
    let stamp = |seq| answered_stamp(samples, seq);
    let mut runs = Vec::new();
    for w in states.windows(2) {
        assert!(
            w[1].sample_seq > w[0].sample_seq,
            "control answered sample {} after sample {}",
            w[1].sample_seq,
            w[0].sample_seq
        );
        let count = w[1].sample_seq - w[0].sample_seq - 1;
        if count > 0 {
            runs.push(SkippedRun {
                first: w[0].sample_seq + 1,
                count,
                from_ns: stamp(w[0].sample_seq),
                to_ns: stamp(w[1].sample_seq),
            });
        }
    }
    runs
}

/// Unanswered samples at the end of an episode closed on request (STOP, SIGTERM) that are the
/// close's, not control's: the logger closes it at once while the answers to the last samples it
/// took may still be on their way (an episode of a fixed length waits for the answer to its last
/// sample instead). At an episode's start there are none: the logger keeps an answer that came
/// before its sample (its answers wait until the episode's first sample is known).
pub const CLOSE_SLACK: u64 = 2;

/// Every run of the episode's device samples control never answered: the gaps between its
/// states ([`skipped_runs`]), the samples before its first state, and those after its last (in
/// an episode closed on request, beyond [`CLOSE_SLACK`] of them). A run at an edge has the
/// stamp of the episode's first or last device sample on its open side.
pub fn unanswered_runs(e: &logger::reader::Episode) -> Vec<SkippedRun> {
    let states = &e.control_states;
    let samples = &e.device_samples;
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return Vec::new();
    };
    let stamp_of = |seq| answered_stamp(samples, seq);
    let (Some(first_state), Some(last_state)) = (states.first(), states.last()) else {
        return vec![SkippedRun {
            first: first.header.seq,
            count: last.header.seq - first.header.seq + 1,
            from_ns: first.header.stamp_ns,
            to_ns: last.header.stamp_ns,
        }];
    };
    let fixed_length = e
        .summary
        .as_ref()
        .and_then(|s| s.get("ticks_requested"))
        .is_some_and(|t| t != "0");
    let mut runs = Vec::new();
    if first_state.sample_seq > first.header.seq {
        runs.push(SkippedRun {
            first: first.header.seq,
            count: first_state.sample_seq - first.header.seq,
            from_ns: first.header.stamp_ns,
            to_ns: stamp_of(first_state.sample_seq),
        });
    }
    runs.extend(skipped_runs(states, samples));
    let trailing = last.header.seq.saturating_sub(last_state.sample_seq);
    if trailing > 0 && (fixed_length || trailing > CLOSE_SLACK) {
        runs.push(SkippedRun {
            first: last_state.sample_seq + 1,
            count: trailing,
            from_ns: stamp_of(last_state.sample_seq),
            to_ns: last.header.stamp_ns,
        });
    }
    runs
}

/// The verdict "every device sample is answered by a control state, in order, except where the
/// host held a loop up" on one run: a run of samples control never answered (its backlog
/// overflowed) is the host's only when a witness on the device's or control's CPU, one priority
/// above them, was itself late by at least half the run's span at a moment overlapping it
/// ([`own_shortfalls`]); a run it does not excuse fails, naming it. A run whose witnesses
/// missed more than `shared::witness::NOISY_SHARE` of their deadlines is not judged.
pub fn control_answered_every_sample(
    e: &logger::reader::Episode,
    device_cpu: &shared::witness::Record,
    control_cpu: &shared::witness::Record,
) -> Result<String, Judged> {
    let states = &e.control_states;
    let runs = unanswered_runs(e);
    let skipped: u64 = runs.iter().map(|r| r.count).sum();
    let (own, all) = own_shortfalls(
        &[device_cpu, control_cpu],
        runs.iter().map(|r| (r.from_ns, r.to_ns)),
    );
    let late = |r: &shared::witness::Record| {
        format!(
            "{} of {} wake-ups late, max {:.1} ms",
            r.late(shared::witness::LATE_NS),
            r.ticks.len(),
            r.lateness().max_ns as f64 / 1e6
        )
    };
    let summary = format!(
        "control skipped {skipped} device samples in {all} runs, {own} of them not excused by a \
         witness late by half as long (device CPU: {}; control CPU: {})",
        late(device_cpu),
        late(control_cpu)
    );
    let (first, last) = match (e.device_samples.first(), e.device_samples.last()) {
        (Some(a), Some(b)) => (a.header.stamp_ns, b.header.stamp_ns),
        _ => return Err(Judged::Failed("no device samples".into())),
    };
    host_quiet_enough(&[device_cpu, control_cpu], first, last)
        .map_err(|why| Judged::NotJudged(format!("{why}; {summary}")))?;
    if own > 0 {
        return Err(Judged::Failed(format!(
            "control skipped device samples the witnesses do not excuse: runs (first sample, \
             count, ms) {:?}; {summary}; {}",
            runs.iter()
                .map(|r| (r.first, r.count, (r.to_ns - r.from_ns) as f64 / 1e6))
                .collect::<Vec<_>>(),
            where_lost(e, &runs)
        )));
    }
    let n = e.device_samples.len() as i64 - skipped as i64;
    if (states.len() as i64 - n).abs() > 2 {
        return Err(Judged::Failed(format!(
            "{} states for {} samples, {skipped} of them skipped",
            states.len(),
            e.device_samples.len()
        )));
    }
    Ok(summary)
}

/// Where the samples of `runs` went unanswered: the logger's count of frames lost on each
/// topic (gaps in a publisher's frame numbers: lost between the publisher and the logger), and
/// the frame numbers of control's states on either side of each run (consecutive numbers: control
/// never stepped on the run's samples; a gap: its states were lost on the way).
fn where_lost(e: &logger::reader::Episode, runs: &[SkippedRun]) -> String {
    let lost: Vec<String> = e
        .summary
        .iter()
        .flatten()
        .filter(|(k, v)| k.starts_with("lost.") && v.as_str() != "0")
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let around: Vec<String> = runs
        .iter()
        .map(|r| {
            let before = e
                .control_states
                .iter()
                .rev()
                .find(|s| s.sample_seq < r.first)
                .map(|s| s.header.seq);
            let after = e
                .control_states
                .iter()
                .find(|s| s.sample_seq >= r.first + r.count)
                .map(|s| s.header.seq);
            format!(
                "run from sample {}: states {before:?} then {after:?}",
                r.first
            )
        })
        .collect();
    format!(
        "the logger lost {}; {}",
        if lost.is_empty() {
            "no frames".to_owned()
        } else {
            lost.join(", ")
        },
        around.join("; ")
    )
}

/// Why a run was not passed.
#[derive(Debug)]
pub enum Judged {
    /// The verdict failed, saying why.
    Failed(String),
    /// The host was too noisy to judge the run.
    NotJudged(String),
}

/// [`judged_no_skip`], and the run has no hole at all: `false` also when the verdict held only
/// because a witness excused a hole (the host held a loop up long enough to skip samples). Such
/// a run cannot carry a test's checks of what was recorded, which assume every tick (a stalled
/// control's aftermath is not what they judge), so the test records it again
/// ([`until_judged`]).
pub fn judged_whole(e: &logger::reader::Episode, records: &[shared::witness::Record]) -> bool {
    if !judged_no_skip(e, records) {
        return false;
    }
    let excused: u64 = unanswered_runs(e).iter().map(|r| r.count).sum();
    if excused > 0 {
        println!(
            "the host made a hole of {excused} samples in the episode (excused above); the \
             run cannot carry the rest of the test, so it is not judged"
        );
        return false;
    }
    true
}

/// A witness on each of the two CPUs one priority above the loops of [`BENCH_CONFIG`], for
/// runs of up to `seconds` whose loops are not pinned.
pub fn witnesses_on_both_cpus(seconds: f64) -> Vec<shared::witness::Witness> {
    witnesses_on_both_cpus_at(shared::witness::Settings::above(BENCH_PRIORITY), seconds)
}

/// A 1 ms witness on each of the two CPUs at SCHED_FIFO `priority` (0: the normal scheduler,
/// beside normal-priority processes such as the bridges), for runs of up to `seconds`.
pub fn witnesses_on_both_cpus_at(priority: u8, seconds: f64) -> Vec<shared::witness::Witness> {
    (0..2)
        .map(|cpu| {
            shared::witness::Witness::start(shared::witness::Settings::new(
                1_000_000,
                priority,
                Some(cpu),
                seconds,
            ))
            .expect("witness thread")
        })
        .collect()
}

/// Control answered every device sample in order, except where a witness shows the host held
/// the loops up ([`control_answered_every_sample`]; the loops are not pinned, so either
/// CPU's witness can excuse): `true` when that held, `false` when the host was too noisy to
/// judge (the test runs again, [`until_judged`]); panics when it failed.
pub fn judged_no_skip(e: &logger::reader::Episode, records: &[shared::witness::Record]) -> bool {
    match control_answered_every_sample(e, &records[0], &records[1]) {
        Ok(summary) => {
            println!("{summary}");
            true
        }
        Err(Judged::NotJudged(why)) => {
            println!("{why}");
            false
        }
        Err(Judged::Failed(why)) => panic!("{why}"),
    }
}
