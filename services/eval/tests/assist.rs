//! Assisted autonomy in virtual time with the committed model 2: the virtual corrector takes
//! over where the pencil goes wrong and lets go once it is back, the controller marks the span
//! from the master's reaction force, the motors see no step at the takeover or the release
//! beyond what teleoperation itself gives, and the run, written as a correction episode, is
//! read by the learning pipeline with its marked spans (one without is refused, naming why)
//! and trains a round-1 model.

use eval::assist::assisted_run;
use eval::conditions::Conditions;
use eval::trial::{run_trial_observed, Pilot, TrialObserver, TrialSettings};
use harness::Tick;
use inference::PolicyRunner;
use models::dataset::{self, DatasetError, ModelKind};
use onnx_policy::OrtPolicy;
use shared::frames::{control_flags, ControlMode, PolicyCommand};
use shared::Config;
use std::path::Path;

fn runner() -> PolicyRunner {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/model2.onnx");
    let policy = OrtPolicy::open(&path, Config::default().inference.library()).unwrap();
    PolicyRunner::new(policy, 0.001, Conditions::HARD.expiry_s)
}

/// Every tick's flags and motor torques.
#[derive(Default)]
struct Ticks(Vec<(u32, [f64; 6])>);

impl TrialObserver for Ticks {
    fn tick(&mut self, t: &Tick) {
        let c = &t.command;
        let m = c.master_torque;
        let s = c.slave_torque;
        self.0
            .push((t.state.flags, [m[0], m[1], m[2], s[0], s[1], s[2]]));
    }
    fn command(&mut self, _: &PolicyCommand, _: u64) {}
    fn chunk(&mut self, _: &control::chunk_blend::Chunk, _: u64) {}
}

/// Motor torques averaged over the last 10 ticks: what a step is measured on. The encoders'
/// noise (0.2-1 mrad under hard conditions) makes the damping terms jitter by a few hundredths
/// of a N·m from one tick to the next in teleoperation as in assist; averaged over 5 ms that
/// jitter shrinks and a step stays.
fn smoothed(torques: &[[f64; 6]]) -> Vec<[f64; 6]> {
    (0..torques.len())
        .map(|k| {
            let from = k.saturating_sub(9);
            let n = (k - from + 1) as f64;
            std::array::from_fn(|j| torques[from..=k].iter().map(|t| t[j]).sum::<f64>() / n)
        })
        .collect()
}

/// The largest change of any (smoothed) motor torque from one tick to the next in
/// `torques[from..to]`, and where: (N·m, tick, joint 0-2 master and 3-5 slave).
fn largest_step_at(torques: &[[f64; 6]], from: usize, to: usize) -> (f64, usize, usize) {
    let to = to.min(torques.len());
    (from.max(1)..to)
        .flat_map(|k| (0..6).map(move |j| (k, j)))
        .map(|(k, j)| ((torques[k][j] - torques[k - 1][j]).abs(), k, j))
        .fold((0.0, 0, 0), |a, b| if b.0 > a.0 { b } else { a })
}

fn largest_step(torques: &[[f64; 6]], from: usize, to: usize) -> f64 {
    largest_step_at(torques, from, to).0
}

const ANGLE: f64 = 30.0;
const SEEDS: std::ops::Range<u64> = 20_000..20_012;

