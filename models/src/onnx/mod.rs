//! Writing a policy as an ONNX model (opset 17, IR version 8) that ONNX Runtime steps one
//! sample at a time with the LSTM state fed back; the protobuf messages and the reader are
//! `onnx_policy::onnx`'s, re-exported here.
//!
//! The graph (its node layout is described in `graph.rs`) has inputs `x` [1, 1, inputs],
//! `initial_h` and `initial_c` [layers, 1, hidden] and outputs `y` [1, outputs], `h_out` and
//! `c_out` [layers, 1, hidden] (names in [`crate::policy::names`]). The [`PolicyMetadata`] is
//! stored as JSON in `metadata_props` under [`METADATA_KEY`].

mod chunk_graph;
mod graph;

use std::path::{Path, PathBuf};

use prost::Message;

pub use onnx_policy::onnx::{policy_metadata, proto, read_model, MetadataError, ReadError};

use crate::chunked::ChunkWeights;
use crate::policy::{PolicyMetadata, PolicyWeights, METADATA_KEY};

/// ONNX operator set the graph is written for.
pub const OPSET: i64 = 17;
/// ONNX IR version of the written model.
pub const IR_VERSION: i64 = 8;
/// `producer_name` of the written model.
pub const PRODUCER: &str = "bilateral";

