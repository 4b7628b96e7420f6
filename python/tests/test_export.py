"""The exporter and the contract in Python, on real PyTorch exports: `conform` turns the file
`torch.onnx.export` writes of a PyTorch LSTM policy into one with the contract's names, shapes
and metadata that computes what the PyTorch module computes, step by step with its state
carried; `from_torch` does the same from the module; a dynamic-axes export gets the static
shapes; what cannot conform is refused with a message naming it; and the committed JSON schema
and `contract.problems` agree with each other on the committed models and on broken records.

Run in the interop environment (deploy/setup.sh --tests):
target/python/bin/python -m unittest discover -s python/tests (tests/python_policy.rs runs it
in the test command)."""

import copy
import json
import re
import sys
import tempfile
import unittest
from pathlib import Path

import jsonschema
import numpy as np
import onnx
import onnxruntime as ort

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import bilateral_policy as bp  # noqa: E402
import policy_module  # noqa: E402

REPO = HERE.parents[1]
N_IN, HIDDEN, N_OUT, LAYERS = 9, 8, 9, 2


def model2_signals():
    inputs = [bp.signal(f"slave.{q}[{j}]", lo, hi) for q, (lo, hi) in
              (("angle", (-0.5, 0.5)), ("velocity", (-0.4, 0.4)), ("reaction_torque", (-0.3, 0.3))) for j in range(3)]
    outputs = [bp.signal(n, -0.5, 0.5) for n in bp.kind_outputs(2)]
    return inputs, outputs


def steps(model, names, xs, layers=LAYERS):
    """`model` stepped by Python's onnxruntime one input at a time, the state carried from zero;
    `names` are its (x, h, c) inputs."""
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    h = c = np.zeros((layers, 1, HIDDEN), np.float32)
    ys = []
    for x in xs:
        y, h, c = sess.run(None, {names[0]: np.asarray(x, np.float32).reshape(1, 1, -1), names[1]: h, names[2]: c})
        ys.append(y.reshape(-1))
    return np.array(ys)


def metadata(model):
    return json.loads(next(p.value for p in model.metadata_props if p.key == bp.contract.METADATA_KEY))


def dims(v):
    return [d.dim_value if d.HasField("dim_value") else d.dim_param for d in v.type.tensor_type.shape.dim]


