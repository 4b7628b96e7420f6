//! Model 3's ONNX graph: the encoder of `crate::chunked` in standard operators (MatMul, Add,
//! LayerNormalization, Softmax, Transpose, Reshape, Gemm, Gather; opset 17), stateless: the
//! window in, the chunk out. Builds protobuf messages only; the caller checks the weights.
//!
//! ```text
//! x [1,H,n] --MatMul embedᵀ--Add position--> e
//! per layer: LayerNorm --MatMul/Add q,k,v--Reshape [1,H,heads,dh]--Transpose--> MatMul qkᵀ
//!            --Mul 1/√dh--Softmax--MatMul v--Transpose--Reshape [1,H,d]--MatMul/Add wo--> +e
//!            LayerNorm --MatMul/Add w1--Relu--MatMul/Add w2--> +
//! LayerNorm --Reshape [1,H·d]--Gemm head--Reshape [1,K,m]--Add (Gather x[:,H-1] --Gemm skip)--> y
//! ```

use super::graph::{float_tensor, float_value, int64_tensor, int_attr, node};
use super::proto::{
    attribute_proto::AttributeType, AttributeProto, GraphProto, NodeProto, TensorProto,
};
use crate::chunked::{ChunkWeights, Norm, NORM_EPSILON};
use crate::policy::names;

/// `m` [rows, cols] row-major, transposed to [cols, rows] (MatMul's right operand).
fn transposed(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; m.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = m[r * cols + c];
        }
    }
    t
}

fn float_attr(name: &str, f: f32) -> AttributeProto {
    AttributeProto {
        name: Some(name.to_owned()),
        r#type: Some(AttributeType::Float as i32),
        f: Some(f),
        ..Default::default()
    }
}

fn ints_attr(name: &str, ints: &[i64]) -> AttributeProto {
    AttributeProto {
        name: Some(name.to_owned()),
        r#type: Some(AttributeType::Ints as i32),
        ints: ints.to_vec(),
        ..Default::default()
    }
}

/// Nodes and initialisers as they are added.
#[derive(Default)]
struct Builder {
    nodes: Vec<NodeProto>,
    init: Vec<TensorProto>,
}

impl Builder {
    /// `input · mᵀ + b` for `m` [rows, cols]: MatMul then Add; returns the output's name.
    fn linear(&mut self, name: &str, input: &str, m: &[f32], b: &[f32], rows: usize) -> String {
        let cols = m.len() / rows;
        let (w, bias) = (format!("{name}.wt"), format!("{name}.b"));
        self.init
            .push(float_tensor(&w, &[cols, rows], &transposed(m, rows, cols)));
        self.init.push(float_tensor(&bias, &[rows], b));
        let product = format!("{name}.product");
        self.nodes.push(node(
            "MatMul",
            &format!("{name}.matmul"),
            &[input, &w],
            &[&product],
            vec![],
        ));
        let out = format!("{name}.out");
        self.nodes.push(node(
            "Add",
            &format!("{name}.add"),
            &[&product, &bias],
            &[&out],
            vec![],
        ));
        out
    }

    fn norm(&mut self, name: &str, input: &str, n: &Norm) -> String {
        let (g, b, out) = (
            format!("{name}.gain"),
            format!("{name}.offset"),
            format!("{name}.out"),
        );
        self.init.push(float_tensor(&g, &[n.gain.len()], &n.gain));
        self.init
            .push(float_tensor(&b, &[n.offset.len()], &n.offset));
        self.nodes.push(node(
            "LayerNormalization",
            name,
            &[input, &g, &b],
            &[&out],
            vec![int_attr("axis", -1), float_attr("epsilon", NORM_EPSILON)],
        ));
        out
    }

    fn op(&mut self, op: &str, name: &str, inputs: &[&str], attrs: Vec<AttributeProto>) -> String {
        let out = format!("{name}.out");
        self.nodes.push(node(op, name, inputs, &[&out], attrs));
        out
    }

    fn shape(&mut self, name: &str, dims: &[i64]) -> String {
        self.init.push(int64_tensor(name, dims));
        name.to_owned()
    }
}