/// Why weights could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The weights have a different number of LSTM layers than the metadata declares.
    #[error(
        "the weights have {weights} LSTM layers but the metadata declares num_layers = {meta}"
    )]
    LayerCount {
        /// Layers in the weights.
        weights: usize,
        /// `meta.num_layers`.
        meta: usize,
    },
    /// The weights' hidden size differs from the metadata's.
    #[error(
        "the weights have hidden_size {weights} but the metadata declares hidden_size = {meta}"
    )]
    HiddenSize {
        /// `weights.hidden_size`.
        weights: usize,
        /// `meta.hidden_size`.
        meta: usize,
    },
    /// The weights' input size differs from the number of input signals in the metadata.
    #[error("the weights take {weights} inputs but the metadata lists {meta} input signals")]
    InputCount {
        /// `weights.input_size`.
        weights: usize,
        /// `meta.inputs.len()`.
        meta: usize,
    },
    /// The weights' output size differs from the number of output signals in the metadata.
    #[error("the weights give {weights} outputs but the metadata lists {meta} output signals")]
    OutputCount {
        /// `weights.output_size`.
        weights: usize,
        /// `meta.outputs.len()`.
        meta: usize,
    },
    /// A size that must be positive is zero.
    #[error("{what} is 0; a policy needs at least one")]
    Empty {
        /// Which size.
        what: &'static str,
    },
    /// A weight vector does not have the length its declared sizes imply.
    #[error("{what} has {found} values, expected {expected} for the declared sizes")]
    Length {
        /// Which vector, e.g. `layers[1].w_hh`.
        what: String,
        /// Length implied by the sizes.
        expected: usize,
        /// Actual length.
        found: usize,
    },
    /// Model 3's weights do not fit themselves or the metadata.
    #[error("{0}")]
    Chunked(String),
    /// The metadata could not be serialised.
    #[error("serialising the policy metadata: {0}")]
    Metadata(#[from] serde_json::Error),
    /// The file could not be written.
    #[error("writing {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Checks that `weights` are consistent in themselves and with `meta`.
pub fn check(weights: &PolicyWeights, meta: &PolicyMetadata) -> Result<(), ExportError> {
    let w = weights;
    let (n_in, h, n_out) = (w.input_size, w.hidden_size, w.output_size);
    for (what, n) in [
        ("input_size", n_in),
        ("hidden_size", h),
        ("output_size", n_out),
        ("the number of LSTM layers", w.layers.len()),
    ] {
        if n == 0 {
            return Err(ExportError::Empty { what });
        }
    }
    if w.layers.len() != meta.num_layers {
        return Err(ExportError::LayerCount {
            weights: w.layers.len(),
            meta: meta.num_layers,
        });
    }
    if h != meta.hidden_size {
        return Err(ExportError::HiddenSize {
            weights: h,
            meta: meta.hidden_size,
        });
    }
    if n_in != meta.inputs.len() {
        return Err(ExportError::InputCount {
            weights: n_in,
            meta: meta.inputs.len(),
        });
    }
    if n_out != meta.outputs.len() {
        return Err(ExportError::OutputCount {
            weights: n_out,
            meta: meta.outputs.len(),
        });
    }
    let len = |what: String, v: &[f32], expected: usize| {
        if v.len() == expected {
            Ok(())
        } else {
            Err(ExportError::Length {
                what,
                expected,
                found: v.len(),
            })
        }
    };
    for (k, l) in w.layers.iter().enumerate() {
        let k_in = if k == 0 { n_in } else { h };
        len(format!("layers[{k}].w_ih"), &l.w_ih, 4 * h * k_in)?;
        len(format!("layers[{k}].w_hh"), &l.w_hh, 4 * h * h)?;
        len(format!("layers[{k}].b_ih"), &l.b_ih, 4 * h)?;
        len(format!("layers[{k}].b_hh"), &l.b_hh, 4 * h)?;
    }
    len("linear_w".into(), &w.linear_w, n_out * h)?;
    len("linear_b".into(), &w.linear_b, n_out)?;
    if let Some(skip) = &w.skip {
        len("skip.weight".into(), &skip.weight, n_out * n_in)?;
        len("skip.bias".into(), &skip.bias, n_out)?;
    }
    Ok(())
}

/// The ONNX model of `weights` with `meta` in its metadata, as a protobuf message (tests and
/// tools may alter it before encoding; [`export`] encodes it as it is).
pub fn build_model(
    weights: &PolicyWeights,
    meta: &PolicyMetadata,
) -> Result<proto::ModelProto, ExportError> {
    check(weights, meta)?;
    let json = serde_json::to_string(meta)?;
    Ok(proto::ModelProto {
        ir_version: Some(IR_VERSION),
        opset_import: vec![proto::OperatorSetIdProto { domain: Some(String::new()), version: Some(OPSET) }],
        producer_name: Some(PRODUCER.to_owned()),
        producer_version: Some(env!("CARGO_PKG_VERSION").to_owned()),
        doc_string: Some(format!(
            "bilateral-control imitation-learning policy (model {}): {} -> {}-layer LSTM({}) -> {}; metadata JSON under '{METADATA_KEY}'",
            meta.model_kind, weights.input_size, meta.num_layers, meta.hidden_size, weights.output_size
        )),
        graph: Some(graph::build(weights)),
        metadata_props: vec![proto::StringStringEntryProto { key: Some(METADATA_KEY.to_owned()), value: Some(json) }],
        ..Default::default()
    })
}

/// The serialised ONNX model (`ModelProto`) of `weights` with `meta` in its metadata.
pub fn export(weights: &PolicyWeights, meta: &PolicyMetadata) -> Result<Vec<u8>, ExportError> {
    Ok(build_model(weights, meta)?.encode_to_vec())
}

/// Writes [`export`]'s bytes to `path` (through a temporary file in the same directory,
/// renamed into place, so a reader never sees a half-written model).
pub fn write(
    path: impl AsRef<Path>,
    weights: &PolicyWeights,
    meta: &PolicyMetadata,
) -> Result<(), ExportError> {
    write_bytes(path.as_ref(), &export(weights, meta)?)
}

/// Writes [`export_chunked`]'s bytes to `path`, as [`write`] does.
pub fn write_chunked(
    path: impl AsRef<Path>,
    weights: &ChunkWeights,
    meta: &PolicyMetadata,
) -> Result<(), ExportError> {
    write_bytes(path.as_ref(), &export_chunked(weights, meta)?)
}

fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), ExportError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".part");
    let tmp = PathBuf::from(tmp);
    let err = |source| ExportError::Write {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(&tmp, bytes).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err(e)
    })
}

