#!/usr/bin/env bash
# What a fresh machine needs besides the Rust toolchain, all pinned:
# - ONNX Runtime's shared library from the PyPI wheel (checksums checked), for inference;
# - Python's onnx package, whose checker the tests run on exported models.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/fetch-onnxruntime.sh
if ! python3 -c 'import onnx, sys; sys.exit(0 if onnx.__version__ == "1.17.0" else 1)' 2>/dev/null; then
    python3 -m pip install --quiet --disable-pip-version-check onnx==1.17.0
fi
echo "setup: ONNX Runtime and onnx 1.17.0 ready"
