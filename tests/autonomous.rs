//! The trained policy through the real processes (logger, control, inference, the simulated
//! device with nobody at the master): model 2 draws along a 15-degree ruler it never saw; a
//! model swap in the middle of a run (to another network, the position-only ablation) misses
//! no control tick, changes the identity the commands carry, and every command's values are
//! model 2's before it and the new network's from it on (replayed offline on the logged
//! control states), no longer what model 2 would have published; a stalled inference process
//! (SIGSTOP) leaves control on time and in safe hold within the command expiry, and control
//! resumes the policy after SIGCONT; every kind of bad model is refused with its own reason
//! (not a word of its file's name) while the running model stays in charge; a policy that
//! drives the arm out of the workspace on purpose (a fixture model) is stopped by control's
//! safety envelope and the arm held at its bounds; a swap from model 2 to the chunked model 3
//! and back misses no tick and every step of the log is its model's.

mod support;

use inference::PolicyRunner;
use nix::sys::signal::Signal;
use rig::model_client::ModelClient;
use rig::process::Service;
use shared::frames::{control_flags, service_id, ControlMode};
use shared::model_frames::{model_result, ModelStatus};
use shared::Config;
use std::path::{Path, PathBuf};
use std::time::Duration;
use support::{wait_for_file, Bench};

fn model2() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/model2.onnx")
}

/// Starts logger (recording `ticks` samples as `name`, if given), control in model 2's mode,
/// inference on `model`, then the device with nobody at the master; returns the inference
/// process's index.
fn start(bench: &mut Bench, model: &Path, episode: Option<(&str, u64)>, angle: &str) -> usize {
    let out = bench.episodes().display().to_string();
    let mut ids = vec![service_id::CONTROL, service_id::INFERENCE];
    if let Some((name, ticks)) = episode {
        let ticks = ticks.to_string();
        bench.start(
            Service::Logger,
            &["--out", &out, "--episode", name, "--ticks", &ticks],
        );
        ids.push(service_id::LOGGER);
    }
    bench.start(Service::Control, &["--mode", "model2"]);
    let model = model.display().to_string();
    let inference = bench.start(Service::Inference, &["--model", &model]);
    bench.wait_ready(&ids);
    bench.start(
        Service::Device,
        &["--nobody", "--angle", angle, "--seed", "1"],
    );
    bench.wait_ready(&[service_id::DEVICE]);
    inference
}

fn read(bench: &Bench, name: &str) -> logger::reader::Episode {
    let path = bench.episodes().join(format!("{name}.mcap"));
    assert!(
        wait_for_file(&path, Duration::from_secs(40)),
        "no episode {name}\n{}",
        bench.log_text()
    );
    let e = logger::reader::read_episode(&path).unwrap();
    assert!(e.truncated.is_none(), "{:?}", e.truncated);
    assert_eq!(e.summary.as_ref().expect("summary")["lost_total"], "0");
    e
}

/// How long a test's witnesses record (s): the longest episode (8000 ticks) with start-up and
/// the wait for its file, with room to spare.
const WITNESS_S: f64 = 60.0;

/// Asserts [`support::control_answered_every_sample`]: `true` when it held, `false` when the run was not
/// judged (the caller runs it again, `support::until_judged`); panics when it failed.
fn assert_no_control_tick_missed(
    e: &logger::reader::Episode,
    witnesses: support::PinnedWitnesses,
) -> bool {
    let (device_cpu, control_cpu) = witnesses.finish();
    support::judged_no_skip(e, &[device_cpu, control_cpu])
}

#[test]
fn a_skipped_run_is_the_runtimes_unless_a_witness_was_late_around_it() {
    use shared::frames::{ControlState, DeviceSample};
    use shared::witness::{Record, Tick};
    const MS: u64 = 1_000_000;
    let samples: Vec<DeviceSample> = (0..40u64)
        .map(|seq| {
            let mut s = DeviceSample::default();
            s.header.seq = seq;
            s.header.stamp_ns = 10 * MS + seq * MS;
            s
        })
        .collect();
    // Control answers 0-9 and 30-39: it skipped 10-29.
    let states: Vec<ControlState> = (0..10u64)
        .chain(30..40)
        .map(|seq| ControlState {
            sample_seq: seq,
            ..Default::default()
        })
        .collect();
    let runs = support::skipped_runs(&states, &samples);
    assert_eq!(
        runs,
        vec![support::SkippedRun {
            first: 10,
            count: 20,
            from_ns: 19 * MS,
            to_ns: 40 * MS,
        }]
    );
    // A witness late by `ms` at deadline `k`.
    let witness = |late_at: Option<(u64, u64)>| Record {
        period_ns: MS,
        ticks: (0..60u64)
            .map(|k| Tick {
                deadline_ns: k * MS,
                wake_ns: k * MS
                    + match late_at {
                        Some((at, ms)) if at == k => ms * MS,
                        _ => 20_000,
                    },
            })
            .collect(),
        granted: String::new(),
    };
    let spans = || runs.iter().map(|r| (r.from_ns, r.to_ns));
    let on_time = witness(None);
    assert_eq!(
        support::own_shortfalls(&[&on_time, &on_time], spans()),
        (1, 1)
    );
    // The run spans 21 ms: a witness 12 ms late inside it excuses it, one 5 ms late does not
    // (an excuse is sized to the loss).
    let late = witness(Some((25, 12)));
    assert_eq!(support::own_shortfalls(&[&on_time, &late], spans()), (0, 1));
    let hiccup = witness(Some((25, 5)));
    assert_eq!(
        support::own_shortfalls(&[&on_time, &hiccup], spans()),
        (1, 1)
    );
    // A witness late well before the run does not excuse it.
    let late_before = witness(Some((2, 12)));
    assert_eq!(
        support::own_shortfalls(&[&late_before, &on_time], spans()),
        (1, 1)
    );
}

