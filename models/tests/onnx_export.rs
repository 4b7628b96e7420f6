//! The ONNX exporter and the ONNX Runtime loader: exported policies step in ONNX Runtime
//! exactly as the reference forward pass does, pass the ONNX checker, keep their metadata, and
//! every kind of bad file or weights gives its own error.
//!
//! Needs the ONNX Runtime library (`bash deploy/fetch-onnxruntime.sh`) and, for the checker
//! test, Python's onnx (`python3 -m pip install onnx==1.17.0`): without them those tests fail
//! saying so.

use std::path::{Path, PathBuf};
use std::process::Command;

use models::onnx::{self, proto::ModelProto, ExportError};
use models::policy::{PolicyMetadata, PolicyState, PolicyWeights, Signal, METADATA_KEY};
use models::runtime::{self, OrtPolicy, RuntimeError};
use prost::Message;
use rand::{Rng, RngCore, SeedableRng};

/// Fails the test, saying how to fetch it, if the ONNX Runtime library is missing.
fn require_ort() {
    if let Err(e) = runtime::find_library(None) {
        panic!("this test needs ONNX Runtime: run `bash deploy/fetch-onnxruntime.sh` from the repository root\n{e}");
    }
}

fn open(path: &Path) -> Result<OrtPolicy, RuntimeError> {
    require_ort();
    OrtPolicy::open(path, None)
}

fn signals(prefix: &str, n: usize) -> Vec<Signal> {
    (0..n)
        .map(|i| Signal {
            name: format!("{prefix}[{i}]"),
            unit: "rad".into(),
            min: -1.0 - i as f64,
            max: 1.0 + i as f64,
        })
        .collect()
}

/// `n` inputs named after fields of a control state (the runtime reads them by name).
fn inputs(n: usize) -> Vec<Signal> {
    let quantities = ["angle", "velocity", "reaction_torque", "torque_reference"];
    signals("", n)
        .into_iter()
        .enumerate()
        .map(|(i, s)| Signal {
            name: format!("slave.{}[{}]", quantities[(i / 3) % 4], i % 3),
            ..s
        })
        .collect()
}

fn meta_for(w: &PolicyWeights) -> PolicyMetadata {
    PolicyMetadata {
        metadata_version: 1,
        model_kind: if w.output_size == 3 { 1 } else { 2 },
        schema_version: 1,
        policy_period_s: 0.02,
        horizon_s: 0.02,
        input_mean_over_period: true,
        inputs: inputs(w.input_size),
        outputs: signals("out", w.output_size),
        data_hash: "0123abcd".into(),
        hidden_size: w.hidden_size,
        num_layers: w.layers.len(),
        chunk: None,
    }
}

fn write_bytes(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn write_model(dir: &Path, name: &str, model: &ModelProto) -> PathBuf {
    write_bytes(dir, name, &model.encode_to_vec())
}

/// Input number `t` of a varied sequence, mostly inside [0, 1] with excursions.
fn input(t: usize, n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| 0.5 + 0.7 * ((0.05 * t as f32) * (1.0 + 0.3 * i as f32) + i as f32).sin())
        .collect()
}

