"""Steps a policy file with Python's onnxruntime on normalised inputs, carrying the LSTM state
from zero as the inference process does, and prints the normalised outputs as JSON: the
offline side of tests/python_policy.rs.

Usage: python3 python/tests/replay_onnxruntime.py MODEL INPUTS_JSON
(INPUTS_JSON: {"x": [[...], ...]}, one list of the model's inputs per step.)
"""

import json
import sys

import numpy as np
import onnxruntime as ort


def main(model, inputs):
    sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    shapes = {i.name: i.shape for i in sess.get_inputs()}
    h = np.zeros(shapes["initial_h"], np.float32)
    c = np.zeros(shapes["initial_c"], np.float32)
    ys = []
    for x in json.load(open(inputs))["x"]:
        x = np.asarray(x, np.float32).reshape(shapes["x"])
        y, h, c = sess.run(["y", "h_out", "c_out"], {"x": x, "initial_h": h, "initial_c": c})
        ys.append([float(v) for v in y.reshape(-1)])
    print(json.dumps({"onnxruntime": ort.__version__, "y": ys}))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: replay_onnxruntime.py MODEL INPUTS_JSON")
    main(sys.argv[1], sys.argv[2])
