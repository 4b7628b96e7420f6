//! Assisted autonomy through the real processes (logger, control in assist mode, inference on
//! the committed model 2, the simulated device with the virtual corrector at the master): the
//! policy drives, the corrector goes along, takes over when the pencil runs past the line it
//! means to draw (a line shorter than model 2's, so that it must), and lets go; control marks
//! the takeover from the master's reaction force alone, never without one; while the corrector
//! goes along, the force control reads at the master is the hand's (action and reaction, against
//! the simulator's truth), and small.

mod support;

use rig::process::Service;
use shared::frames::{control_flags, service_id, ControlMode};
use std::path::Path;
use std::time::Duration;
use support::{wait_for_file, Bench};

const LINKS: [f64; 2] = [0.13335, 0.13335];

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn the_corrector_takes_over_and_lets_go_and_control_marks_only_that() {
    let _one = support::exclusive();
    let e = support::until_judged("assist through the processes", |_| {
        // The corrector means to draw 20 mm: model 2 draws on, and the corrector stops it.
        let mut bench = Bench::pinned_with("assist", "[operator]\nline_length_m = [0.02, 0.02]\n");
        let witnesses = support::pinned_witnesses(60.0);
        let out = bench.episodes().display().to_string();
        bench.start(
            Service::Logger,
            &["--out", &out, "--episode", "assist", "--ticks", "12000"],
        );
        bench.start(Service::Control, &["--mode", "assist"]);
        let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/model2.onnx");
        bench.start(
            Service::Inference,
            &["--model", &model.display().to_string()],
        );
        bench.wait_ready(&[
            service_id::CONTROL,
            service_id::INFERENCE,
            service_id::LOGGER,
        ]);
        bench.start(
            Service::Device,
            &["--corrector", "--angle", "30", "--seed", "1"],
        );
        bench.wait_ready(&[service_id::DEVICE]);
        let path = bench.episodes().join("assist.mcap");
        assert!(
            wait_for_file(&path, Duration::from_secs(60)),
            "no episode\n{}",
            bench.log_text()
        );
        let e = logger::reader::read_episode(&path).unwrap();
        assert!(e.truncated.is_none(), "{:?}", e.truncated);
        let (device_cpu, control_cpu) = witnesses.finish();
        // A host stall's hole and its aftermath are not what the marks are judged on.
        support::judged_whole(&e, &[device_cpu, control_cpu]).then_some(e)
    });
    let states = &e.control_states;
    let truths = &e.sim_truth;
    assert!(states.len() >= 11_000 && truths.len() >= 11_000);
    assert!(
        states
            .iter()
            .skip(100)
            .all(|s| s.mode == ControlMode::Assist as u32),
        "assist throughout (no safety stop)"
    );
    // The simulator's truth (the hand's true force at the stylus) by device tick.
    let truth_of: std::collections::HashMap<u64, &shared::frames::SimTruth> =
        truths.iter().map(|t| (t.header.seq, t)).collect();
    let marked =
        |s: &shared::frames::ControlState| s.flags & control_flags::OPERATOR_INTERVENED != 0;
    let spans: Vec<(usize, usize)> = {
        let mut v = Vec::new();
        let mut k = 0;
        while k < states.len() {
            if marked(&states[k]) {
                let from = k;
                while k < states.len() && marked(&states[k]) {
                    k += 1;
                }
                v.push((from, k));
            }
            k += 1;
        }
        v
    };
    println!("marked spans (ticks): {spans:?}");
    assert!(!spans.is_empty(), "the takeover was not marked");
    for &(from, to) in &spans {
        // Each mark begins after the hand pushed: its true force above the threshold within the
        // 300 ms before.
        let pushed = states[from.saturating_sub(300)..=from]
            .iter()
            .filter_map(|s| truth_of.get(&s.sample_seq))
            .fold(0.0f64, |a, t| a.max(norm(t.operator_force)));
        assert!(
            pushed > shared::config::AssistConfig::default().intervene_force_n,
            "a mark at tick {from} with the hand's force at most {pushed:.2} N before it"
        );
        println!(
            "mark {:.3}-{:.3} s, the hand's force up to {pushed:.2} N before it",
            from as f64 * 1e-3,
            to as f64 * 1e-3
        );
    }
    // The first mark ends: the corrector let go and the policy took over again.
    let (_, first_end) = spans[0];
    assert!(
        first_end + 500 < states.len(),
        "the first mark lasted to the end of the run"
    );
    // While it goes along (before the first mark, once the policy holds the master), the hand
    // is light and the master's reaction control reads is the hand's, action for reaction.
    let follow = &states[1000..spans[0].0.saturating_sub(300)];
    assert!(follow.len() > 1000, "{} ticks of going along", follow.len());
    let (mut err2, mut n, mut heaviest) = (0.0, 0usize, 0.0f64);
    for s in follow {
        let Some(t) = truth_of.get(&s.sample_seq) else {
            continue;
        };
        let read = shared::kinematics::tip_force(LINKS, &s.master.angle, &s.master.reaction_torque);
        let Some(read) = read else { continue };
        // The reaction is what the master exerts on the hand: minus the hand's force.
        let d = [
            read[0] + t.operator_force[0],
            read[1] + t.operator_force[1],
            read[2] + t.operator_force[2],
        ];
        err2 += norm(d).powi(2);
        n += 1;
        heaviest = heaviest.max(norm(t.operator_force));
    }
    let rms = (err2 / n.max(1) as f64).sqrt();
    println!("going along: the hand's force at most {heaviest:.2} N; reaction read vs the hand's, RMS {rms:.3} N over {n} ticks");
    assert!(
        heaviest < shared::config::AssistConfig::default().intervene_force_n,
        "the going-along hand pushed {heaviest:.2} N"
    );
    assert!(
        rms < 0.1,
        "the master's reaction differs from the hand's by {rms:.3} N RMS"
    );
}