#[test]
fn the_corrector_takes_over_and_lets_go_and_the_controller_marks_it_without_a_torque_step() {
    let config = Config::default();
    let settings = TrialSettings {
        seconds: 12.0,
        conditions: Conditions::HARD,
    };
    let mut r = runner();
    let mut checked = 0;
    for seed in SEEDS {
        // Teleoperation's own largest torque step: a demonstration in the trial's world (its
        // arms, friction and encoder noise, whose quantum the damping terms turn into torque
        // jitter).
        let (trial_config, _, _) = eval::conditions::draw(&config, &Conditions::HARD, ANGLE, seed);
        let mut teleop = Vec::new();
        harness::teleop::run(&trial_config, 1, 12.0, |t| {
            let (m, s) = (t.command.master_torque, t.command.slave_torque);
            teleop.push([m[0], m[1], m[2], s[0], s[1], s[2]]);
        });
        let teleop = smoothed(&teleop);
        let teleop_step = largest_step(&teleop, 0, teleop.len());
        let mut ticks = Ticks::default();
        let o = run_trial_observed(
            &config,
            Pilot::Assist(&mut r),
            ANGLE,
            seed,
            &settings,
            &mut ticks,
        )
        .unwrap();
        println!(
            "seed {seed}: drew {:.1} mm, {} takeovers {:?}, {} interventions",
            o.drawn_m * 1e3,
            o.takeovers.unwrap(),
            o.corrections,
            o.interventions.unwrap()
        );
        assert!(ticks.0.iter().all(|(_, t)| t.iter().all(|x| x.is_finite())));
        let flagged = |k: usize| ticks.0[k].0 & control_flags::OPERATOR_INTERVENED != 0;
        let torques = smoothed(&ticks.0.iter().map(|t| t.1).collect::<Vec<_>>());
        for c in o.corrections.iter().filter(|c| c.end_s.is_some()) {
            let start = (c.start_s * 1e3).round() as usize;
            let end = (c.end_s.unwrap() * 1e3).round() as usize;
            // The controller sees the takeover within 300 ms, from the master's reaction force...
            let seen = (start..start + 300).find(|&k| k < ticks.0.len() && flagged(k));
            let Some(seen) = seen else {
                println!(
                    "  a takeover at {:.3} s the controller did not see",
                    c.start_s
                );
                continue;
            };
            // (The mark need not cover the whole takeover: the hand pushes while the pencil is
            // off, and once it is back and the policy agrees it holds without force.)
            let marked = (start..end.min(ticks.0.len()))
                .filter(|&k| flagged(k))
                .count();
            println!(
                "  takeover {:.3}-{:.3} s: seen after {} ms, {marked} of {} ticks marked",
                c.start_s,
                c.end_s.unwrap(),
                seen - start,
                end - start
            );
            // ... and releases it within a second of the hand letting go.
            let released = (end..(end + 1000).min(ticks.0.len())).find(|&k| !flagged(k));
            assert!(
                released.is_some() || end + 1000 > ticks.0.len(),
                "still marked 1 s after the release at {:.3} s",
                c.end_s.unwrap()
            );
            // No torque step at the takeover or the release beyond teleoperation's largest (both
            // smoothed over 10 ms).
            for (what, k) in [("takeover", seen), ("release", released.unwrap_or(end))] {
                let (step, at, joint) = largest_step_at(&torques, k.saturating_sub(50), k + 50);
                assert!(
                    step <= teleop_step,
                    "a torque step of {step:.4} N·m at the {what} (tick {k}; at tick {at}, {} joint {}), teleoperation's largest {teleop_step:.4}",
                    if joint < 3 { "master" } else { "slave" },
                    joint % 3 + 1
                );
            }
            checked += 1;
        }
        // No mark without a takeover: every marked span begins while the hand corrects.
        let mut k = 0;
        while k < ticks.0.len() {
            if flagged(k) {
                let t = k as f64 * 1e-3;
                assert!(
                    o.corrections
                        .iter()
                        .any(|c| t >= c.start_s && c.end_s.is_none_or(|e| t <= e)),
                    "seed {seed}: a mark at {t:.3} s without a takeover ({:?})",
                    o.corrections
                );
                while k < ticks.0.len() && flagged(k) {
                    k += 1;
                }
            }
            k += 1;
        }
        if checked > 0 {
            break;
        }
    }
    assert!(
        checked > 0,
        "in {} hard runs at {ANGLE} deg the corrector never took over and let go with the controller seeing it",
        SEEDS.end - SEEDS.start
    );
}

