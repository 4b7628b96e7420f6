#!/usr/bin/env bash
# What a fresh machine needs besides the Rust toolchain, all pinned:
# - ONNX Runtime's shared library from the PyPI wheel (checksums checked), for inference;
# - Python's onnx package, whose checker the tests run on exported models, and Python's MCAP
#   reader with its protobuf support, with which a test reads an episode as docs/processes.md
#   shows;
# - with --tests only (the README's test command): a Python virtual environment at
#   target/python with PyTorch, LeRobot's dataset package, onnxruntime and jsonschema
#   (deploy/python-interop.txt, every package pinned; about 6 GB, 4-5 min from PyPI here), in
#   which the interop tests export a PyTorch policy, run it through Python's onnxruntime and
#   read an exported LeRobot dataset back (docs/python-policies.md, docs/lerobot.md);
# - systemd-analyze (Debian's systemd package), with which the tests verify deploy/systemd/, and
#   debootstrap and systemd-nspawn (systemd-container), with which they boot the deployment.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."
tests=0
for arg in "$@"; do
    case $arg in
    --tests) tests=1 ;;
    *) echo "setup: unknown argument '$arg' (--tests: also what only the tests need)" >&2; exit 2 ;;
    esac
done
bash deploy/fetch-onnxruntime.sh
if ! python3 -c 'import onnx, sys; sys.exit(0 if onnx.__version__ == "1.17.0" else 1)' 2>/dev/null; then
    python3 -m pip install --quiet --disable-pip-version-check onnx==1.17.0
fi
if ! python3 -c 'import mcap, mcap_protobuf, sys; from importlib.metadata import version as v; sys.exit(0 if (v("mcap"), v("mcap-protobuf-support")) == ("1.6.0", "0.6.0") else 1)' 2>/dev/null; then
    python3 -m pip install --quiet --disable-pip-version-check \
        mcap==1.6.0 mcap-protobuf-support==0.6.0 zstandard==0.26.0 lz4==4.4.5
fi
venv=target/python
want="$(sha256sum deploy/python-interop.txt | cut -d' ' -f1)"
if ((tests)) && [[ "$(cat "$venv/.requirements-sha256" 2>/dev/null)" != "$want" ]]; then
    echo "setup: installing the interop environment into $venv (deploy/python-interop.txt; a few minutes) ..."
    rm -rf "$venv"
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r deploy/python-interop.txt
    echo "$want" >"$venv/.requirements-sha256"
fi
# Debian packages the tests need: systemd-analyze verifies the units (tests/systemd.rs);
# debootstrap and systemd-nspawn build and boot the Debian root file system in which
# tests/systemd_boot.rs runs the deployment under a real systemd.
declare -A package_of=([systemd-analyze]=systemd [debootstrap]="debootstrap debian-archive-keyring" [systemd-nspawn]=systemd-container)
missing=()
for tool in systemd-analyze debootstrap systemd-nspawn; do
    # shellcheck disable=SC2206 # a tool may need two packages
    command -v "$tool" >/dev/null || missing+=(${package_of[$tool]})
done
if ((${#missing[@]})); then
    if [[ $EUID -eq 0 ]] && command -v apt-get >/dev/null; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
    else
        # Not fatal: the simulator and most tests run without them; the systemd tests fail
        # with this same advice.
        echo "setup: warning: Debian packages missing, which the systemd tests need: ${missing[*]};" \
            "run this script as root on Debian, or install them (apt-get install ${missing[*]})" >&2
        echo "setup: ONNX Runtime and onnx 1.17.0 ready"
        exit 0
    fi
fi
echo "setup: ONNX Runtime, onnx 1.17.0, Python mcap 1.6.0, the interop environment (target/python), systemd-analyze, debootstrap and systemd-nspawn ready"
