//! Training and export end to end: same seed same weights, and the exported model through ONNX
//! Runtime equal to the trainer's own forward pass over a whole held-out demonstration.

use models::dataset::{self, ModelKind};
use models::policy::PolicyMetadata;
use models::runtime::OrtPolicy;
use models::train;
use shared::Config;
use std::path::Path;

fn small_data(dir: &Path) {
    for (angle, seed) in [(0.0, 1), (30.0, 2), (60.0, 3)] {
        let mut c = Config::default();
        c.simulator.world.ruler_angle_deg = angle;
        harness::record::record_episode(&c, seed, 8.0, dir, &format!("demo_{angle}deg_seed{seed}"))
            .unwrap();
    }
}

fn settings(seed: u64) -> Config {
    let mut c = Config::default();
    c.training.iterations = 12;
    c.training.batch = 4;
    c.training.seed = seed;
    c
}

#[test]
fn same_seed_same_weights_and_onnx_runtime_matches_the_trainer() {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let dir = tempfile::tempdir().unwrap();
    small_data(dir.path());
    let config = settings(5);
    let data = dataset::load(dir.path(), ModelKind::MasterCommand, &config).unwrap();
    let (a, report) = train::train(&data, &config.training, |_, _| {}).unwrap();
    let (b, _) = train::train(&data, &config.training, |_, _| {}).unwrap();
    assert_eq!(
        a.weights().unwrap(),
        b.weights().unwrap(),
        "same seed, same weights"
    );
    let (c, _) = train::train(&data, &settings(6).training, |_, _| {}).unwrap();
    assert_ne!(a.weights().unwrap(), c.weights().unwrap());
    assert_eq!(report.train_loss.len(), 12);
    assert_onnx_runtime_matches(dir.path(), &data, &config, &a);

    // Trained in standardised units with input noise: the folded export still matches.
    let mut scaled = config.clone();
    scaled.training.standardize_models = vec![2];
    scaled.training.input_noise = 0.1;
    let (s, _) = train::train(&data, &scaled.training, |_, _| {}).unwrap();
    assert_ne!(s.weights().unwrap(), a.weights().unwrap());
    assert_onnx_runtime_matches(dir.path(), &data, &scaled, &s);
}

/// Exports `net` and runs the whole held-out demonstration through ONNX Runtime step by step.
fn assert_onnx_runtime_matches(
    dir: &Path,
    data: &dataset::Dataset,
    config: &Config,
    a: &train::Net,
) {
    let meta = PolicyMetadata {
        metadata_version: 1,
        model_kind: 2,
        schema_version: shared::SCHEMA_VERSION,
        policy_period_s: data.policy_period_s,
        horizon_s: data.horizon_s,
        input_mean_over_period: config.training.average_over_period,
        inputs: data.inputs.clone(),
        outputs: data.outputs.clone(),
        data_hash: data.data_hash.clone(),
        hidden_size: 100,
        num_layers: 2,
        chunk: None,
    };
    let path = dir.join("m.onnx");
    models::onnx::write(&path, &a.weights().unwrap(), &meta).unwrap();
    let mut ort = OrtPolicy::open(&path, None).unwrap_or_else(|e| panic!("{e}"));
    let trainer = a.predict(&data.validation).unwrap();
    let mut worst = 0.0f32;
    for (x, expected) in data.validation.inputs.iter().zip(&trainer) {
        let y = ort.step(x).unwrap();
        for (p, q) in y.iter().zip(expected) {
            worst = worst.max((p - q).abs());
        }
    }
    assert!(trainer.len() > 100);
    assert!(
        worst <= 1e-5,
        "ONNX Runtime differs from the trainer by {worst:e}"
    );
}
