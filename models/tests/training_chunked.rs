//! Model 3's training and export end to end: same seed same weights, training lowers the loss,
//! and the exported model through ONNX Runtime gives the trainer's own chunks, window by window,
//! over the held-out demonstration; `train_chunked_model` writes the file, figure and card.

use models::dataset::{self, ModelKind};
use models::runtime::OrtPolicy;
use models::train_chunked;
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

fn settings(iterations: usize) -> Config {
    let mut c = Config::default();
    let k = &mut c.training.chunked;
    k.iterations = iterations;
    k.batch = 8;
    k.width = 16;
    k.heads = 2;
    k.feed_forward = 32;
    models::pipeline::chunked_config(&c)
}

#[test]
fn same_seed_same_weights_the_loss_falls_and_onnx_runtime_gives_the_trainers_chunks() {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let dir = tempfile::tempdir().unwrap();
    small_data(dir.path());
    let config = settings(300);
    let data = dataset::load(dir.path(), ModelKind::MasterCommand, &config).unwrap();
    assert_eq!(data.policy_period_s, 0.01);
    let c = &config.training.chunked;
    let (a, report) = train_chunked::train(&data, c, 5, |_, _| {}).unwrap();
    let (b, _) = train_chunked::train(&data, c, 5, |_, _| {}).unwrap();
    assert_eq!(
        a.weights().unwrap(),
        b.weights().unwrap(),
        "same seed, same weights"
    );
    let (other, _) = train_chunked::train(&data, c, 6, |_, _| {}).unwrap();
    assert_ne!(a.weights().unwrap(), other.weights().unwrap());
    assert_eq!(report.train_loss.len(), 300);
    let first: f32 = report.train_loss[..30].iter().sum::<f32>() / 30.0;
    let last: f32 = report.train_loss[270..].iter().sum::<f32>() / 30.0;
    assert!(
        last < first,
        "training did not lower the loss: {first} -> {last}"
    );
    assert!(report.prior_loss.is_some());

    // The folded plain weights, the trainer and ONNX Runtime agree on every window.
    let out = dir.path().join("m3.onnx");
    let o = models::pipeline::train_chunked_model(&config, dir.path(), &out, false).unwrap();
    assert!(o.figure.exists() && o.card.exists());
    let card = std::fs::read_to_string(&o.card).unwrap();
    assert!(
        card.contains("model 3") && card.contains("chunk of 10 master commands"),
        "{card}"
    );
    let net = {
        let (n, _) = train_chunked::train(&data, c, config.training.seed, |_, _| {}).unwrap();
        n
    };
    let w = net.weights().unwrap();
    let mut p = OrtPolicy::open(&out, None).unwrap();
    p.check_contract().unwrap();
    assert_eq!(p.metadata().chunk.unwrap().window_steps, w.window);
    let v = &data.validation;
    let (mut worst_plain, mut worst_ort) = (0.0f32, 0.0f32);
    for t in (w.window - 1..v.inputs.len()).step_by(7) {
        let window = &v.inputs[t + 1 - w.window..=t];
        let trainer = net.predict(window).unwrap().concat();
        let plain = w.forward(window).concat();
        let ort = p.step(&window.concat()).unwrap().to_vec();
        for ((a, b), c) in trainer.iter().zip(&plain).zip(&ort) {
            worst_plain = worst_plain.max((a - b).abs());
            worst_ort = worst_ort.max((a - c).abs());
        }
    }
    println!(
        "largest difference from the trainer: plain {worst_plain:e}, ONNX Runtime {worst_ort:e}"
    );
    assert!(
        worst_plain < 1e-4 && worst_ort < 1e-4,
        "plain {worst_plain}, ONNX Runtime {worst_ort}"
    );
}
