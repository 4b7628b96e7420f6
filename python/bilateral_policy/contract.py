"""The policy contract of docs/policies.md, as data: the metadata key, the graph's names, the
outputs each kind must have in order, the unit of every quantity, and a check of a metadata
record that says what is wrong with it. The JSON schema beside the Rust crate
(models/onnx-policy/schema/bilateral.policy.v1.json) says the same for a JSON validator; the
inference process and `bilateral model check` are the judges."""

import json
import math
import re
from pathlib import Path

METADATA_KEY = "bilateral.policy"
METADATA_VERSION = 1
#: The version of the runtime's sample frames a policy must be trained on.
SCHEMA_VERSION = 1

#: The graph's inputs, in the order the exporter maps a foreign file's inputs onto them.
INPUTS = ("x", "initial_h", "initial_c")
#: The graph's outputs, in the order the exporter maps a foreign file's outputs onto them.
OUTPUTS = ("y", "h_out", "c_out")

#: The SI unit of each quantity of an arm's state.
UNITS = {
    "angle": "rad",
    "velocity": "rad/s",
    "reaction_torque": "N.m",
    "torque_reference": "N.m",
}

_NAME = re.compile(r"^(master|slave)\.(angle|velocity|reaction_torque|torque_reference)\[([0-2])\]$")


def kind_outputs(kind):
    """The output names model `kind` must have, in order (1: the slave's torque reference;
    2: the master's angle, velocity and reaction torque)."""
    if kind == 1:
        return [f"slave.torque_reference[{j}]" for j in range(3)]
    if kind == 2:
        return [f"master.{q}[{j}]" for q in ("angle", "velocity", "reaction_torque") for j in range(3)]
    raise ValueError(f"model kind {kind!r} is not 1 (slave torque reference) or 2 (master command)")


def unit_of(name):
    """The unit a signal called `name` must have, or None if the name is not ARM.QUANTITY[J]."""
    m = _NAME.match(name)
    return UNITS[m.group(2)] if m else None


def schema_path():
    """The committed JSON schema of the metadata record (in a source checkout)."""
    return Path(__file__).resolve().parents[2] / "models/onnx-policy/schema/bilateral.policy.v1.json"


def load_schema():
    """The committed JSON schema, parsed."""
    return json.loads(schema_path().read_text())


def problems(meta):
    """Every way `meta` (a dict) breaks the contract, each a sentence with the fix; empty if none."""
    out = []
    known = {
        "metadata_version", "model_kind", "schema_version", "policy_period_s", "horizon_s",
        "input_mean_over_period", "inputs", "outputs", "data_hash", "hidden_size", "num_layers",
    }
    for key in sorted(set(meta) - known):
        out.append(f"unknown field '{key}': remove it (the record has no such field)")
    for key in sorted(known - set(meta) - {"metadata_version", "input_mean_over_period"}):
        out.append(f"field '{key}' is missing: add it (docs/policies.md)")
    if meta.get("metadata_version", METADATA_VERSION) != METADATA_VERSION:
        out.append(f"metadata_version is {meta['metadata_version']!r}: this runtime reads {METADATA_VERSION}")
    kind = meta.get("model_kind")
    if kind not in (1, 2):
        out.append(f"model_kind is {kind!r}: use 1 (slave torque reference) or 2 (master command)")
    if "schema_version" in meta and meta["schema_version"] != SCHEMA_VERSION:
        out.append(f"schema_version is {meta['schema_version']!r}: this runtime's frames are version {SCHEMA_VERSION}")
    period = meta.get("policy_period_s")
    if "policy_period_s" in meta and not (_number(period) and period > 0):
        out.append(f"policy_period_s is {period!r}: a period in seconds above 0 (0.02 by default)")
    horizon = meta.get("horizon_s")
    if "horizon_s" in meta and not (_number(horizon) and horizon >= 0):
        out.append(f"horizon_s is {horizon!r}: how far ahead the outputs are, in seconds, 0 or more")
    for key in ("hidden_size", "num_layers"):
        v = meta.get(key)
        if key in meta and not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            out.append(f"{key} is {v!r}: a whole number of 1 or more (the LSTM state's shape)")
    inputs = meta.get("inputs", [])
    if "inputs" in meta and not inputs:
        out.append("inputs is empty: list the control-state fields x holds, in order")
    for side, signals in (("input", inputs), ("output", meta.get("outputs", []))):
        for s in signals:
            out.extend(_signal_problems(side, s))
    if kind in (1, 2) and "outputs" in meta:
        want = kind_outputs(kind)
        found = [s.get("name") for s in meta["outputs"]]
        if found != want:
            out.append(f"outputs are {found}: model {kind} outputs exactly {want}, in that order")
    return out


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _signal_problems(side, s):
    name = s.get("name")
    want = unit_of(name) if isinstance(name, str) else None
    if want is None:
        return [f"{side} '{name}' is not ARM.QUANTITY[J] (ARM master or slave; QUANTITY angle, velocity, "
                "reaction_torque or torque_reference; J 0, 1 or 2): name a field of the control state"]
    out = []
    if s.get("unit") != want:
        out.append(f"{side} '{name}' has unit {s.get('unit')!r}: the runtime's {name.split('.')[1].split('[')[0]} "
                   f"is in {want}; convert the range to {want} and write unit '{want}'")
    lo, hi = s.get("min"), s.get("max")
    if not (_number(lo) and _number(hi) and lo < hi):
        out.append(f"{side} '{name}' has range [{lo!r}, {hi!r}]: min and max are finite with min < max "
                   "(the values that normalise to 0 and 1)")
    return out