fn assert_parity(w: &PolicyWeights, steps: usize) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("policy.onnx");
    onnx::write(&path, w, &meta_for(w)).unwrap();
    let mut ort = open(&path).unwrap();
    let mut reference = PolicyState::zeros(w);
    let mut worst = 0.0f32;
    for t in 0..steps {
        let x = input(t, w.input_size);
        let want = reference.step(w, &x);
        let got = ort.step(&x).unwrap().to_vec();
        assert_eq!(got.len(), w.output_size);
        for (o, (g, r)) in got.iter().zip(&want).enumerate() {
            assert!(
                (g - r).abs() <= 1e-5,
                "step {t} output {o}: ONNX Runtime {g}, reference {r}"
            );
            worst = worst.max((g - r).abs());
        }
    }
    let (h, c) = ort.state();
    assert!(
        h.iter()
            .zip(reference.h.concat())
            .all(|(a, b)| (a - b).abs() <= 1e-5),
        "h_out differs"
    );
    assert!(
        c.iter()
            .zip(reference.c.concat())
            .all(|(a, b)| (a - b).abs() <= 1e-5),
        "c_out differs"
    );
    // A reset starts from zero state again.
    ort.reset();
    let mut fresh = PolicyState::zeros(w);
    let x = input(0, w.input_size);
    let want = fresh.step(w, &x);
    let got = ort.step(&x).unwrap();
    assert!(
        got.iter().zip(&want).all(|(g, r)| (g - r).abs() <= 1e-5),
        "after reset {got:?} vs {want:?}"
    );
    println!(
        "{}-{}x{}-{}: max |ONNX Runtime - reference| over {steps} steps = {worst:.2e}",
        w.input_size,
        w.layers.len(),
        w.hidden_size,
        w.output_size
    );
}

#[test]
fn onnx_runtime_matches_reference_model2_shape() {
    assert_parity(&PolicyWeights::pseudo_random(9, 100, 2, 9, 7), 200);
}

#[test]
fn onnx_runtime_matches_reference_model1_shape() {
    assert_parity(&PolicyWeights::pseudo_random(9, 100, 2, 3, 11), 200);
}

#[test]
fn onnx_runtime_matches_reference_other_layer_counts() {
    assert_parity(&PolicyWeights::pseudo_random(4, 16, 1, 2, 3), 50);
    assert_parity(&PolicyWeights::pseudo_random(5, 8, 3, 4, 5), 50);
}

#[test]
fn onnx_checker_accepts_the_model() {
    let import = Command::new("python3")
        .args(["-c", "import onnx; print(onnx.__version__)"])
        .output();
    match import {
        Ok(out) if out.status.success() => println!(
            "python onnx {}",
            String::from_utf8_lossy(&out.stdout).trim()
        ),
        Ok(out) => panic!(
            "this test needs Python's onnx package: run `python3 -m pip install onnx==1.17.0`\n{}",
            String::from_utf8_lossy(&out.stderr)
        ),
        Err(e) => {
            panic!("this test needs python3 with onnx (`python3 -m pip install onnx==1.17.0`): {e}")
        }
    }
    let dir = tempfile::tempdir().unwrap();
    for (k, w) in [
        PolicyWeights::pseudo_random(9, 100, 2, 9, 1),
        PolicyWeights::pseudo_random(9, 100, 2, 3, 2),
        PolicyWeights::pseudo_random(3, 6, 1, 2, 3),
    ]
    .iter()
    .enumerate()
    {
        let path = dir.path().join(format!("m{k}.onnx"));
        onnx::write(&path, w, &meta_for(w)).unwrap();
        let script = "import sys, onnx; m = onnx.load(sys.argv[1]); onnx.checker.check_model(m, full_check=True); \
                      print(m.producer_name, m.opset_import[0].version, m.ir_version, len(m.metadata_props))";
        let out = Command::new("python3")
            .args(["-c", script])
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "onnx.checker rejected {}:\n{}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(
            String::from_utf8_lossy(&out.stdout).trim(),
            "bilateral 17 8 1"
        );
    }
}