/// Checks that model 3's `weights` are consistent in themselves and with `meta` (kind 3, its
/// chunk shape, width and layer count, inputs and outputs).
pub fn check_chunked(weights: &ChunkWeights, meta: &PolicyMetadata) -> Result<(), ExportError> {
    let w = weights;
    for (what, n) in [
        ("input_size", w.input_size),
        ("output_size", w.output_size),
        ("window", w.window),
        ("chunk", w.chunk),
        ("width", w.width),
        ("heads", w.heads),
        ("feed_forward", w.feed_forward),
        ("the number of encoder layers", w.layers.len()),
    ] {
        if n == 0 {
            return Err(ExportError::Empty { what });
        }
    }
    if !w.width.is_multiple_of(w.heads) {
        return Err(ExportError::Chunked(format!(
            "width {} is not a multiple of heads {}",
            w.width, w.heads
        )));
    }
    let shape = crate::policy::ChunkShape {
        window_steps: w.window,
        chunk_steps: w.chunk,
    };
    if meta.model_kind != 3 || meta.chunk != Some(shape) {
        return Err(ExportError::Chunked(format!(
            "the weights are a model 3 with window {} and chunk {}, but the metadata declares model_kind {} with chunk {:?}",
            w.window, w.chunk, meta.model_kind, meta.chunk
        )));
    }
    if w.layers.len() != meta.num_layers {
        return Err(ExportError::LayerCount {
            weights: w.layers.len(),
            meta: meta.num_layers,
        });
    }
    if w.width != meta.hidden_size {
        return Err(ExportError::HiddenSize {
            weights: w.width,
            meta: meta.hidden_size,
        });
    }
    if w.input_size != meta.inputs.len() {
        return Err(ExportError::InputCount {
            weights: w.input_size,
            meta: meta.inputs.len(),
        });
    }
    if w.output_size != meta.outputs.len() {
        return Err(ExportError::OutputCount {
            weights: w.output_size,
            meta: meta.outputs.len(),
        });
    }
    for (what, found, expected) in w.expected_lengths() {
        if found != expected {
            return Err(ExportError::Length {
                what,
                expected,
                found,
            });
        }
    }
    Ok(())
}

/// Model 3's ONNX model (stateless: `x` [1, window, inputs] in, `y` [1, chunk, outputs] out)
/// with `meta` in its metadata.
pub fn build_chunked_model(
    weights: &ChunkWeights,
    meta: &PolicyMetadata,
) -> Result<proto::ModelProto, ExportError> {
    check_chunked(weights, meta)?;
    let json = serde_json::to_string(meta)?;
    Ok(proto::ModelProto {
        ir_version: Some(IR_VERSION),
        opset_import: vec![proto::OperatorSetIdProto { domain: Some(String::new()), version: Some(OPSET) }],
        producer_name: Some(PRODUCER.to_owned()),
        producer_version: Some(env!("CARGO_PKG_VERSION").to_owned()),
        doc_string: Some(format!(
            "bilateral-control imitation-learning policy (model 3): a window of {} steps of {} inputs -> {}-layer transformer encoder (width {}) -> a chunk of {} steps of {} outputs; metadata JSON under '{METADATA_KEY}'",
            weights.window, weights.input_size, weights.layers.len(), weights.width, weights.chunk, weights.output_size
        )),
        graph: Some(chunk_graph::build(weights)),
        metadata_props: vec![proto::StringStringEntryProto { key: Some(METADATA_KEY.to_owned()), value: Some(json) }],
        ..Default::default()
    })
}

/// The serialised ONNX model of model 3's `weights` with `meta` in its metadata.
pub fn export_chunked(
    weights: &ChunkWeights,
    meta: &PolicyMetadata,
) -> Result<Vec<u8>, ExportError> {
    Ok(build_chunked_model(weights, meta)?.encode_to_vec())
}