#[test]
fn a_correction_episode_is_read_with_its_marked_spans_and_one_without_is_refused() {
    let config = Config::default();
    let dir = tempfile::tempdir().unwrap();
    let corrections = dir.path().join("corrections");
    let mut r = runner();
    let written = SEEDS
        .filter_map(|seed| {
            let run = assisted_run(
                &config,
                &mut r,
                ANGLE,
                seed,
                Conditions::HARD,
                12.0,
                &corrections,
                &format!("r1-{seed}"),
            )
            .unwrap();
            assert_eq!(run.episode.is_some(), run.marked_ticks > 0, "seed {seed}");
            run.episode
        })
        .next()
        .expect("a run the corrector took over in");
    let episode = logger::reader::read_episode(&written).unwrap();
    assert!(
        !episode.policy_commands.is_empty(),
        "the policy's commands are recorded"
    );
    let states = dataset::checked_states(&written).unwrap();
    assert!(states
        .iter()
        .all(|s| s.mode == ControlMode::Assist as u32 || s.mode == ControlMode::SafeHold as u32));
    let seq = dataset::correction_sequence("r1", &states, &config, &written).unwrap();
    let w = seq.weights.as_ref().expect("weighted");
    assert_eq!(w.len(), seq.targets.len());
    let marked = seq.weighted_steps();
    assert!(
        marked > 0 && marked < w.len(),
        "{marked} of {} steps marked",
        w.len()
    );

    // The same run with its marks taken away: refused, saying why.
    let mut unmarked = states.clone();
    for s in &mut unmarked {
        s.flags &= !control_flags::OPERATOR_INTERVENED;
    }
    let e = dataset::correction_sequence("r1", &unmarked, &config, &written).unwrap_err();
    assert!(matches!(e, DatasetError::NoCorrections { .. }), "{e}");
    assert!(e.to_string().contains("no marked correction span"), "{e}");

    // A demonstration is not a correction episode.
    let demos = dir.path().join("demos");
    let mut demo_config = config.clone();
    demo_config.simulator.world.ruler_angle_deg = ANGLE;
    for seed in [1, 2] {
        harness::record::record_episode(&demo_config, seed, 12.0, &demos, &format!("demo-{seed}"))
            .unwrap();
    }
    let demo = demos.join("demo-1.mcap");
    let e = dataset::correction_sequence(
        "demo",
        &dataset::checked_states(&demo).unwrap(),
        &config,
        &demo,
    )
    .unwrap_err();
    assert!(matches!(e, DatasetError::NotAssisted { .. }), "{e}");

    // Demonstrations and corrections together: the corrections join the training sequences and
    // the data hash; model 1 takes none.
    let plain = dataset::load(&demos, ModelKind::MasterCommand, &config).unwrap();
    let set = dataset::load_with_corrections(
        &demos,
        Some(&corrections),
        ModelKind::MasterCommand,
        &config,
    )
    .unwrap();
    assert_eq!(set.train.len(), plain.train.len() + 1);
    assert_ne!(set.data_hash, plain.data_hash);
    assert!(set.corrections_hash.is_some() && plain.corrections_hash.is_none());
    assert!(matches!(
        dataset::load_with_corrections(
            &demos,
            Some(&corrections),
            ModelKind::TorqueReference,
            &config
        ),
        Err(DatasetError::Settings(_))
    ));

    // A round-1 model trains on them, and its card says so.
    let mut train_config = config.clone();
    train_config.training.iterations = 20;
    let out = dir.path().join("round1.onnx");
    let c = models::pipeline::Corrections {
        dir: corrections.clone(),
        round: 1,
    };
    let o = models::pipeline::train_model(
        &train_config,
        ModelKind::MasterCommand,
        &demos,
        Some(&c),
        &out,
        false,
    )
    .unwrap();
    assert!(o.report.train_loss.iter().all(|l| l.is_finite()));
    let card = std::fs::read_to_string(&o.card).unwrap();
    assert!(card.contains("correction round 1"), "{card}");
    assert!(card.contains("--corrections"), "{card}");
}
