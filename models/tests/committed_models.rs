//! The committed models (`models/model1.onnx`, `models/model2.onnx`) against the data they were
//! trained on, recorded again (recording in virtual time is byte-for-byte reproducible): the
//! data hash in each model matches, and on the held-out demonstration each predicts better than
//! a constant (the mean of its training targets) and beats the hold-last-value baseline a policy
//! can run: the slave's last observed state held as the master command (master = slave, master
//! torque = -slave torque). For model 1 that command, through the 4-channel law, is a zero
//! torque reference (no position error, forces in balance). Neither model is asked to beat
//! holding the *target's* current value, which the policy never observes; the model cards give
//! that figure too.

use models::dataset::{self, Dataset, ModelKind};
use models::policy::Skip;
use models::runtime::OrtPolicy;
use models::train::mse;
use shared::Config;
use std::path::Path;

/// Length of each demonstration (s): the line and several seconds of holding at its end.
const DEMONSTRATION_S: f64 = 18.0;

fn fifteen_demonstrations(dir: &Path) {
    let mut seed = 1;
    for angle in [0.0, 30.0, 60.0] {
        let mut c = Config::default();
        c.simulator.world.ruler_angle_deg = angle;
        // The committed models were trained on JSON episodes; their data hash covers the
        // files' bytes.
        c.logger.encoding = shared::config::EpisodeEncoding::Json;
        for _ in 0..5 {
            let name = format!("demo_{angle:.0}deg_seed{seed}");
            harness::record::record_episode(&c, seed, DEMONSTRATION_S, dir, &name).unwrap();
            seed += 1;
        }
    }
}

fn constant_mean(set: &Dataset) -> Vec<Vec<f32>> {
    let n = set.outputs.len();
    let mut mean = vec![0.0f64; n];
    let mut count = 0usize;
    for s in &set.train {
        for t in &s.targets {
            for (m, v) in mean.iter_mut().zip(t) {
                *m += f64::from(*v);
            }
            count += 1;
        }
    }
    let mean: Vec<f32> = mean.iter().map(|m| (m / count as f64) as f32).collect();
    vec![mean; set.validation.targets.len()]
}

/// What a policy that only sees the slave can run without learning anything: the slave's last
/// observed state held as the master command, in the model's output units.
fn slave_held(set: &Dataset) -> Vec<Vec<f32>> {
    let v = &set.validation;
    match set.kind {
        ModelKind::MasterCommand => {
            let prior =
                Skip::bilateral_prior(&set.inputs, &set.outputs).expect("model 2 has the prior");
            v.inputs.iter().map(|x| prior.apply(x)).collect()
        }
        ModelKind::TorqueReference => {
            // tau_ref_s = (J/2)(Kp + Kv s)(0) - (Kf/2)(-tau_res_s + tau_res_s) = 0.
            let zero: Vec<f32> = set
                .outputs
                .iter()
                .map(|s| s.normalise(0.0) as f32)
                .collect();
            vec![zero; v.targets.len()]
        }
    }
}

#[test]
fn committed_models_match_their_data_and_beat_the_baselines_they_can_run() {
    let dir = tempfile::tempdir().unwrap();
    fifteen_demonstrations(dir.path());
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (file, kind) in [
        ("model1.onnx", ModelKind::TorqueReference),
        ("model2.onnx", ModelKind::MasterCommand),
    ] {
        let set = dataset::load(dir.path(), kind, &Config::default()).unwrap();
        let mut policy =
            OrtPolicy::open(root.join(file), None).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(policy.metadata().model_kind, kind as u32);
        assert_eq!(
            policy.metadata().data_hash,
            set.data_hash,
            "{file} was trained on other data"
        );
        let v = &set.validation;
        let pred: Vec<Vec<f32>> = v
            .inputs
            .iter()
            .map(|x| policy.step(x).unwrap().to_vec())
            .collect();
        let model = mse(&pred, &v.targets);
        let constant = mse(&constant_mean(&set), &v.targets);
        let held = mse(&slave_held(&set), &v.targets);
        let oracle = mse(&v.current, &v.targets);
        eprintln!(
            "{file} on {}: MSE {model:.4e}; constant {constant:.4e}; slave state held {held:.4e}; \
             target held {oracle:.4e}",
            v.name
        );
        assert!(
            model < constant,
            "{file}: {model:e} is no better than a constant ({constant:e})"
        );
        assert!(
            model < held,
            "{file}: {model:e} does not beat holding the slave's state ({held:e})"
        );
    }
}

/// Model 3 (`models/model3.onnx`) against the same demonstrations at its own period: its data
/// hash matches theirs, and over every window of the held-out demonstration its chunks beat
/// holding the slave's state as the master command for the whole chunk (the prior alone).
#[test]
fn committed_model_3_matches_the_data_and_beats_holding_the_slave() {
    let dir = tempfile::tempdir().unwrap();
    fifteen_demonstrations(dir.path());
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = models::pipeline::chunked_config(&Config::default());
    let set = dataset::load(dir.path(), ModelKind::MasterCommand, &config).unwrap();
    let mut policy = OrtPolicy::open(root.join("model3.onnx"), None).unwrap();
    policy.check_contract().unwrap();
    let meta = policy.metadata().clone();
    assert_eq!(meta.model_kind, 3);
    assert_eq!(
        meta.data_hash, set.data_hash,
        "model3.onnx was trained on other data"
    );
    let shape = meta.chunk.unwrap();
    let (h, k) = (shape.window_steps, shape.chunk_steps);
    let prior = Skip::bilateral_prior(&set.inputs, &set.outputs).unwrap();
    let v = &set.validation;
    let (mut pred, mut held, mut target) = (Vec::new(), Vec::new(), Vec::new());
    for t in h - 1..=v.inputs.len() - k {
        let y = policy
            .step(&v.inputs[t + 1 - h..=t].concat())
            .unwrap()
            .to_vec();
        pred.extend(y.chunks(9).map(<[f32]>::to_vec));
        held.extend(std::iter::repeat_n(prior.apply(&v.inputs[t]), k));
        target.extend(v.targets[t..t + k].iter().cloned());
    }
    let (model, slave) = (mse(&pred, &target), mse(&held, &target));
    eprintln!(
        "model3.onnx on {}: chunk MSE {model:.4e}; slave state held {slave:.4e}",
        v.name
    );
    assert!(
        model < slave,
        "model 3: {model:e} does not beat holding the slave's state ({slave:e})"
    );
}