class Conform(unittest.TestCase):
    def setUp(self):
        self.policy = policy_module.seeded(N_IN, HIDDEN, N_OUT, LAYERS, seed=7)
        self.raw = policy_module.export(self.policy)
        self.inputs, self.outputs = model2_signals()
        self.xs = np.random.default_rng(4).uniform(0, 1, (30, N_IN))

    def conform(self, model=None, **kw):
        args = dict(kind=2, inputs=self.inputs, outputs=self.outputs, data_hash="unit test")
        args.update(kw)
        return bp.conform(self.raw if model is None else model, **args)

    def test_names_shapes_and_metadata_follow_the_contract_and_it_computes_what_pytorch_does(self):
        self.assertEqual([i.name for i in self.raw.graph.input], ["obs", "h0", "c0"])
        self.assertEqual(dims(self.raw.graph.output[0]), [1, 1, 9])
        m = self.conform()
        self.assertEqual([(i.name, dims(i)) for i in m.graph.input],
                         [("x", [1, 1, 9]), ("initial_h", [2, 1, 8]), ("initial_c", [2, 1, 8])])
        self.assertEqual([(o.name, dims(o)) for o in m.graph.output],
                         [("y", [1, 9]), ("h_out", [2, 1, 8]), ("c_out", [2, 1, 8])])
        meta = metadata(m)
        self.assertEqual(bp.problems(meta), [])
        jsonschema.Draft202012Validator(bp.contract.load_schema()).validate(meta)
        self.assertEqual((meta["hidden_size"], meta["num_layers"], meta["model_kind"]), (8, 2, 2))
        got = steps(m, bp.contract.INPUTS, self.xs)
        want = np.array(policy_module.step_torch(self.policy, self.xs))
        self.assertLess(np.abs(got - want).max(), 1e-5)
        # Not a constant: the outputs follow the inputs and the carried state.
        self.assertGreater(np.abs(got - got[0]).max(), 1e-3)

    def test_from_torch_and_a_dynamic_axes_export_give_the_same_file_contract(self):
        with tempfile.TemporaryDirectory() as d:
            out = Path(d) / "p.onnx"
            bp.from_torch(self.policy, n_inputs=N_IN, kind=2, inputs=self.inputs, outputs=self.outputs,
                          data_hash="unit test", out=out)
            a = onnx.load(str(out))
        dynamic = policy_module.export(self.policy, dynamic=True)
        self.assertEqual(dims(dynamic.graph.input[0])[0], "batch")
        b = self.conform(dynamic)
        for m in (a, b):
            self.assertEqual(dims(m.graph.input[0]), [1, 1, 9])
            self.assertEqual(dims(m.graph.output[0]), [1, 9])
            np.testing.assert_allclose(steps(m, bp.contract.INPUTS, self.xs),
                                       steps(self.conform(), bp.contract.INPUTS, self.xs), atol=1e-6)

    def test_io_names_map_inputs_given_in_another_order(self):
        m = self.conform(io_names={"x": "obs", "initial_h": "h0", "initial_c": "c0",
                                   "y": "action", "h_out": "hn", "c_out": "cn"})
        self.assertEqual([i.name for i in m.graph.input], ["x", "initial_h", "initial_c"])
        with self.assertRaisesRegex(bp.ContractError, "maps 'x' to 'input', which is not among the file's inputs"):
            self.conform(io_names={"x": "input", "initial_h": "h0", "initial_c": "c0",
                                   "y": "action", "h_out": "hn", "c_out": "cn"})

    def test_what_cannot_conform_is_refused_naming_it(self):
        wrong_order = list(reversed(self.outputs))
        deg = copy.deepcopy(self.inputs)
        deg[0]["unit"] = "deg"
        flat = copy.deepcopy(self.inputs)
        flat[1]["max"] = flat[1]["min"]
        cases = [
            (dict(outputs=wrong_order), "model 2 outputs exactly"),
            (dict(inputs=deg), "input 'slave.angle[0]' has unit 'deg'"),
            (dict(inputs=flat), "input 'slave.angle[1]' has range"),
            (dict(kind=3), "model_kind is 3"),
            (dict(inputs=self.inputs[:6]), "the first LSTM takes 9 values, but the metadata lists 6 inputs"),
            (dict(kind=1, outputs=[bp.signal(n, -0.02, 0.02) for n in bp.kind_outputs(1)]),
             "the network's output has shape [1, 1, 9], but the metadata lists 3 outputs"),
        ]
        for kw, message in cases:
            with self.subTest(message=message), self.assertRaisesRegex(bp.ContractError, re.escape(message)):
                self.conform(**kw)


class SchemaAndChecksAgree(unittest.TestCase):
    def test_on_the_committed_models_and_on_broken_records(self):
        validator = jsonschema.Draft202012Validator(bp.contract.load_schema())
        for name in ("model1.onnx", "model2.onnx", "model2-position-only.onnx"):
            meta = metadata(onnx.load(str(REPO / "models" / name)))
            self.assertEqual(bp.problems(meta), [], name)
            self.assertEqual([e.message for e in validator.iter_errors(meta)], [], name)
        good = metadata(onnx.load(str(REPO / "models/model2.onnx")))
        breaks = {
            "unit": lambda m: m["inputs"][0].update(unit="deg"),
            "name": lambda m: m["inputs"][0].update(name="slave.angle[3]"),
            "output order": lambda m: m["outputs"].reverse(),
            "kind": lambda m: m.update(model_kind=4),
            "period": lambda m: m.update(policy_period_s=0),
            "unknown field": lambda m: m.update(input_mean=True),
            "missing field": lambda m: m.pop("hidden_size"),
            "schema version": lambda m: m.update(schema_version=2),
        }
        for what, brk in breaks.items():
            meta = copy.deepcopy(good)
            brk(meta)
            with self.subTest(what):
                self.assertNotEqual(bp.problems(meta), [])
                self.assertNotEqual(list(validator.iter_errors(meta)), [])


if __name__ == "__main__":
    unittest.main()
