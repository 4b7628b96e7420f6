"""Policies from PyTorch for the bilateral runtime: `conform` makes the ONNX file
`torch.onnx.export` wrote of a one-step LSTM policy into one the inference process runs
(docs/python-policies.md); `contract` holds what such a file must be (docs/policies.md)."""

from . import contract
from .contract import kind_outputs, problems, unit_of
from .export import ContractError, conform, from_torch, signal

__all__ = ["ContractError", "conform", "contract", "from_torch", "kind_outputs", "problems", "signal", "unit_of"]
