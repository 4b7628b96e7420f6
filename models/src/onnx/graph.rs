//! The policy's ONNX graph: one LSTM op per layer with the state split per layer and
//! concatenated back, and a Gemm for the linear layer. Builds protobuf messages only; the
//! weights are checked by the caller (`super::check`) before they get here.
//!
//! ```text
//! initial_h --Split--> h0_k     x --LSTM_0--> Y_0 --Squeeze(1)--> LSTM_1 ... LSTM_{L-1}
//! initial_c --Split--> c0_k     Y_h_k --Concat--> h_out, Y_c_k --Concat--> c_out
//! Y_h_{L-1} --Reshape [1,H]--> Gemm(transB=1, linear) --> y
//! ```

use super::proto::{
    attribute_proto::AttributeType, tensor_proto::DataType, tensor_shape_proto, type_proto,
    AttributeProto, GraphProto, NodeProto, TensorProto, TensorShapeProto, TypeProto,
    ValueInfoProto,
};
use crate::policy::{names, PolicyWeights};

/// ONNX stores LSTM gates as i, o, f, c; PyTorch and candle as i, f, g, o. Block `j` of the
/// ONNX layout is block `GATE_ORDER[j]` of the PyTorch one.
const GATE_ORDER: [usize; 4] = [0, 3, 1, 2];

/// Reorders the four `rows`-row blocks of a [4 * rows, cols] row-major matrix (or vector with
/// `cols` = 1) from PyTorch's gate order to ONNX's.
pub(super) fn reorder_gates(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let block = rows * cols;
    GATE_ORDER
        .iter()
        .flat_map(|&g| m[g * block..(g + 1) * block].iter().copied())
        .collect()
}

pub(super) fn float_tensor(name: &str, dims: &[usize], data: &[f32]) -> TensorProto {
    debug_assert_eq!(dims.iter().product::<usize>(), data.len());
    TensorProto {
        name: Some(name.to_owned()),
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: Some(DataType::Float as i32),
        raw_data: Some(data.iter().flat_map(|v| v.to_le_bytes()).collect()),
        ..Default::default()
    }
}

pub(super) fn int64_tensor(name: &str, data: &[i64]) -> TensorProto {
    TensorProto {
        name: Some(name.to_owned()),
        dims: vec![data.len() as i64],
        data_type: Some(DataType::Int64 as i32),
        int64_data: data.to_vec(),
        ..Default::default()
    }
}

