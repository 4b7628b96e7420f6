"""Writes the files of the PyTorch interop test (tests/python_policy.rs) into OUT_DIR:

- raw.onnx: what torch.onnx.export writes for a 2-layer, 16-unit batch-first PyTorch LSTM with a
  linear head (policy_module.py), its inputs and outputs named as a PyTorch user would
  (obs, h0, c0 -> action, hn, cn), with no metadata: what `bilateral model check` refuses;
- policy.onnx: raw.onnx made conforming by `bilateral_policy.conform`, a model 2 (the master's
  angle, velocity and reaction torque from the slave's) with the paper's normalisation ranges;
  its head's bias holds the master at TARGET_RAD at rest with no force, its small weights let
  the state move the command by a few mrad, so every command depends on its input.

Usage: python3 python/tests/make_policy.py OUT_DIR
"""

import json
import sys
from pathlib import Path

import onnx
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import bilateral_policy as bp  # noqa: E402
import policy_module  # noqa: E402

#: The master angle the policy commands (rad): inside the demonstrations' ranges.
TARGET_RAD = (0.1, 0.3, 0.07)


def ranges_from(model):
    """The ranges of the committed model 2, by signal name, so the test's policy uses the same."""
    meta = json.loads(next(p.value for p in onnx.load(str(model)).metadata_props if p.key == bp.contract.METADATA_KEY))
    return {s["name"]: (s["min"], s["max"]) for s in meta["inputs"] + meta["outputs"]}


def main(out):
    out.mkdir(parents=True, exist_ok=True)
    ranges = ranges_from(HERE.parents[1] / "models/model2.onnx")
    quantities = ("angle", "velocity", "reaction_torque")
    inputs = [bp.signal(f"slave.{q}[{j}]", *ranges[f"slave.{q}[{j}]"]) for q in quantities for j in range(3)]
    outputs = [bp.signal(n, *ranges[n]) for n in bp.kind_outputs(2)]
    at_rest = list(TARGET_RAD) + [0.0] * 6
    bias = [(v - s["min"]) / (s["max"] - s["min"]) for v, s in zip(at_rest, outputs)]
    policy = policy_module.seeded(9, 16, 9, 2, seed=2026)
    with torch.no_grad():
        policy.head.weight.mul_(0.01)
        policy.head.bias.copy_(torch.tensor(bias))
    raw = policy_module.export(policy)
    onnx.save(raw, str(out / "raw.onnx"))
    bp.conform(raw, kind=2, inputs=inputs, outputs=outputs, input_mean_over_period=True,
               data_hash="tests/python_policy.rs: a PyTorch LSTM with a small head",
               out=out / "policy.onnx")
    print(json.dumps({"target_rad": TARGET_RAD, "files": ["raw.onnx", "policy.onnx"]}))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: make_policy.py OUT_DIR")
    main(Path(sys.argv[1]))