#[test]
fn samples_unanswered_at_an_episodes_edges_are_skipped_runs_too() {
    use shared::frames::{ControlState, DeviceSample};
    const MS: u64 = 1_000_000;
    let episode = |answered: std::ops::Range<u64>, ticks_requested: &str| {
        let mut e = logger::reader::Episode {
            device_samples: (100..140u64)
                .map(|seq| {
                    let mut s = DeviceSample::default();
                    s.header.seq = seq;
                    s.header.stamp_ns = seq * MS;
                    s
                })
                .collect(),
            control_states: answered
                .map(|seq| ControlState {
                    sample_seq: seq,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        };
        e.summary = Some([("ticks_requested".to_owned(), ticks_requested.to_owned())].into());
        e
    };
    let run = |first, count, from_ms: u64, to_ms: u64| support::SkippedRun {
        first,
        count,
        from_ns: from_ms * MS,
        to_ns: to_ms * MS,
    };
    // Every sample answered: nothing.
    assert_eq!(support::unanswered_runs(&episode(100..140, "40")), vec![]);
    // The first three and the last one of a 40-tick episode unanswered: both edges.
    assert_eq!(
        support::unanswered_runs(&episode(103..139, "40")),
        vec![run(100, 3, 100, 103), run(139, 1, 138, 139)]
    );
    // Closed on request: the last two are the close's, a third is control's.
    assert_eq!(support::unanswered_runs(&episode(100..138, "0")), vec![]);
    assert_eq!(
        support::unanswered_runs(&episode(100..137, "0")),
        vec![run(137, 3, 136, 139)]
    );
    // No state at all: the whole episode.
    assert_eq!(
        support::unanswered_runs(&episode(0..0, "40")),
        vec![run(100, 40, 100, 139)]
    );
    // An episode from the device's first sample: one unanswered at its start is control's
    // (the logger keeps an answer that came before its sample).
    let from_zero = |answered: std::ops::Range<u64>| {
        let mut e = episode(answered, "40");
        for s in &mut e.device_samples {
            s.header.seq -= 100;
        }
        e
    };
    assert_eq!(support::unanswered_runs(&from_zero(0..40)), vec![]);
    assert_eq!(
        support::unanswered_runs(&from_zero(1..40)),
        vec![run(0, 1, 100, 101)]
    );
}

/// Asks the inference process to load `path` and waits for its answer.
fn load(bench: &Bench, path: &Path) -> ModelStatus {
    let client = ModelClient::open(&bench.ipc).unwrap();
    client
        .load(path, Duration::from_secs(20))
        .unwrap()
        .unwrap_or_else(|| {
            panic!(
                "no answer to loading {}\n{}",
                path.display(),
                bench.log_text()
            )
        })
}

#[test]
fn model2_draws_along_a_15_degree_ruler_through_the_processes() {
    let _one = support::exclusive();
    let e = support::until_judged("model 2 through the processes", |_| {
        let mut bench = Bench::pinned("autonomous");
        let witnesses = support::pinned_witnesses(WITNESS_S);
        start(&mut bench, &model2(), Some(("auto15", 8000)), "15");
        let e = read(&bench, "auto15");
        assert_no_control_tick_missed(&e, witnesses).then_some(e)
    });
    assert!(
        e.policy_commands.len() > 300,
        "{} policy commands",
        e.policy_commands.len()
    );
    let mut config = Config::default();
    config.simulator.world.ruler_angle_deg = 15.0;
    let outcome = eval::episode_trace::outcome(&config, &e, 1);
    assert!(
        outcome.drawn_m >= 0.02,
        "drew {:.1} mm",
        outcome.drawn_m * 1e3
    );
    // Each command at its moment, as the evaluation uses it: 20 ms (the horizon) after the
    // state it read, never before (the tick nearest the moment: half a tick of the two wake-ups'
    // jitter at most early), later only when it came late.
    let [first, median, last] = outcome.command_delay_ms.expect("commands used");
    println!("commands used {first:.2} / {median:.2} / {last:.2} ms after their input (fewest / median / most)");
    assert!(
        first >= 19.5,
        "a command used {first:.2} ms after its input"
    );
    assert!((19.5..=20.5).contains(&median), "median {median:.2} ms");
}

/// The same trials (seeds, worlds, start poses, noise) in virtual time and through the real
/// processes at the README's settings: each trial's length within 10 % (median), the same
/// verdicts, and every command used at its moment in both (models 1 and 2: 20 ms after its
/// input, their horizon; model 3's chunks from 20 ms after theirs, `inference.chunk_start_s`).
/// The full table is the documented `bilateral eval --parity` command (docs/learning.md); this
/// runs three trials of each model.
#[test]
fn the_processes_draw_what_the_evaluation_scores_on_the_same_trials() {
    use eval::suite::{self, Plan};
    use eval::trial::TrialSettings;
    let _one = support::exclusive();
    let dir = tempfile::tempdir().unwrap();
    // The processes run as deployed: device and control at a real-time priority, pinned. At
    // normal scheduling the simulated device fell up to 1.8 s behind the clock in an 8 s trial
    // on this VM, and the commands met a plant younger than the one they were computed for.
    let config = Config::parse(lab::faults::MATRIX_CONFIG, None).unwrap();
    let models = [
        model2(),
        model2().with_file_name("model1.onnx"),
        model2().with_file_name("model3.onnx"),
    ];
    let plan = Plan {
        policies: suite::policies(&models, false, config.inference.library()).unwrap(),
        angles: vec![15.0],
        trials: 3,
        first_seed: suite::DEV_FIRST_SEED,
        settings: TrialSettings {
            seconds: 8.0,
            conditions: eval::conditions::Conditions::PAPER,
        },
    };
    let library = config.inference.library();
    let virtual_time = suite::run(&config, &plan, library, None, |_, _, _, _| {}).unwrap();
    let mut processes = cli::eval_processes::Processes::new(
        dir.path(),
        &format!("t{}_parity_", std::process::id()),
        shared::shutdown::Shutdown::new(),
    )
    .unwrap();
    let through = suite::run(
        &config,
        &plan,
        library,
        Some(&mut processes),
        |_, _, _, _| {},
    )
    .unwrap();
    let rows = eval::parity::compare(&virtual_time, &through).unwrap();
    println!("{}", eval::parity::markdown(&rows));
    // The network read, through the processes, the states it reads in virtual time: the last
    // of every policy period, whenever the inference process woke.
    let mut episodes = 0;
    for entry in std::fs::read_dir(dir.path()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "mcap") {
            continue;
        }
        let e = logger::reader::read_episode(&path).unwrap();
        // Models 1 and 2 every 20 ms, model 3's chunks every 10 ms.
        let read: Vec<(u64, u64, u64)> = e
            .policy_commands
            .iter()
            .map(|c| (c.header.seq, c.state_seq, 20))
            .chain(
                e.policy_chunks
                    .iter()
                    .map(|c| (c.header.seq, c.state_seq, 10)),
            )
            .collect();
        assert!(read.len() > 300, "{}: {} steps", path.display(), read.len());
        for (seq, state, every) in read {
            assert!(
                inference::runner::steps_on(state, every),
                "{}: step {seq} read state {state}, not a policy period's last",
                path.display(),
            );
        }
        episodes += 1;
    }
    assert_eq!(episodes, 9);
    for r in &rows {
        let n = r.trials.len();
        assert_eq!(n, 3);
        assert_eq!(r.same_success, n, "{}", r.label);
        assert!(
            r.median_difference <= 0.10,
            "{}: median difference {:.1} %",
            r.label,
            r.median_difference * 100.0
        );
        for t in &r.trials {
            assert_eq!(
                t.command_delay_ms.0,
                Some(20.0),
                "{} seed {}",
                r.label,
                t.seed
            );
            let d = t
                .command_delay_ms
                .1
                .expect("commands used through the processes");
            assert!(
                (19.5..=20.5).contains(&d),
                "{} seed {}: commands used {d:.2} ms after their input (median)",
                r.label,
                t.seed
            );
        }
    }
}

/// The policy commands of the log, replayed offline through the inference process's own core
/// ([`PolicyRunner`]) on the logged control states: model 2 up to command `swap`, then
/// `swapped_in` as the process swaps (zero LSTM state, at a step boundary), and beside it model
/// 2 kept throughout. Each command is stepped on the states up to the one it names (the window
/// holds the last policy period's, which the process's 64-state buffer always has). Returns,
/// per replayed command, the largest difference of its values from the replay's and from
/// model 2 kept.
fn replay_swap(e: &logger::reader::Episode, swap: usize, swapped_in: &Path) -> Vec<(f64, f64)> {
    let config = Config::default();
    let (period, expiry) = (config.control.period_s, config.inference.expiry_s);
    let open =
        |p: &Path| models::runtime::OrtPolicy::open(p, None).unwrap_or_else(|e| panic!("{e}"));
    let mut replay = PolicyRunner::new(open(&model2()), period, expiry);
    let mut kept = PolicyRunner::new(open(&model2()), period, expiry);
    let states = &e.control_states;
    assert_eq!(
        states[0].header.seq, 0,
        "the log lacks control's first states"
    );
    assert_eq!(
        e.policy_commands[0].header.seq, 0,
        "the log lacks the first policy commands"
    );
    let last_state = states.last().unwrap().header.seq;
    let mut next = 0;
    let mut out = Vec::new();
    let diff = |a: &[f64; 9], b: &[f64; 9]| {
        a.iter()
            .zip(b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    for (k, c) in e.policy_commands.iter().enumerate() {
        if c.state_seq > last_state {
            break; // the logger stopped before the state this command read
        }
        if k == swap {
            replay.replace_policy(open(swapped_in), period);
        }
        while next < states.len() && states[next].header.seq <= c.state_seq {
            replay.observe(&states[next]);
            kept.observe(&states[next]);
            next += 1;
        }
        let mine = replay.step(c.header.stamp_ns).unwrap();
        let old = kept.step(c.header.stamp_ns).unwrap();
        assert_eq!(mine.model_hash, c.model_hash, "command {k}");
        out.push((diff(&mine.values, &c.values), diff(&old.values, &c.values)));
    }
    out
}

#[test]
fn a_swap_mid_run_misses_no_tick_and_the_new_network_computes_every_command_after_it() {
    let _one = support::exclusive();
    // Another network of the same kind, inputs read by name and period: the position-only
    // ablation (trained on the same data without the force inputs).
    let other = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/model2-position-only.onnx");
    let (e, status) = support::until_judged("a swap mid-run", |_| {
        let mut bench = Bench::pinned_full_precision("swap");
        let witnesses = support::pinned_witnesses(WITNESS_S);
        start(&mut bench, &model2(), Some(("swap", 6000)), "15");
        std::thread::sleep(Duration::from_secs(2));
        let status = load(&bench, &other);
        assert_eq!(status.result, model_result::LOADED, "{}", status.reason());
        let e = read(&bench, "swap");
        assert_no_control_tick_missed(&e, witnesses).then_some((e, status))
    });

    let hashes: Vec<u64> = e.policy_commands.iter().map(|p| p.model_hash).collect();
    let (first, last) = (hashes[0], *hashes.last().unwrap());
    assert_ne!(first, last, "the identity did not change");
    assert_eq!(last, status.model_hash);
    let changes = hashes.windows(2).filter(|w| w[0] != w[1]).count();
    assert_eq!(changes, 1, "identity changed {changes} times");
    let swap = hashes.iter().position(|h| *h == last).unwrap();

    // Another network indeed: from a zero state on the same control states (the first policy
    // period of the run), its command differs from model 2's.
    let config = Config::default();
    let (period, expiry) = (config.control.period_s, config.inference.expiry_s);
    let open =
        |p: &Path| models::runtime::OrtPolicy::open(p, None).unwrap_or_else(|e| panic!("{e}"));
    let (mut a, mut b) = (
        PolicyRunner::new(open(&model2()), period, expiry),
        PolicyRunner::new(open(&other), period, expiry),
    );
    for s in &e.control_states[..a.span()] {
        a.observe(s);
        b.observe(s);
    }
    let (a, b) = (a.step(0).unwrap().values, b.step(0).unwrap().values);
    let apart = (0..9).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max);
    assert!(
        apart > 1e-3,
        "the two networks agree to {apart:e} on the same input: {a:?}"
    );

    // The values: before the swap model 2's, from the swap on the new network's, and from the
    // swap on no longer what model 2 would have published on the same states.
    let replayed = replay_swap(&e, swap, &other);
    assert!(
        replayed.len() > swap + 50,
        "{} commands replayed, the swap at {swap}",
        replayed.len()
    );
    const SAME: f64 = 1e-9;
    for (k, (mine, _)) in replayed.iter().enumerate() {
        assert!(
            *mine < SAME,
            "command {k} (the swap at {swap}) differs by {mine:e} from the replay of {}",
            if k < swap {
                "model 2"
            } else {
                "the new network"
            }
        );
    }
    let after: Vec<f64> = replayed[swap..].iter().map(|(_, old)| *old).collect();
    let first_after = after[0];
    let least = after.iter().copied().fold(f64::INFINITY, f64::min);
    let worst = replayed.iter().map(|(m, _)| *m).fold(0.0, f64::max);
    println!(
        "the networks {apart:.4} apart on the same input; {} commands replayed to {worst:e}; after the swap at {swap} they differ from model 2 \
         kept by {first_after:.4} at the first command, at least {least:.2e} over all",
        replayed.len()
    );
    assert!(
        first_after > 1e-3,
        "the first command after the swap is model 2's to {first_after:e}"
    );
    let model2_like = after.iter().filter(|d| **d < 1e-4).count();
    assert_eq!(
        model2_like, 0,
        "{model2_like} commands after the swap are model 2's"
    );

    // Once the policy runs, control never lacks a usable command, swap or not.
    let stale = stale_once_running(&e);
    assert_eq!(stale, 0, "{stale} ticks without a usable command");
}

/// Control ticks flagged without a usable policy command from the first tick in model 2's mode
/// (the policy in charge) to the end of the log.
fn stale_once_running(e: &logger::reader::Episode) -> usize {
    let running = e
        .control_states
        .iter()
        .position(|s| s.mode == ControlMode::AutonomousModel2 as u32)
        .expect("the policy took over");
    e.control_states[running..]
        .iter()
        .filter(|s| s.flags & control_flags::POLICY_STALE != 0)
        .count()
}

/// What a policy published at one step, as the log has it: model 1's or 2's command, or
/// model 3's chunk.
#[derive(Debug, Clone, Copy)]
#[allow(clippy::large_enum_variant)] // a test's list of a few hundred steps
enum Published {
    Command(shared::frames::PolicyCommand),
    Chunk(shared::frames::PolicyChunk),
}

impl Published {
    fn state_seq(&self) -> u64 {
        match self {
            Published::Command(c) => c.state_seq,
            Published::Chunk(c) => c.state_seq,
        }
    }
    fn model_hash(&self) -> u64 {
        match self {
            Published::Command(c) => c.model_hash,
            Published::Chunk(c) => c.model_hash,
        }
    }
    fn stamp_ns(&self) -> u64 {
        match self {
            Published::Command(c) => c.header.stamp_ns,
            Published::Chunk(c) => c.header.stamp_ns,
        }
    }
    /// Its values: the command's 9, or the chunk's `len` rows of 9.
    fn values(&self) -> Vec<f64> {
        match self {
            Published::Command(c) => c.values.to_vec(),
            Published::Chunk(c) => c.values[..c.len as usize].concat(),
        }
    }
}

/// Model 2 to model 3 and back while the arm runs: a swap across kinds (one command every
/// 20 ms to a chunk of 10 every 10 ms), periods and input windows. No control tick lacks a
/// usable command, the identities change twice, and every command and chunk of the log,
/// replayed offline through the inference process's core on the logged control states with the
/// models swapped where the log's identity changes, is the replay's to 1e-9: model 2's before
/// the first swap and after the second, model 3's between.
#[test]
fn a_swap_from_model_2_to_model_3_and_back_misses_no_tick_and_each_step_is_its_models() {
    let _one = support::exclusive();
    let model3 = model2().with_file_name("model3.onnx");
    let (e, statuses) = support::until_judged("a swap to model 3 and back", |_| {
        let mut bench = Bench::pinned_full_precision("swap3");
        let witnesses = support::pinned_witnesses(WITNESS_S);
        start(&mut bench, &model2(), Some(("swap3", 8000)), "15");
        std::thread::sleep(Duration::from_secs(2));
        let to3 = load(&bench, &model3);
        assert_eq!(to3.result, model_result::LOADED, "{}", to3.reason());
        assert_eq!(to3.model_kind, 3);
        std::thread::sleep(Duration::from_secs(2));
        let back = load(&bench, &model2());
        assert_eq!(back.result, model_result::LOADED, "{}", back.reason());
        let e = read(&bench, "swap3");
        assert_no_control_tick_missed(&e, witnesses).then_some((e, [to3, back]))
    });

    let mut published: Vec<Published> = e
        .policy_commands
        .iter()
        .map(|c| Published::Command(*c))
        .chain(e.policy_chunks.iter().map(|c| Published::Chunk(*c)))
        .collect();
    // In step order: each step reads a later state. Each topic numbers its own frames.
    published.sort_by_key(Published::state_seq);
    assert!(
        published
            .windows(2)
            .all(|w| w[1].stamp_ns() > w[0].stamp_ns()),
        "steps out of order"
    );
    for (what, seqs) in [
        (
            "command",
            e.policy_commands
                .iter()
                .map(|c| c.header.seq)
                .collect::<Vec<_>>(),
        ),
        (
            "chunk",
            e.policy_chunks.iter().map(|c| c.header.seq).collect(),
        ),
    ] {
        assert!(
            seqs.iter().enumerate().all(|(i, s)| *s == i as u64),
            "the log lacks a {what}: {:?}",
            &seqs[..seqs.len().min(10)]
        );
    }
    let hashes: Vec<u64> = published.iter().map(Published::model_hash).collect();
    let changes: Vec<usize> = (1..hashes.len())
        .filter(|&k| hashes[k] != hashes[k - 1])
        .collect();
    assert_eq!(changes.len(), 2, "identity changed at steps {changes:?}");
    let (to3, back) = (changes[0], changes[1]);
    assert_eq!(hashes[to3], statuses[0].model_hash);
    assert_eq!(hashes[back], statuses[1].model_hash);
    assert_eq!(hashes[0], hashes[back], "not model 2 again");
    assert!(
        published[..to3]
            .iter()
            .chain(&published[back..])
            .all(|p| matches!(p, Published::Command(_))),
        "model 2 published a chunk"
    );
    assert!(
        published[to3..back]
            .iter()
            .all(|p| matches!(p, Published::Chunk(_))),
        "model 3 published a single command"
    );
    assert!(back - to3 > 100, "{} chunks of model 3", back - to3);

    // The replay, on the inference process's own core.
    let config = Config::default();
    let (period, expiry) = (config.control.period_s, config.inference.expiry_s);
    let open =
        |p: &Path| models::runtime::OrtPolicy::open(p, None).unwrap_or_else(|e| panic!("{e}"));
    let mut runner = PolicyRunner::new(open(&model2()), period, expiry);
    let states = &e.control_states;
    assert_eq!(
        states[0].header.seq, 0,
        "the log lacks control's first states"
    );
    let last_state = states.last().unwrap().header.seq;
    let (mut next, mut replayed, mut worst) = (0, 0, 0.0f64);
    for (k, p) in published.iter().enumerate() {
        if p.state_seq() > last_state {
            break; // the logger stopped before the state this step read
        }
        if k == to3 {
            runner.replace_policy(open(&model3), period);
        } else if k == back {
            runner.replace_policy(open(&model2()), period);
        }
        while next < states.len() && states[next].header.seq <= p.state_seq() {
            runner.observe(&states[next]);
            next += 1;
        }
        let mine = if runner.chunked() {
            Published::Chunk(runner.step_chunk(p.stamp_ns()).unwrap())
        } else {
            Published::Command(runner.step(p.stamp_ns()).unwrap())
        };
        assert_eq!(mine.model_hash(), p.model_hash(), "step {k}");
        assert_eq!(mine.state_seq(), p.state_seq(), "step {k}");
        let (a, b) = (mine.values(), p.values());
        assert_eq!(a.len(), b.len(), "step {k}");
        let d = a
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            d < 1e-9,
            "step {k} (swaps at {to3} and {back}) differs by {d:e} from the replay"
        );
        worst = worst.max(d);
        replayed += 1;
    }
    assert!(
        replayed > back + 50,
        "{replayed} steps replayed, the swap back at {back}"
    );

    // Once the policy runs, control never lacks a usable command, across both swaps.
    let stale = stale_once_running(&e);
    println!(
        "{} steps ({} chunks of model 3 between steps {to3} and {back}), {replayed} replayed to {worst:e}; {stale} ticks without a usable command",
        published.len(),
        back - to3
    );
    assert_eq!(stale, 0, "{stale} ticks without a usable command");
}

#[test]
fn a_stalled_inference_process_leaves_control_on_time_and_in_safe_hold() {
    let _one = support::exclusive();
    let e = support::until_judged("a stalled inference process", |_| {
        let mut bench = Bench::pinned("stall");
        let witnesses = support::pinned_witnesses(WITNESS_S);
        let inference = start(&mut bench, &model2(), Some(("stall", 7000)), "15");
        std::thread::sleep(Duration::from_secs(2));
        bench.running[inference].signal(Signal::SIGSTOP).unwrap();
        std::thread::sleep(Duration::from_secs(1));
        bench.running[inference].signal(Signal::SIGCONT).unwrap();
        let e = read(&bench, "stall");
        assert_no_control_tick_missed(&e, witnesses).then_some(e)
    });

    // The stall: the longest pause between policy commands.
    let (i, gap) = e
        .policy_commands
        .windows(2)
        .enumerate()
        .map(|(i, w)| (i, w[1].header.stamp_ns - w[0].header.stamp_ns))
        .max_by_key(|(_, g)| *g)
        .unwrap();
    assert!(
        gap > 500_000_000,
        "no stall in the commands (longest gap {gap} ns)"
    );
    let last = &e.policy_commands[i];
    let resumed = &e.policy_commands[i + 1];
    let during: Vec<_> = e
        .control_states
        .iter()
        .filter(|s| {
            s.header.stamp_ns > last.header.stamp_ns && s.header.stamp_ns < resumed.header.stamp_ns
        })
        .collect();
    let first_hold = during
        .iter()
        .find(|s| s.flags & control_flags::POLICY_STALE != 0)
        .expect("control went to safe hold");
    // Safe hold from the first tick at or after the expiry (one tick of slack for the stamp).
    assert!(
        first_hold.header.stamp_ns <= last.expiry_ns + 2_000_000,
        "safe hold {} ms after the expiry",
        (first_hold.header.stamp_ns as f64 - last.expiry_ns as f64) / 1e6
    );
    // A state is stamped with its device sample; control judges freshness when it runs, a
    // little later, so the last states before the resumed command's stamp may already use it.
    // Every other state after the expiry holds.
    for s in during
        .iter()
        .filter(|s| s.header.stamp_ns >= last.expiry_ns + 1_000_000)
    {
        assert!(
            s.mode == ControlMode::SafeHold as u32 || s.policy_seq >= resumed.header.seq,
            "not holding during the stall: state {} (stamp {} ns) in mode {} used command {}; \
             the last command before the stall was {} (expiry {} ns), the first after it {}",
            s.header.seq,
            s.header.stamp_ns,
            s.mode,
            s.policy_seq,
            last.header.seq,
            last.expiry_ns,
            resumed.header.seq
        );
    }
    // The safety property itself, over the whole run: no state used an expired command.
    for s in e
        .control_states
        .iter()
        .filter(|s| s.mode == ControlMode::AutonomousModel2 as u32)
    {
        let Some(used) = e
            .policy_commands
            .iter()
            .find(|c| c.header.seq == s.policy_seq)
        else {
            // Only a command sent before the logger subscribed may be missing from the log.
            assert!(
                s.policy_seq < e.policy_commands[0].header.seq,
                "state {} used command {} that the log lacks",
                s.header.seq,
                s.policy_seq
            );
            continue;
        };
        assert!(
            s.header.stamp_ns < used.expiry_ns,
            "state {} used command {} {} ns after its expiry",
            s.header.seq,
            used.header.seq,
            s.header.stamp_ns - used.expiry_ns
        );
    }
    // After SIGCONT control runs the policy again.
    assert!(
        e.control_states
            .iter()
            .any(|s| s.header.stamp_ns > resumed.header.stamp_ns
                && s.mode == ControlMode::AutonomousModel2 as u32
                && s.policy_seq >= resumed.header.seq),
        "control did not resume the policy"
    );
}

#[test]
fn every_kind_of_bad_model_is_refused_and_the_running_one_stays() {
    let _one = support::exclusive();
    let mut bench = Bench::new("reject");
    let bad = lab::fixtures::bad_models(&model2(), bench.dir.path()).unwrap();
    start(&mut bench, &model2(), None, "15");
    let mut running = None;
    for b in &bad {
        let status = load(&bench, &b.path);
        assert_eq!(
            status.result,
            model_result::REJECTED,
            "{} was loaded",
            b.case
        );
        // The reason names the file: match the phrase on the rest, and a phrase the path
        // itself does not contain.
        let path = b.path.display().to_string();
        assert!(
            !path.contains(b.expect),
            "{}: the path says `{}` already",
            b.case,
            b.expect
        );
        let reason = status.reason().replace(&path, "FILE");
        assert!(
            reason.contains(b.expect),
            "{}: the reason does not say `{}`: {}",
            b.case,
            b.expect,
            status.reason()
        );
        assert_eq!(status.path(), model2().display().to_string(), "{}", b.case);
        assert_eq!(
            *running.get_or_insert(status.model_hash),
            status.model_hash,
            "{}",
            b.case
        );
        println!("{}: {}", b.case, status.reason());
    }
    assert_eq!(bad.len(), 12);
}

#[test]
fn a_policy_driving_the_arm_out_is_stopped_at_the_envelope_through_the_processes() {
    let _one = support::exclusive();
    let (bench, e) = support::until_judged("a runaway policy", |_| {
        let mut bench = Bench::pinned("envelope");
        let witnesses = support::pinned_witnesses(WITNESS_S);
        // Swings the base 0.8 rad to the left, far beyond the workspace.
        let runaway = bench.dir.path().join("runaway.onnx");
        lab::fixtures::runaway(&model2(), &runaway, [0.8, 0.25, 0.3]).unwrap();
        start(&mut bench, &runaway, Some(("envelope", 4000)), "15");
        let e = read(&bench, "envelope");
        assert_no_control_tick_missed(&e, witnesses).then_some((bench, e))
    });
    let stop = control_flags::ENVELOPE_STOP;
    let first = e
        .control_states
        .iter()
        .position(|s| s.flags & stop != 0)
        .unwrap_or_else(|| {
            panic!(
                "control never stopped the runaway policy\n{}",
                bench.log_text()
            )
        });
    let ran = e.control_states[..first]
        .iter()
        .any(|s| s.mode == ControlMode::AutonomousModel2 as u32);
    assert!(ran, "the policy never ran before the stop");
    for s in &e.control_states[first..] {
        assert_ne!(s.flags & stop, 0, "the stop is latched");
        assert_eq!(s.mode, ControlMode::SafeHold as u32);
        assert!(shared::units::all_finite(&s.slave.motor_torque));
    }
    // The tip (simulator's truth) never far past the box, and held still at the end.
    let envelope = Config::default().control.envelope;
    let outside = |p: &[f64; 3]| {
        (0..3)
            .map(|i| {
                (envelope.tip_min_m[i] - p[i])
                    .max(p[i] - envelope.tip_max_m[i])
                    .max(0.0)
            })
            .fold(0.0, f64::max)
    };
    let worst = e
        .sim_truth
        .iter()
        .map(|t| outside(&t.pencil_tip))
        .fold(0.0, f64::max);
    assert!(worst < 0.01, "{:.1} mm past the bound", worst * 1e3);
    let tips: Vec<[f64; 3]> = e.sim_truth.iter().map(|t| t.pencil_tip).collect();
    let last = tips[tips.len() - 1];
    let moved = tips[tips.len() - 500..]
        .iter()
        .map(|p| (0..3).map(|i| (p[i] - last[i]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(
        moved < 0.001,
        "the arm moved {:.2} mm in the last 0.5 s",
        moved * 1e3
    );
    println!(
        "stopped at control tick {first} of {}, at most {:.1} mm outside the box, still to {:.3} mm at the end",
        e.control_states.len(),
        worst * 1e3,
        moved * 1e3
    );
}

/// The negative control of the "no sample skipped" verdict (issue 29): control stopped for
/// 300 ms 4 s into model 2's run (SIGSTOP, SIGCONT; nothing tells the verdict), beside
/// witnesses one priority above the loops. The skipped run must not be excused: the witnesses,
/// which the stop cannot delay, were late by far less than half of it. Before issue 29 this
/// passed, excused by witness wake-ups at most 10.5 ms late somewhere in the hole.
#[test]
fn a_300_ms_stall_of_control_fails_the_no_skip_verdict() {
    use lab::faults::slowness::Slowness;
    let _one = support::exclusive();
    let (failure, stop, longest) = support::until_judged("control stalled 300 ms", |_| {
        let mut bench = Bench::pinned("stall-control");
        let witnesses = support::pinned_witnesses(WITNESS_S);
        start(&mut bench, &model2(), Some(("stall", 6000)), "15");
        std::thread::sleep(Duration::from_secs(4));
        let control = bench
            .running
            .iter()
            .find(|r| r.service == Service::Control)
            .expect("control runs");
        let clock = shared::clock::MonotonicClock::new();
        let stops = Slowness::STALL
            .inflict(|s| control.signal(s), &clock)
            .expect("control stopped and continued");
        let e = read(&bench, "stall");
        let (device_cpu, control_cpu) = witnesses.finish();
        match support::control_answered_every_sample(&e, &device_cpu, &control_cpu) {
            Ok(summary) => panic!("a 300 ms stall of control passed: {summary}"),
            Err(support::Judged::NotJudged(why)) => {
                println!("{why}");
                None
            }
            Err(support::Judged::Failed(why)) => {
                let longest = support::unanswered_runs(&e)
                    .iter()
                    .map(|r| r.count)
                    .max()
                    .unwrap_or(0);
                Some((why, stops[0], longest))
            }
        }
    });
    println!("{failure}");
    assert!(
        failure.starts_with("control skipped device samples the witnesses do not excuse"),
        "{failure}"
    );
    // The longest skipped run is the stop less control's 16-sample backlog, about.
    let ms = (stop.1 - stop.0) as f64 / 1e6;
    assert!(ms >= 300.0, "stopped {ms:.1} ms");
    assert!(
        longest as f64 >= ms - 40.0 && longest as f64 <= ms + 20.0,
        "the longest skipped run is {longest} samples for a stop of {ms:.1} ms"
    );
}
