#!/usr/bin/env bash
# What a fresh machine needs besides the Rust toolchain, all pinned:
# - ONNX Runtime's shared library from the PyPI wheel (checksums checked), for inference;
# - Python's onnx package, whose checker the tests run on exported models;
# - systemd-analyze (Debian's systemd package), with which the tests verify deploy/systemd/.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/fetch-onnxruntime.sh
if ! python3 -c 'import onnx, sys; sys.exit(0 if onnx.__version__ == "1.17.0" else 1)' 2>/dev/null; then
    python3 -m pip install --quiet --disable-pip-version-check onnx==1.17.0
fi
if ! command -v systemd-analyze >/dev/null; then
    if [[ $EUID -eq 0 ]] && command -v apt-get >/dev/null; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq systemd
    else
        echo "setup: systemd-analyze is missing; install Debian's systemd package (tests/systemd.rs needs it)" >&2
    fi
fi
echo "setup: ONNX Runtime, onnx 1.17.0 and systemd-analyze ready"