pub(super) fn float_value(name: &str, dims: &[usize]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|&d| tensor_shape_proto::Dimension {
            value: Some(tensor_shape_proto::dimension::Value::DimValue(d as i64)),
            ..Default::default()
        })
        .collect();
    ValueInfoProto {
        name: Some(name.to_owned()),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: Some(DataType::Float as i32),
                shape: Some(TensorShapeProto { dim }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

pub(super) fn int_attr(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: Some(name.to_owned()),
        r#type: Some(AttributeType::Int as i32),
        i: Some(i),
        ..Default::default()
    }
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

pub(super) fn node(
    op: &str,
    name: &str,
    inputs: &[&str],
    outputs: &[&str],
    attrs: Vec<AttributeProto>,
) -> NodeProto {
    NodeProto {
        op_type: Some(op.to_owned()),
        name: Some(name.to_owned()),
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: outputs.iter().map(|s| s.to_string()).collect(),
        attribute: attrs,
        ..Default::default()
    }
}

/// The whole graph for consistent weights `w`.
pub(super) fn build(w: &PolicyWeights) -> GraphProto {
    let (n_in, h, n_layers, n_out) = (w.input_size, w.hidden_size, w.layers.len(), w.output_size);
    let mut init = vec![
        int64_tensor("split_layers", &vec![1; n_layers]),
        int64_tensor("squeeze_axes", &[1]),
        int64_tensor("last_h_shape", &[1, h as i64]),
    ];
    let h0: Vec<String> = (0..n_layers).map(|k| format!("h0_{k}")).collect();
    let c0: Vec<String> = (0..n_layers).map(|k| format!("c0_{k}")).collect();
    let mut nodes = vec![
        node(
            "Split",
            "split_h",
            &[names::H0, "split_layers"],
            &refs(&h0),
            vec![int_attr("axis", 0)],
        ),
        node(
            "Split",
            "split_c",
            &[names::C0, "split_layers"],
            &refs(&c0),
            vec![int_attr("axis", 0)],
        ),
    ];
    let mut layer_input = names::X.to_owned();
    let (mut yh, mut yc) = (Vec::new(), Vec::new());
    for (k, layer) in w.layers.iter().enumerate() {
        let k_in = if k == 0 { n_in } else { h };
        let (wn, rn, bn) = (format!("W_{k}"), format!("R_{k}"), format!("B_{k}"));
        init.push(float_tensor(
            &wn,
            &[1, 4 * h, k_in],
            &reorder_gates(&layer.w_ih, h, k_in),
        ));
        init.push(float_tensor(
            &rn,
            &[1, 4 * h, h],
            &reorder_gates(&layer.w_hh, h, h),
        ));
        let mut b = reorder_gates(&layer.b_ih, h, 1);
        b.extend(reorder_gates(&layer.b_hh, h, 1));
        init.push(float_tensor(&bn, &[1, 8 * h], &b));
        let last = k + 1 == n_layers;
        let y = if last {
            String::new()
        } else {
            format!("Y_{k}")
        };
        let (y_h, y_c) = (format!("Y_h_{k}"), format!("Y_c_{k}"));
        nodes.push(node(
            "LSTM",
            &format!("lstm_{k}"),
            &[&layer_input, &wn, &rn, &bn, "", &h0[k], &c0[k]],
            &[&y, &y_h, &y_c],
            vec![int_attr("hidden_size", h as i64)],
        ));
        if !last {
            let squeezed = format!("X_{}", k + 1);
            nodes.push(node(
                "Squeeze",
                &format!("squeeze_{k}"),
                &[&y, "squeeze_axes"],
                &[&squeezed],
                vec![],
            ));
            layer_input = squeezed;
        }
        yh.push(y_h);
        yc.push(y_c);
    }
    nodes.push(node(
        "Concat",
        "concat_h",
        &refs(&yh),
        &[names::H1],
        vec![int_attr("axis", 0)],
    ));
    nodes.push(node(
        "Concat",
        "concat_c",
        &refs(&yc),
        &[names::C1],
        vec![int_attr("axis", 0)],
    ));
    let last_h = &yh[n_layers - 1];
    nodes.push(node(
        "Reshape",
        "last_h",
        &[last_h, "last_h_shape"],
        &["last_h_flat"],
        vec![],
    ));
    init.push(float_tensor("linear_w", &[n_out, h], &w.linear_w));
    init.push(float_tensor("linear_b", &[n_out], &w.linear_b));
    let linear_out = if w.skip.is_some() {
        "linear_y"
    } else {
        names::Y
    };
    nodes.push(node(
        "Gemm",
        "linear",
        &["last_h_flat", "linear_w", "linear_b"],
        &[linear_out],
        vec![int_attr("transB", 1)],
    ));
    if let Some(skip) = &w.skip {
        // y = linear(h) + skip_w x + skip_b: the fixed prior, see `policy::Skip`.
        init.push(int64_tensor("x_shape", &[1, n_in as i64]));
        init.push(float_tensor("skip_w", &[n_out, n_in], &skip.weight));
        init.push(float_tensor("skip_b", &[n_out], &skip.bias));
        nodes.push(node(
            "Reshape",
            "x_flat",
            &[names::X, "x_shape"],
            &["x_flat"],
            vec![],
        ));
        nodes.push(node(
            "Gemm",
            "skip",
            &["x_flat", "skip_w", "skip_b"],
            &["skip_y"],
            vec![int_attr("transB", 1)],
        ));
        nodes.push(node(
            "Add",
            "prior",
            &[linear_out, "skip_y"],
            &[names::Y],
            vec![],
        ));
    }

    GraphProto {
        name: Some("bilateral_policy".to_owned()),
        doc_string: Some(format!(
            "{n_layers}-layer LSTM({h}) and linear layer, one step per call: {n_in} normalised inputs -> {n_out} normalised outputs, with the state carried in initial_h/initial_c -> h_out/c_out"
        )),
        node: nodes,
        initializer: init,
        input: vec![
            float_value(names::X, &[1, 1, n_in]),
            float_value(names::H0, &[n_layers, 1, h]),
            float_value(names::C0, &[n_layers, 1, h]),
        ],
        output: vec![
            float_value(names::Y, &[1, n_out]),
            float_value(names::H1, &[n_layers, 1, h]),
            float_value(names::C1, &[n_layers, 1, h]),
        ],
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gate_blocks_go_to_onnx_order() {
        // Blocks i, f, g, o of two rows and one column each.
        let m = [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5];
        assert_eq!(
            reorder_gates(&m, 2, 1),
            [1.0, 1.5, 4.0, 4.5, 2.0, 2.5, 3.0, 3.5]
        );
    }
}