#[test]
fn metadata_round_trips() {
    let w = PolicyWeights::pseudo_random(9, 100, 2, 3, 4);
    let meta = meta_for(&w);
    let bytes = onnx::export(&w, &meta).unwrap();
    let model = onnx::read_model(&bytes).unwrap();
    assert_eq!(onnx::policy_metadata(&model).unwrap(), meta);
    assert_eq!(model.producer_name.as_deref(), Some("bilateral"));
    assert_eq!(
        (model.ir_version, model.opset_import[0].version),
        (Some(8), Some(17))
    );
    assert!(model.doc_string.as_deref().unwrap_or("").contains("policy"));
    assert_eq!(model.metadata_props[0].key.as_deref(), Some(METADATA_KEY));
    let dir = tempfile::tempdir().unwrap();
    let path = write_bytes(dir.path(), "m.onnx", &bytes);
    let mut policy = open(&path).unwrap();
    assert_eq!(policy.metadata(), &meta);
    policy.dry_run().unwrap();
    policy.check_compatible(1, 1).unwrap();
    assert!(runtime::library_path().is_some());
    fn assert_send<T: Send>(_: &T) {}
    assert_send(&policy); // loaded on a background thread and swapped in
}

/// The model of `w` carrying `meta` instead of its own metadata.
fn with_metadata(w: &PolicyWeights, meta: &PolicyMetadata) -> ModelProto {
    let mut model = onnx::build_model(w, &meta_for(w)).unwrap();
    model.metadata_props[0].value = Some(serde_json::to_string(meta).unwrap());
    model
}

#[test]
fn each_bad_file_gives_its_own_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let w = PolicyWeights::pseudo_random(9, 20, 2, 3, 9);
    let good = onnx::export(&w, &meta_for(&w)).unwrap();

    let err = open(&d.join("nowhere.onnx")).unwrap_err();
    assert!(matches!(err, RuntimeError::FileNotFound(_)), "{err}");
    let err = open(d).unwrap_err();
    assert!(matches!(err, RuntimeError::IsDirectory(_)), "{err}");

    let mut random = vec![0u8; 4096];
    rand_chacha::ChaCha8Rng::seed_from_u64(1).fill_bytes(&mut random);
    for (name, bytes) in [
        ("random.onnx", &random[..]),
        ("empty.onnx", &[][..]),
        ("text.onnx", &b"not a model\n"[..]),
    ] {
        let err = open(&write_bytes(d, name, bytes)).unwrap_err();
        assert!(matches!(err, RuntimeError::NotOnnx { .. }), "{name}: {err}");
    }
    for cut in [good.len() / 2, 40, good.len() - 3] {
        let err = open(&write_bytes(d, "cut.onnx", &good[..cut])).unwrap_err();
        assert!(
            matches!(err, RuntimeError::Truncated { .. }),
            "cut at {cut}: {err}"
        );
        println!("{err}");
    }

    let mut no_meta = onnx::build_model(&w, &meta_for(&w)).unwrap();
    no_meta.metadata_props.clear();
    let err = open(&write_model(d, "nometa.onnx", &no_meta)).unwrap_err();
    assert!(matches!(err, RuntimeError::MissingMetadata { .. }), "{err}");
    let mut bad_meta = onnx::build_model(&w, &meta_for(&w)).unwrap();
    bad_meta.metadata_props[0].value = Some("{\"model_kind\": 1".into());
    let err = open(&write_model(d, "badmeta.onnx", &bad_meta)).unwrap_err();
    assert!(matches!(err, RuntimeError::InvalidMetadata { .. }), "{err}");

    // An input that names no field of a control state.
    let mut m = meta_for(&w);
    m.inputs[4].name = "slave.acceleration[1]".into();
    let err = open(&write_model(
        d,
        "unknown-input.onnx",
        &with_metadata(&w, &m),
    ))
    .unwrap_err();
    assert!(
        matches!(&err, RuntimeError::UnknownInput { source, .. } if source.name == "slave.acceleration[1]"),
        "{err}"
    );
    // The graph takes 8 inputs, the metadata lists 9.
    let w8 = PolicyWeights::pseudo_random(8, 20, 2, 3, 9);
    let err = open(&write_model(
        d,
        "in.onnx",
        &with_metadata(&w8, &meta_for(&w)),
    ))
    .unwrap_err();
    assert!(
        matches!(&err, RuntimeError::WrongInputShape { name, .. } if name == "x"),
        "{err}"
    );
    println!("{err}");
    // The metadata's hidden size differs from the graph's.
    let mut m = meta_for(&w);
    m.hidden_size = 21;
    let err = open(&write_model(d, "hidden.onnx", &with_metadata(&w, &m))).unwrap_err();
    assert!(
        matches!(&err, RuntimeError::WrongInputShape { name, .. } if name == "initial_h"),
        "{err}"
    );
    // The graph gives 4 outputs, the metadata lists 3.
    let w4 = PolicyWeights::pseudo_random(9, 20, 2, 4, 9);
    let err = open(&write_model(
        d,
        "out.onnx",
        &with_metadata(&w4, &meta_for(&w)),
    ))
    .unwrap_err();
    assert!(
        matches!(&err, RuntimeError::WrongOutputShape { name, .. } if name == "y"),
        "{err}"
    );
    println!("{err}");
    // A declared input dimension left symbolic.
    let mut symbolic = onnx::build_model(&w, &meta_for(&w)).unwrap();
    set_first_dim_symbolic(&mut symbolic);
    let err = open(&write_model(d, "symbolic.onnx", &symbolic)).unwrap_err();
    assert!(
        matches!(&err, RuntimeError::WrongInputShape { name, .. } if name == "x"),
        "{err}"
    );
    // The input renamed.
    let mut renamed = onnx::build_model(&w, &meta_for(&w)).unwrap();
    rename_value(&mut renamed, "x", "obs");
    let err = open(&write_model(d, "renamed.onnx", &renamed)).unwrap_err();
    assert!(matches!(err, RuntimeError::WrongInputNames { .. }), "{err}");
    let mut renamed = onnx::build_model(&w, &meta_for(&w)).unwrap();
    rename_value(&mut renamed, "y", "action");
    let err = open(&write_model(d, "renamed_out.onnx", &renamed)).unwrap_err();
    assert!(
        matches!(err, RuntimeError::WrongOutputNames { .. }),
        "{err}"
    );
}

