"""Turning a one-step recurrent policy from PyTorch (a `torch.nn.Module`, or the ONNX file
`torch.onnx.export` wrote of one) into a file the runtime's inference process runs: the
graph's inputs and outputs renamed to the contract's (`x`, `initial_h`, `initial_c` in;
`y`, `h_out`, `c_out` out), `y` reshaped to [1, outputs] (PyTorch's `nn.Linear` after a
batch-first `nn.LSTM` gives [1, 1, outputs]), every input and output given the static shape
the runtime feeds and reads, and the `bilateral.policy` metadata record written and checked.
"""

import io
import json

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from . import contract


class ContractError(ValueError):
    """The model or its description cannot be made into a conforming policy; the message says
    what is wrong and what to do."""


def signal(name, lo, hi, unit=None):
    """One metadata signal: `name` (ARM.QUANTITY[J]), its range in SI units, and its unit
    (the quantity's SI unit if not given)."""
    unit = unit if unit is not None else contract.unit_of(name)
    return {"name": name, "unit": unit, "min": float(lo), "max": float(hi)}


def conform(model, *, kind, inputs, outputs, out=None, policy_period_s=0.02, horizon_s=0.02,
            input_mean_over_period=False, data_hash="", io_names=None):
    """Returns (and writes to `out`, if given) `model` made into a conforming policy.

    model: an `onnx.ModelProto`, or the path of an ONNX file, of a one-step LSTM policy with
        three inputs (the step's input [1, 1, n], the hidden and the cell state
        [layers, 1, hidden]) and three outputs (the step's output, the next hidden and cell
        state), as `torch.onnx.export` writes for a module `forward(x, h0, c0) -> (y, h, c)`.
    kind: 1 (outputs: the slave's torque reference) or 2 (the master's angle, velocity and
        reaction torque).
    inputs, outputs: the metadata signals of x's and y's values, in order (see `signal`); the
        output names must be the kind's (`contract.kind_outputs`).
    io_names: which of the file's inputs and outputs are x, initial_h, initial_c, y, h_out and
        c_out, as a dict from the contract's name to the file's; by position if not given.
    Raises ContractError saying what is wrong.
    """
    if not isinstance(model, onnx.ModelProto):
        model = onnx.load(str(model))
    m = onnx.ModelProto()
    m.CopyFrom(model)
    g = m.graph
    weights = {t.name for t in g.initializer}
    graph_inputs = [i for i in g.input if i.name not in weights]
    if len(graph_inputs) != 3 or len(g.output) != 3:
        raise ContractError(
            f"the graph has inputs {[i.name for i in graph_inputs]} and outputs {[o.name for o in g.output]}: "
            "a one-step LSTM policy has 3 of each (input, hidden, cell in; output, hidden, cell out); "
            "export forward(x, h0, c0) -> (y, h, c)")
    mapping = _mapping(io_names, graph_inputs, g.output)
    lstm = [n for n in g.node if n.op_type == "LSTM"]
    if not lstm:
        raise ContractError("the graph has no LSTM node: the runtime carries an LSTM's state between steps")
    hidden = {a.i for n in lstm for a in n.attribute if a.name == "hidden_size"}
    if len(hidden) != 1:
        raise ContractError(f"the LSTM layers have hidden sizes {sorted(hidden)}: the runtime carries one [layers, 1, hidden] state")
    hidden, layers = hidden.pop(), len(lstm)
    n_in, n_out = len(inputs), len(outputs)

    _check_sizes(m, g, mapping, lstm[0], n_in, n_out, layers, hidden)
    _rename(g, mapping)
    # y as [1, n_out]: the runtime reads one row.
    y = next(o for o in g.output if o.name == "y")
    dims = [d.dim_value if d.HasField("dim_value") else None for d in y.type.tensor_type.shape.dim]
    if dims != [1, n_out]:
        _rename(g, {"y": "y_unshaped"}, outputs_too=True)
        shape = numpy_helper.from_array(_int64([1, n_out]), name="y_shape")
        g.initializer.append(shape)
        g.node.append(helper.make_node("Reshape", ["y_unshaped", "y_shape"], ["y"], name="conform_y"))
        out_y = next(o for o in g.output if o.name == "y_unshaped")
        out_y.name = "y"
    state = [layers, 1, hidden]
    shapes = {"x": [1, 1, n_in], "initial_h": state, "initial_c": state,
              "y": [1, n_out], "h_out": state, "c_out": state}
    for v in list(g.input) + list(g.output):
        if v.name in shapes:
            v.type.CopyFrom(helper.make_tensor_type_proto(TensorProto.FLOAT, shapes[v.name]))
    # The file's own inferred shapes would contradict the static ones after the reshape.
    del g.value_info[:]

    meta = {
        "metadata_version": contract.METADATA_VERSION,
        "model_kind": kind,
        "schema_version": contract.SCHEMA_VERSION,
        "policy_period_s": float(policy_period_s),
        "horizon_s": float(horizon_s),
        "input_mean_over_period": bool(input_mean_over_period),
        "inputs": list(inputs),
        "outputs": list(outputs),
        "data_hash": str(data_hash),
        "hidden_size": hidden,
        "num_layers": layers,
    }
    wrong = contract.problems(meta)
    if wrong:
        raise ContractError("the metadata breaks the contract:\n  " + "\n  ".join(wrong))
    kept = [p for p in m.metadata_props if p.key != contract.METADATA_KEY]
    del m.metadata_props[:]
    m.metadata_props.extend(kept)
    m.metadata_props.append(onnx.StringStringEntryProto(key=contract.METADATA_KEY, value=json.dumps(meta)))
    try:
        onnx.checker.check_model(m, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as e:
        raise ContractError(f"the conformed graph does not check (do x's {n_in} and y's {n_out} values "
                            f"match the network?): {e}") from e
    if out is not None:
        onnx.save(m, str(out))
    return m


def from_torch(module, *, n_inputs, kind, inputs, outputs, out=None, opset=17, **kw):
    """Exports `module` (forward(x, h0, c0) -> (y, h, c), a batch-first `nn.LSTM` inside) with
    `torch.onnx.export` (TorchScript exporter, opset `opset`) and conforms the file (see
    `conform`). Needs torch (the tests use 2.5.1: docs/python-policies.md)."""
    import torch  # noqa: PLC0415 - only this function needs it

    lstm = next((m for m in module.modules() if isinstance(m, torch.nn.LSTM)), None)
    if lstm is None:
        raise ContractError("the module has no torch.nn.LSTM")
    state = torch.zeros(lstm.num_layers, 1, lstm.hidden_size)
    buf = io.BytesIO()
    torch.onnx.export(module, (torch.zeros(1, 1, n_inputs), state, state), buf,
                      input_names=list(contract.INPUTS), output_names=list(contract.OUTPUTS),
                      opset_version=opset, dynamo=False)
    return conform(onnx.load_from_string(buf.getvalue()), kind=kind, inputs=inputs, outputs=outputs,
                   out=out, **kw)


def _check_sizes(m, g, mapping, first_lstm, n_in, n_out, layers, hidden):
    """Errors unless the network takes `n_in` values and gives `n_out`: the first LSTM's input
    size, and y's size by ONNX shape inference with the inputs' static shapes."""
    w = next((t for t in g.initializer if t.name == first_lstm.input[1]), None)
    if w is not None and len(w.dims) == 3 and w.dims[2] != n_in:
        raise ContractError(f"the first LSTM takes {w.dims[2]} values, but the metadata lists {n_in} inputs: "
                            "list one input signal per value of x")
    probe = onnx.ModelProto()
    probe.CopyFrom(m)
    state = [layers, 1, hidden]
    theirs = {ours: name for name, ours in mapping.items()}
    for v in probe.graph.input:
        if v.name == theirs["x"]:
            v.type.CopyFrom(helper.make_tensor_type_proto(TensorProto.FLOAT, [1, 1, n_in]))
        elif v.name in (theirs["initial_h"], theirs["initial_c"]):
            v.type.CopyFrom(helper.make_tensor_type_proto(TensorProto.FLOAT, state))
    for o in probe.graph.output:
        o.type.tensor_type.ClearField("shape")
    inferred = onnx.shape_inference.infer_shapes(probe)
    y = next(o for o in list(inferred.graph.output) + list(inferred.graph.value_info) if o.name == theirs["y"])
    dims = [d.dim_value if d.HasField("dim_value") else None for d in y.type.tensor_type.shape.dim]
    if dims and None not in dims and int(np.prod(dims)) != n_out:
        raise ContractError(f"the network's output has shape {dims}, but the metadata lists {n_out} outputs: "
                            f"make the network's last layer give {n_out} values, one per output signal")


def _int64(values):
    return np.array(values, dtype=np.int64)


def _mapping(io_names, graph_inputs, graph_outputs):
    found_in = [i.name for i in graph_inputs]
    found_out = [o.name for o in graph_outputs]
    if io_names is None:
        return dict(zip(found_in, contract.INPUTS)) | dict(zip(found_out, contract.OUTPUTS))
    want = set(contract.INPUTS + contract.OUTPUTS)
    if set(io_names) != want:
        raise ContractError(f"io_names names {sorted(io_names)}: give the file's name for each of {sorted(want)}")
    mapping = {}
    for ours, theirs in io_names.items():
        side = found_in if ours in contract.INPUTS else found_out
        if theirs not in side:
            raise ContractError(f"io_names maps {ours!r} to {theirs!r}, which is not among the file's "
                                f"{'inputs' if ours in contract.INPUTS else 'outputs'} {side}")
        mapping[theirs] = ours
    return mapping


def _rename(g, mapping, outputs_too=True):
    """Renames values of graph `g` (inputs, outputs, node inputs and outputs) by `mapping`."""
    if not mapping:
        return
    for v in list(g.input) + (list(g.output) if outputs_too else []):
        v.name = mapping.get(v.name, v.name)
    for n in g.node:
        n.input[:] = [mapping.get(x, x) for x in n.input]
        n.output[:] = [mapping.get(x, x) for x in n.output]
