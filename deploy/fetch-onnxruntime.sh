#!/usr/bin/env bash
# Fetches the ONNX Runtime shared library the runtime loads (models::runtime) from the pinned
# PyPI wheel onnxruntime==1.31.1 (CPython 3.11, manylinux_2_28 x86_64), checks the wheel's and
# the library's SHA-256, and puts the library at <repo>/target/onnxruntime/.
# Idempotent: does nothing if the library is already there with the pinned checksum.
# Usage: bash deploy/fetch-onnxruntime.sh   (needs python3 with pip, and access to PyPI)
set -euo pipefail

VERSION=1.31.1
WHEEL="onnxruntime-${VERSION}-cp311-cp311-manylinux_2_28_x86_64.whl"
WHEEL_SHA256=5752bd508126ae7c49894d3b9d2e83f0c3d487319246d04c444b393308d7ad7f
MEMBER="onnxruntime/capi/libonnxruntime.so.${VERSION}"
LIB_SHA256=fc44112fbe06d7d689c57e11d3862031f64711007e4ee020f8eed5185fd2c1d3

die() { echo "fetch-onnxruntime: error: $*" >&2; exit 1; }

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
dest_dir="${repo}/target/onnxruntime"
dest="${dest_dir}/libonnxruntime.so.${VERSION}"

command -v python3 >/dev/null || die "python3 is not installed (it runs pip to download the wheel)"
command -v sha256sum >/dev/null || die "sha256sum is not installed (coreutils)"

sha() { sha256sum "$1" | cut -d' ' -f1; }

if [[ -f "$dest" ]]; then
    if [[ "$(sha "$dest")" == "$LIB_SHA256" ]]; then
        echo "ONNX Runtime ${VERSION} already at ${dest} (checksum ok)"
        exit 0
    fi
    echo "fetch-onnxruntime: ${dest} has the wrong checksum; fetching it again" >&2
fi

python3 -m pip --version >/dev/null 2>&1 || die "python3 has no pip module (install python3-pip)"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

echo "downloading ${WHEEL} from PyPI ..."
python3 -m pip download --quiet --no-deps --only-binary=:all: \
    --python-version 3.11 --platform manylinux_2_28_x86_64 --implementation cp --abi cp311 \
    "onnxruntime==${VERSION}" -d "$tmp" \
    || die "pip could not download onnxruntime==${VERSION} (is PyPI reachable?)"

[[ -f "${tmp}/${WHEEL}" ]] || die "pip did not produce ${WHEEL}; got: $(ls "$tmp")"
got="$(sha "${tmp}/${WHEEL}")"
[[ "$got" == "$WHEEL_SHA256" ]] \
    || die "${WHEEL} has SHA-256 ${got}, expected ${WHEEL_SHA256}; refusing to use it"

mkdir -p "$dest_dir"
python3 - "${tmp}/${WHEEL}" "$MEMBER" "${tmp}/lib" <<'PY' || die "could not extract ${MEMBER} from ${WHEEL}"
import shutil, sys, zipfile
wheel, member, out = sys.argv[1:]
with zipfile.ZipFile(wheel) as z, z.open(member) as src, open(out, "wb") as dst:
    shutil.copyfileobj(src, dst)
PY
got="$(sha "${tmp}/lib")"
[[ "$got" == "$LIB_SHA256" ]] \
    || die "extracted ${MEMBER} has SHA-256 ${got}, expected ${LIB_SHA256}"
mv -f "${tmp}/lib" "$dest"
chmod 0644 "$dest"
echo "ONNX Runtime ${VERSION} installed at ${dest}"
