//! Model 3's exporter and its loading through ONNX Runtime: the stateless graph computes the
//! reference forward pass's chunk (`models::chunked`), passes the ONNX checker, carries layout 2
//! of the metadata, passes the whole contract check, and weights that do not fit their metadata
//! are refused, naming what is wrong.
//!
//! Needs the ONNX Runtime library (`bash deploy/fetch-onnxruntime.sh`) and, for the checker,
//! Python's onnx (`python3 -m pip install onnx==1.17.0`): without them those tests fail saying so.

use std::process::Command;

use models::chunked::ChunkWeights;
use models::onnx::{self, ExportError};
use models::policy::{ChunkShape, PolicyMetadata, Skip, CHUNKED_METADATA_VERSION};
use models::runtime::{self, OrtPolicy};

fn require_ort() {
    if let Err(e) = runtime::find_library(None) {
        panic!("this test needs ONNX Runtime: run `bash deploy/fetch-onnxruntime.sh` from the repository root\n{e}");
    }
}

/// Model 3's metadata for `w`, model 2's signals under the default configuration.
fn meta_for(w: &ChunkWeights) -> PolicyMetadata {
    let config = shared::Config::default();
    let (inputs, outputs) =
        models::dataset::signals_for(models::dataset::ModelKind::MasterCommand, &config);
    PolicyMetadata {
        metadata_version: CHUNKED_METADATA_VERSION,
        model_kind: 3,
        schema_version: shared::SCHEMA_VERSION,
        policy_period_s: 0.01,
        horizon_s: 0.01,
        input_mean_over_period: true,
        inputs: inputs[..w.input_size].to_vec(),
        outputs,
        data_hash: "test".into(),
        hidden_size: w.width,
        num_layers: w.layers.len(),
        chunk: Some(ChunkShape {
            window_steps: w.window,
            chunk_steps: w.chunk,
        }),
    }
}

fn window(w: &ChunkWeights, seed: usize) -> Vec<Vec<f32>> {
    (0..w.window)
        .map(|t| {
            (0..w.input_size)
                .map(|i| (((seed * 31 + t * 7 + i) as f32) * 0.61).sin() * 0.5 + 0.5)
                .collect()
        })
        .collect()
}

/// A model 2-shaped model 3 with the bilateral prior.
fn with_prior(seed: u64) -> ChunkWeights {
    let mut w = ChunkWeights::pseudo_random(9, 9, 10, 8, 16, 4, 2, seed);
    let config = shared::Config::default();
    let (inputs, outputs) =
        models::dataset::signals_for(models::dataset::ModelKind::MasterCommand, &config);
    w.skip = Skip::bilateral_prior(&inputs, &outputs);
    assert!(w.skip.is_some());
    w
}

#[test]
fn onnx_runtime_computes_the_reference_chunk() {
    require_ort();
    let dir = tempfile::tempdir().unwrap();
    let plain = ChunkWeights::pseudo_random(6, 9, 5, 3, 8, 2, 1, 7);
    for (k, w) in [with_prior(1), plain].iter().enumerate() {
        let path = dir.path().join(format!("m{k}.onnx"));
        onnx::write_chunked(&path, w, &meta_for(w)).unwrap();
        let mut p = OrtPolicy::open(&path, None).unwrap();
        p.check_contract().unwrap();
        p.check_compatible(3, shared::SCHEMA_VERSION).unwrap();
        assert_eq!(p.input_len(), w.window * w.input_size);
        p.dry_run().unwrap();
        let mut worst = 0.0f32;
        for seed in 0..5 {
            let x = window(w, seed);
            let reference = w.forward(&x);
            let flat: Vec<f32> = x.concat();
            let y = p.step(&flat).unwrap().to_vec();
            assert_eq!(y.len(), w.chunk * w.output_size);
            for (a, b) in y.iter().zip(reference.concat()) {
                worst = worst.max((a - b).abs());
            }
            // Stateless: the same window gives the same chunk.
            assert_eq!(p.step(&flat).unwrap(), &y[..]);
        }
        println!("model {k}: largest difference from the reference {worst:e}");
        assert!(
            worst < 1e-4,
            "ONNX Runtime differs from the reference by {worst}"
        );
        let short = vec![0.0f32; w.input_size];
        assert!(p.step(&short).is_err(), "one step is not a window");
    }
}

#[test]
fn the_whole_contract_check_passes_and_reads_layout_2() {
    require_ort();
    let dir = tempfile::tempdir().unwrap();
    let w = with_prior(2);
    let path = dir.path().join("m3.onnx");
    let meta = meta_for(&w);
    onnx::write_chunked(&path, &w, &meta).unwrap();
    let check = runtime::check_file(&path, None, shared::SCHEMA_VERSION).unwrap();
    assert!(check.passed(), "{:?}", check.problems);
    assert_eq!(check.metadata.as_ref(), Some(&meta));
    let (inputs, outputs) = check.graph.unwrap();
    assert_eq!(inputs, [("x".to_owned(), "float32 [1, 10, 9]".to_owned())]);
    assert_eq!(outputs, [("y".to_owned(), "float32 [1, 8, 9]".to_owned())]);
    // An LSTM's loader contract is not a model 3's: the inference process serving model 2 refuses it.
    let p = OrtPolicy::open(&path, None).unwrap();
    let e = p.check_compatible(2, shared::SCHEMA_VERSION).unwrap_err();
    assert!(e.to_string().contains('3'), "{e}");
}

#[test]
fn weights_that_do_not_fit_their_metadata_are_refused_naming_what() {
    let w = with_prior(3);
    let good = meta_for(&w);
    type Break = fn(&mut ChunkWeights, &mut PolicyMetadata);
    let broken: [(&str, Break); 6] = [
        ("declares model_kind 2", |_, m| m.model_kind = 2),
        ("window 10 and chunk 8", |_, m| {
            m.chunk = Some(ChunkShape {
                window_steps: 10,
                chunk_steps: 9,
            })
        }),
        ("hidden_size", |_, m| m.hidden_size = 32),
        ("lists 8 input signals", |_, m| {
            m.inputs.pop();
        }),
        ("not a multiple of heads", |w, _| w.heads = 3),
        ("layers[1].w2 has", |w, _| {
            w.layers[1].w2.pop();
        }),
    ];
    for (expect, brk) in broken {
        let (mut w, mut m) = (w.clone(), good.clone());
        brk(&mut w, &mut m);
        let e = onnx::export_chunked(&w, &m).unwrap_err();
        assert!(e.to_string().contains(expect), "{expect}: {e}");
        assert!(!matches!(e, ExportError::Write { .. }));
    }
    assert!(onnx::export_chunked(&w, &good).is_ok());
}

#[test]
fn onnx_checker_accepts_model_3() {
    let dir = tempfile::tempdir().unwrap();
    let w = with_prior(4);
    let path = dir.path().join("m3.onnx");
    onnx::write_chunked(&path, &w, &meta_for(&w)).unwrap();
    let script = "import sys, onnx; m = onnx.load(sys.argv[1]); onnx.checker.check_model(m, full_check=True); \
                  print(m.producer_name, m.opset_import[0].version, m.ir_version, len(m.metadata_props))";
    let out = Command::new("python3")
        .args(["-c", script])
        .arg(&path)
        .output()
        .unwrap_or_else(|e| {
            panic!("this test needs python3 with onnx (`python3 -m pip install onnx==1.17.0`): {e}")
        });
    assert!(
        out.status.success(),
        "onnx.checker rejected model 3 (or python3 lacks onnx: `python3 -m pip install onnx==1.17.0`):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        "bilateral 17 8 1"
    );
}
