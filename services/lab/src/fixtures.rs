//! Model files that must be refused, one per way a model can be wrong, built from a good model
//! (its metadata and sizes): for the tests of run-time model swaps and for trying
//! `bilateral model load` by hand. Also [`variant`], a copy of a good model whose file (and so
//! identity) differs while it computes exactly the same, and [`at_period`], one stepped at
//! another rate.

use models::onnx::{self, proto::ModelProto};
use models::policy::{PolicyMetadata, PolicyWeights, Signal, METADATA_KEY};
use prost::Message;
use std::path::{Path, PathBuf};

/// One bad model file and a phrase its refusal must contain (in the reason itself: the phrase
/// is not part of the file's path, which the reason also names).
#[derive(Debug, Clone)]
pub struct BadModel {
    /// What is wrong, in a few words.
    pub case: &'static str,
    /// The file (or a path where none is, or a directory).
    pub path: PathBuf,
    /// A phrase the error message contains besides the path.
    pub expect: &'static str,
}

/// Why the fixtures could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FixtureError {
    /// The good model is unreadable.
    #[error("cannot use {0} as the good model: {1}")]
    Good(PathBuf, String),
    /// Writing failed.
    #[error("cannot write fixtures: {0}")]
    Write(#[from] std::io::Error),
    /// Export failed.
    #[error(transparent)]
    Export(#[from] onnx::ExportError),
}

fn good_parts(good: &Path) -> Result<(Vec<u8>, ModelProto, PolicyMetadata), FixtureError> {
    let bad = |e: String| FixtureError::Good(good.to_path_buf(), e);
    let bytes = std::fs::read(good).map_err(|e| bad(e.to_string()))?;
    let model = onnx::read_model(&bytes).map_err(|e| bad(e.to_string()))?;
    let meta = onnx::policy_metadata(&model).map_err(|e| bad(e.to_string()))?;
    Ok((bytes, model, meta))
}

/// Renames the graph value `from` (an input or output, and every node's use of it) to `to`.
fn rename_value(model: &mut ModelProto, from: &str, to: &str) {
    let Some(g) = model.graph.as_mut() else {
        return;
    };
    let swap = |name: &mut String| {
        if name == from {
            *name = to.to_owned();
        }
    };
    for v in g.input.iter_mut().chain(g.output.iter_mut()) {
        if let Some(n) = v.name.as_mut() {
            swap(n);
        }
    }
    for node in &mut g.node {
        node.input
            .iter_mut()
            .chain(node.output.iter_mut())
            .for_each(swap);
    }
}

/// `weights` exported with `meta` written over the consistent metadata the exporter insists on.
fn with_metadata(weights: &PolicyWeights, meta: &PolicyMetadata) -> Result<Vec<u8>, FixtureError> {
    let mut consistent = meta.clone();
    consistent.inputs.truncate(weights.input_size);
    while consistent.inputs.len() < weights.input_size {
        consistent.inputs.push(consistent.inputs[0].clone());
    }
    consistent.outputs.truncate(weights.output_size);
    while consistent.outputs.len() < weights.output_size {
        consistent.outputs.push(consistent.outputs[0].clone());
    }
    let mut model = onnx::build_model(weights, &consistent)?;
    model.metadata_props[0].value = Some(serde_json::to_string(meta).expect("metadata serialises"));
    Ok(model.encode_to_vec())
}

/// Writes a copy of `good` to `out` with its metadata's `data_hash` changed: another file and
/// identity, the same network.
pub fn variant(good: &Path, out: &Path) -> Result<(), FixtureError> {
    let (_, mut model, mut meta) = good_parts(good)?;
    meta.data_hash = format!("variant of {}", meta.data_hash);
    for p in &mut model.metadata_props {
        if p.key.as_deref() == Some(METADATA_KEY) {
            p.value = Some(serde_json::to_string(&meta).expect("metadata serialises"));
        }
    }
    std::fs::write(out, model.encode_to_vec())?;
    Ok(())
}

/// Writes a copy of `good` to `out` that declares `period_s` as its policy period (and its
/// horizon scaled alike): the same network, stepped at another rate. For timing the step at
/// rates the model was not trained for (`bilateral bench inference --period`); what the arm
/// does with it is not what the model learnt.
pub fn at_period(good: &Path, out: &Path, period_s: f64) -> Result<(), FixtureError> {
    let (_, mut model, mut meta) = good_parts(good)?;
    meta.horizon_s *= period_s / meta.policy_period_s;
    meta.policy_period_s = period_s;
    meta.data_hash = format!("{} at {period_s} s", meta.data_hash);
    for p in &mut model.metadata_props {
        if p.key.as_deref() == Some(METADATA_KEY) {
            p.value = Some(serde_json::to_string(&meta).expect("metadata serialises"));
        }
    }
    std::fs::write(out, model.encode_to_vec())?;
    Ok(())
}

/// Writes the bad models for a process serving `good`'s kind into `dir`.
pub fn bad_models(good: &Path, dir: &Path) -> Result<Vec<BadModel>, FixtureError> {
    let (bytes, model, meta) = good_parts(good)?;
    let (n_in, n_out) = (meta.inputs.len(), meta.outputs.len());
    let (hidden, layers) = (meta.hidden_size, meta.num_layers);
    let mut out = Vec::new();
    let mut put = |case, name: &str, content: &[u8], expect| -> Result<(), FixtureError> {
        let path = dir.join(name);
        std::fs::write(&path, content)?;
        out.push(BadModel { case, path, expect });
        Ok(())
    };
    put(
        "not ONNX",
        "not-onnx.onnx",
        b"this is a text file\n",
        "not an ONNX model",
    )?;
    put(
        "truncated file",
        "truncated.onnx",
        &bytes[..bytes.len() / 2],
        "truncated ONNX model",
    )?;
    let w = PolicyWeights::pseudo_random(n_in - 1, hidden, layers, n_out, 1);
    put(
        "wrong input shape",
        "input-shape.onnx",
        &with_metadata(&w, &meta)?,
        "input 'x' is",
    )?;
    let w = PolicyWeights::pseudo_random(n_in, hidden, layers, n_out + 1, 1);
    put(
        "wrong output shape",
        "output-shape.onnx",
        &with_metadata(&w, &meta)?,
        "output 'y' is",
    )?;
    let mut renamed = model.clone();
    rename_value(&mut renamed, models::policy::names::X, "obs");
    put(
        "wrong input name",
        "input-name.onnx",
        &renamed.encode_to_vec(),
        "graph inputs are",
    )?;
    let mut m = meta.clone();
    m.inputs[0].unit = "deg".into();
    m.inputs[0].min = m.inputs[0].min.to_degrees();
    m.inputs[0].max = m.inputs[0].max.to_degrees();
    let w = PolicyWeights::pseudo_random(n_in, hidden, layers, n_out, 8);
    put(
        "wrong unit",
        "unit.onnx",
        &with_metadata(&w, &m)?,
        "is in 'deg', but the runtime's value is in 'rad'",
    )?;
    let mut no_meta = model.clone();
    no_meta.metadata_props.clear();
    put(
        "missing metadata",
        "no-metadata.onnx",
        &no_meta.encode_to_vec(),
        "no metadata_props entry",
    )?;
    let other_kind = if meta.model_kind == 1 { 2 } else { 1 };
    let mut m = meta.clone();
    m.model_kind = other_kind;
    m.outputs = models::policy::kind_outputs(other_kind)
        .expect("kinds 1 and 2 have outputs")
        .into_iter()
        .map(|name| Signal {
            unit: onnx_policy::metadata::unit_of(&name)
                .expect("a kind's outputs are fields")
                .into(),
            name,
            min: -0.5,
            max: 0.5,
        })
        .collect();
    let other_out = m.outputs.len();
    let w = PolicyWeights::pseudo_random(n_in, hidden, layers, other_out, 2);
    put(
        "wrong kind for the mode",
        "wrong-kind.onnx",
        &with_metadata(&w, &m)?,
        if other_kind == 1 {
            "model_kind is 1, expected 2"
        } else {
            "model_kind is 2, expected 1"
        },
    )?;
    let mut m = meta.clone();
    m.schema_version += 98;
    let w = PolicyWeights::pseudo_random(n_in, hidden, layers, n_out, 3);
    put(
        "wrong schema version",
        "schema.onnx",
        &with_metadata(&w, &m)?,
        "trained on schema_version",
    )?;
    let mut w = PolicyWeights::pseudo_random(n_in, hidden, layers, n_out, 4);
    w.linear_b[0] = f32::NAN;
    put(
        "outputs NaN",
        "nan.onnx",
        &with_metadata(&w, &meta)?,
        "is NaN (not finite)",
    )?;
    out.push(BadModel {
        case: "file does not exist",
        path: dir.join("missing.onnx"),
        expect: "does not exist",
    });
    let sub = dir.join("a-directory.onnx");
    std::fs::create_dir_all(&sub)?;
    out.push(BadModel {
        case: "a directory",
        path: sub,
        expect: "is a directory, not an ONNX file",
    });
    Ok(out)
}

/// Writes to `out` a model of `good`'s kind, inputs, outputs and period with `layers` LSTM
/// layers of `hidden` units: valid, finite, and as slow as the caller wants (a policy far too
/// heavy for its period; each step reads all its weights, about 16·hidden² bytes per layer).
/// Its outputs are small but meaningless.
pub fn heavy(good: &Path, out: &Path, hidden: usize, layers: usize) -> Result<(), FixtureError> {
    let (_, _, mut meta) = good_parts(good)?;
    let mut w =
        PolicyWeights::pseudo_random(meta.inputs.len(), hidden, layers, meta.outputs.len(), 5);
    for v in &mut w.linear_w {
        *v *= 1e-3;
    }
    meta.hidden_size = hidden;
    meta.num_layers = layers;
    meta.data_hash = "heavy fixture".into();
    onnx::write(out, &w, &meta)?;
    Ok(())
}

/// Writes to `out` a model 2 (of `good`'s inputs, outputs and period) that ignores its input
/// and always commands the master angle `angle` (rad) at rest with no force: a policy that
/// drives the arm out of the workspace on purpose, for the tests of the safety envelope.
pub fn runaway(good: &Path, out: &Path, angle: [f64; 3]) -> Result<(), FixtureError> {
    let (_, _, mut meta) = good_parts(good)?;
    if meta.model_kind != 2 || meta.outputs.len() != 9 {
        return Err(FixtureError::Good(
            good.to_path_buf(),
            "the runaway fixture is built from a model 2 (9 outputs)".into(),
        ));
    }
    let mut w = PolicyWeights::pseudo_random(meta.inputs.len(), 4, 1, 9, 6);
    for layer in &mut w.layers {
        for v in layer
            .w_ih
            .iter_mut()
            .chain(&mut layer.w_hh)
            .chain(&mut layer.b_ih)
            .chain(&mut layer.b_hh)
        {
            *v = 0.0;
        }
    }
    w.linear_w.fill(0.0);
    for (o, signal) in meta.outputs.iter().enumerate() {
        let value = if o < 3 { angle[o] } else { 0.0 };
        w.linear_b[o] = signal.normalise(value) as f32;
    }
    meta.hidden_size = 4;
    meta.num_layers = 1;
    meta.data_hash = format!("runaway fixture to {angle:?}");
    onnx::write(out, &w, &meta)?;
    Ok(())
}
