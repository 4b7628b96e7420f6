//! One policy step in ONNX Runtime in a hot loop, one intra-op thread, as the inference process
//! runs it: model 1 and model 2 (one LSTM step with the state carried) beside model 3 (a whole
//! window of 20 steps through the transformer, a chunk of 10 commands out). Prints median, p99,
//! p99.9 and max over 20 000 steps after 1 000 to warm up; the step is what bounds the rate a
//! model can run at (100 Hz leaves 10 ms, 1 kHz 1 ms). Run pinned:
//! `taskset -c 1 cargo bench -p bilateral-models --bench policy_step`.
#![allow(missing_docs)]

use models::runtime::OrtPolicy;
use shared::timing::{format_us, Window};
use std::path::Path;
use std::time::Instant;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for file in ["model1.onnx", "model2.onnx", "model3.onnx"] {
        let mut p = OrtPolicy::open(root.join(file), None)
            .unwrap_or_else(|e| panic!("{file}: {e} (bash deploy/fetch-onnxruntime.sh)"));
        let n = p.input_len();
        let x: Vec<f32> = (0..n)
            .map(|i| 0.3 + 0.4 * ((i * 7 % 11) as f32 / 11.0))
            .collect();
        let mut w = Window::new();
        for k in 0..21_000 {
            let t = Instant::now();
            let y = p.step(&x).expect("step");
            std::hint::black_box(y);
            if k >= 1_000 {
                w.record(t.elapsed().as_nanos() as u64);
            }
        }
        println!("{file}: {} inputs a step, {}", n, format_us(&w.stats()));
    }
}