/// The whole graph for consistent weights `w`.
pub(super) fn build(w: &ChunkWeights) -> GraphProto {
    let (n_in, n_out, h, k, d) = (w.input_size, w.output_size, w.window, w.chunk, w.width);
    let (heads, dh) = (w.heads, w.head_width());
    let (hi, di) = (h as i64, d as i64);
    let mut b = Builder::default();
    let split = b.shape("split_heads_shape", &[1, hi, heads as i64, dh as i64]);
    let merged = b.shape("merge_heads_shape", &[1, hi, di]);
    b.init.push(float_tensor(
        "attention_scale",
        &[],
        &[1.0 / (dh as f32).sqrt()],
    ));

    b.init.push(float_tensor(
        "embed.wt",
        &[n_in, d],
        &transposed(&w.embed_w, d, n_in),
    ));
    b.init.push(float_tensor("position", &[h, d], &w.position));
    let embedded = b.op("MatMul", "embed", &[names::X, "embed.wt"], vec![]);
    let mut e = b.op("Add", "embed_position", &[&embedded, "position"], vec![]);

    for (l, layer) in w.layers.iter().enumerate() {
        let p = format!("layer{l}");
        let a = b.norm(&format!("{p}.norm1"), &e, &layer.norm1);
        let q = b.linear(&format!("{p}.q"), &a, &layer.wq, &layer.bq, d);
        let key = b.linear(&format!("{p}.k"), &a, &layer.wk, &layer.bk, d);
        let v = b.linear(&format!("{p}.v"), &a, &layer.wv, &layer.bv, d);
        let heads_of = |b: &mut Builder, t: &str, what: &str, perm: &[i64]| {
            let r = b.op(
                "Reshape",
                &format!("{p}.{what}_split"),
                &[t, &split],
                vec![],
            );
            b.op(
                "Transpose",
                &format!("{p}.{what}_heads"),
                &[&r],
                vec![ints_attr("perm", perm)],
            )
        };
        // [1, heads, H, dh] for q and v, [1, heads, dh, H] for k.
        let qh = heads_of(&mut b, &q, "q", &[0, 2, 1, 3]);
        let kh = heads_of(&mut b, &key, "k", &[0, 2, 3, 1]);
        let vh = heads_of(&mut b, &v, "v", &[0, 2, 1, 3]);
        let scores = b.op("MatMul", &format!("{p}.scores"), &[&qh, &kh], vec![]);
        let scaled = b.op(
            "Mul",
            &format!("{p}.scaled"),
            &[&scores, "attention_scale"],
            vec![],
        );
        let weights = b.op(
            "Softmax",
            &format!("{p}.softmax"),
            &[&scaled],
            vec![int_attr("axis", -1)],
        );
        let mixed = b.op("MatMul", &format!("{p}.mixed"), &[&weights, &vh], vec![]);
        let back = b.op(
            "Transpose",
            &format!("{p}.unheads"),
            &[&mixed],
            vec![ints_attr("perm", &[0, 2, 1, 3])],
        );
        let joined = b.op("Reshape", &format!("{p}.merge"), &[&back, &merged], vec![]);
        let attended = b.linear(&format!("{p}.o"), &joined, &layer.wo, &layer.bo, d);
        let r = b.op("Add", &format!("{p}.residual1"), &[&e, &attended], vec![]);
        let n2 = b.norm(&format!("{p}.norm2"), &r, &layer.norm2);
        let f1 = b.linear(
            &format!("{p}.ff1"),
            &n2,
            &layer.w1,
            &layer.b1,
            w.feed_forward,
        );
        let relu = b.op("Relu", &format!("{p}.relu"), &[&f1], vec![]);
        let f2 = b.linear(&format!("{p}.ff2"), &relu, &layer.w2, &layer.b2, d);
        e = b.op("Add", &format!("{p}.residual2"), &[&r, &f2], vec![]);
    }

    let last = b.norm("final_norm", &e, &w.final_norm);
    let flat_shape = b.shape("flat_shape", &[1, hi * di]);
    let flat = b.op("Reshape", "flatten", &[&last, &flat_shape], vec![]);
    b.init
        .push(float_tensor("head.w", &[k * n_out, h * d], &w.head_w));
    b.init.push(float_tensor("head.b", &[k * n_out], &w.head_b));
    let head = b.op(
        "Gemm",
        "head",
        &[&flat, "head.w", "head.b"],
        vec![int_attr("transB", 1)],
    );
    let chunk_shape = b.shape("chunk_shape", &[1, k as i64, n_out as i64]);
    match &w.skip {
        None => {
            b.nodes.push(node(
                "Reshape",
                "chunk",
                &[&head, &chunk_shape],
                &[names::Y],
                vec![],
            ));
        }
        Some(skip) => {
            // y[k] += skip_w x[H-1] + skip_b: model 2's bilateral prior on the newest step.
            let chunk = b.op("Reshape", "chunk", &[&head, &chunk_shape], vec![]);
            b.init.push(int64_tensor("newest_index", &[hi - 1]));
            let newest = b.op(
                "Gather",
                "newest",
                &[names::X, "newest_index"],
                vec![int_attr("axis", 1)],
            );
            let newest_shape = b.shape("newest_shape", &[1, n_in as i64]);
            let newest_flat = b.op("Reshape", "newest_flat", &[&newest, &newest_shape], vec![]);
            b.init
                .push(float_tensor("skip.w", &[n_out, n_in], &skip.weight));
            b.init.push(float_tensor("skip.b", &[n_out], &skip.bias));
            let prior = b.op(
                "Gemm",
                "prior",
                &[&newest_flat, "skip.w", "skip.b"],
                vec![int_attr("transB", 1)],
            );
            let prior_shape = b.shape("prior_shape", &[1, 1, n_out as i64]);
            let prior3 = b.op("Reshape", "prior_row", &[&prior, &prior_shape], vec![]);
            b.nodes.push(node(
                "Add",
                "with_prior",
                &[&chunk, &prior3],
                &[names::Y],
                vec![],
            ));
        }
    }

    GraphProto {
        name: Some("bilateral_chunked_policy".to_owned()),
        doc_string: Some(format!(
            "{}-layer transformer encoder (width {d}, {heads} heads) over a window of {h} steps of {n_in} normalised inputs -> a chunk of {k} steps of {n_out} normalised outputs; stateless",
            w.layers.len()
        )),
        node: b.nodes,
        initializer: b.init,
        input: vec![float_value(names::X, &[1, h, n_in])],
        output: vec![float_value(names::Y, &[1, k, n_out])],
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transposing_swaps_rows_and_columns() {
        // [[1, 2, 3], [4, 5, 6]] -> [[1, 4], [2, 5], [3, 6]]
        assert_eq!(
            transposed(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3),
            [1.0, 4.0, 2.0, 5.0, 3.0, 6.0]
        );
    }
}