fn set_first_dim_symbolic(model: &mut ModelProto) {
    use models::onnx::proto::{tensor_shape_proto::dimension::Value, type_proto};
    let input = &mut model.graph.as_mut().unwrap().input[0];
    let Some(type_proto::Value::TensorType(t)) = input.r#type.as_mut().unwrap().value.as_mut()
    else {
        panic!("not a tensor")
    };
    t.shape.as_mut().unwrap().dim[0].value = Some(Value::DimParam("batch".into()));
}

fn rename_value(model: &mut ModelProto, from: &str, to: &str) {
    let g = model.graph.as_mut().unwrap();
    for v in g.input.iter_mut().chain(g.output.iter_mut()) {
        if v.name.as_deref() == Some(from) {
            v.name = Some(to.into());
        }
    }
    for n in &mut g.node {
        for s in n.input.iter_mut().chain(n.output.iter_mut()) {
            if s == from {
                *s = to.into();
            }
        }
    }
}

#[test]
fn running_checks_outputs_inputs_and_kind() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = PolicyWeights::pseudo_random(9, 20, 2, 3, 9);
    let path = dir.path().join("m.onnx");
    onnx::write(&path, &w, &meta_for(&w)).unwrap();
    let mut p = open(&path).unwrap();
    let err = p.step(&[0.0; 8]).unwrap_err();
    assert!(
        matches!(
            err,
            RuntimeError::InputLength {
                expected: 9,
                found: 8,
                ..
            }
        ),
        "{err}"
    );
    let err = p.check_compatible(2, 1).unwrap_err();
    assert!(
        matches!(
            err,
            RuntimeError::WrongKind {
                expected: 2,
                found: 1,
                ..
            }
        ),
        "{err}"
    );
    let err = p.check_compatible(1, 2).unwrap_err();
    assert!(
        matches!(
            err,
            RuntimeError::WrongSchemaVersion {
                expected: 2,
                found: 1,
                ..
            }
        ),
        "{err}"
    );

    w.linear_b[1] = f32::NAN;
    let nan = dir.path().join("nan.onnx");
    onnx::write(&nan, &w, &meta_for(&w)).unwrap();
    let err = open(&nan).unwrap().dry_run().unwrap_err();
    assert!(
        matches!(
            err,
            RuntimeError::NonFinite {
                output: "y",
                index: 1,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn missing_library_names_the_places_and_the_fetch_script() {
    let err = runtime::find_library(Some(Path::new("/nonexistent/libonnxruntime.so.1.31.1")))
        .unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, RuntimeError::LibraryNotFound { .. }));
    assert!(
        text.contains("/nonexistent/libonnxruntime.so.1.31.1")
            && text.contains("deploy/fetch-onnxruntime.sh"),
        "{text}"
    );
    assert!(runtime::fetched_library_candidates()
        .iter()
        .all(|p| p.ends_with("target/onnxruntime/libonnxruntime.so.1.31.1")));
}

#[test]
fn exporter_refuses_inconsistent_weights() {
    let w = PolicyWeights::pseudo_random(9, 10, 2, 3, 1);
    let meta = meta_for(&w);
    let refuse = |w: &PolicyWeights, m: &PolicyMetadata| onnx::export(w, m).unwrap_err();

    let mut m = meta.clone();
    m.num_layers = 3;
    assert!(matches!(
        refuse(&w, &m),
        ExportError::LayerCount {
            weights: 2,
            meta: 3
        }
    ));
    let mut m = meta.clone();
    m.hidden_size = 11;
    assert!(matches!(
        refuse(&w, &m),
        ExportError::HiddenSize {
            weights: 10,
            meta: 11
        }
    ));
    let mut m = meta.clone();
    m.inputs.pop();
    assert!(matches!(
        refuse(&w, &m),
        ExportError::InputCount {
            weights: 9,
            meta: 8
        }
    ));
    let mut m = meta.clone();
    m.outputs.push(m.outputs[0].clone());
    assert!(matches!(
        refuse(&w, &m),
        ExportError::OutputCount {
            weights: 3,
            meta: 4
        }
    ));

    let mut bad = w.clone();
    bad.layers[1].w_ih.pop();
    let err = refuse(&bad, &meta);
    assert!(
        matches!(&err, ExportError::Length { what, expected: 400, found: 399 } if what == "layers[1].w_ih"),
        "{err}"
    );
    assert!(err.to_string().contains("layers[1].w_ih"), "{err}");
    let mut bad = w.clone();
    bad.layers[0].b_hh.push(0.0);
    assert!(
        matches!(refuse(&bad, &meta), ExportError::Length { what, .. } if what == "layers[0].b_hh")
    );
    let mut bad = w.clone();
    bad.linear_w.truncate(5);
    assert!(matches!(refuse(&bad, &meta), ExportError::Length { what, .. } if what == "linear_w"));
    let mut bad = w.clone();
    bad.linear_b.clear();
    assert!(matches!(refuse(&bad, &meta), ExportError::Length { what, .. } if what == "linear_b"));
    let mut bad = w.clone();
    bad.input_size = 8;
    let mut m = meta.clone();
    m.inputs.pop();
    assert!(
        matches!(refuse(&bad, &m), ExportError::Length { what, .. } if what == "layers[0].w_ih")
    );
    let mut bad = w.clone();
    bad.layers.clear();
    let mut m = meta.clone();
    m.num_layers = 0;
    assert!(matches!(refuse(&bad, &m), ExportError::Empty { .. }));

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let mut noisy = w.clone();
    noisy.layers[0].w_hh[rng.gen_range(0..400)] += 1.0;
    assert!(
        onnx::export(&noisy, &meta).is_ok(),
        "consistent weights are accepted"
    );
}
