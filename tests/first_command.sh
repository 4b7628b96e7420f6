#!/usr/bin/env bash
# Times the README's first command as a newcomer meets it: a fresh clone of this repository (the
# committed HEAD) into a new directory, then the README's first command run there, from the start
# of `deploy/setup.sh` to the printed result. Prints the total, the setup-and-build part and the
# result line; keeps the clone's logs (setup.log, build.log, run.log) for a look. The crates come
# from cargo's registry cache if it has them, as on any machine that built Rust before.
# For docs/measured.md, "The first command on a fresh clone".
#
#   bash tests/first_command.sh [DIR]     # DIR: where to clone (default: a new temporary one)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
dir="${1:-$(mktemp -d /tmp/bilateral-first-XXXXXX)}"
git clone -q "$repo" "$dir/clone"
cd "$dir/clone"
# The first `bash deploy/setup.sh && cargo build --release && ...` line of the README.
first=$(grep -m1 '^bash deploy/setup.sh && cargo build --release && ' README.md)
[[ -n $first ]] || { echo "first_command.sh: no first command in README.md" >&2; exit 2; }
setup=${first%%&& cargo build*}
rest=${first#*cargo build --release && }
unset CARGO_TARGET_DIR BILATERAL_ONNXRUNTIME
start=$(date +%s.%N)
rc=0
{ eval "$setup" >setup.log 2>&1 && cargo build --release >build.log 2>&1; } || rc=$?
built=$(date +%s.%N)
((rc == 0)) && { eval "$rest" >run.log 2>&1 || rc=$?; }
end=$(date +%s.%N)
echo "first command at $(git rev-parse --short HEAD): exit $rc, $(echo "$end - $start" | bc) s from clone to result ($(echo "$built - $start" | bc) s setup and build)"
grep -m1 ' drew ' run.log 2>/dev/null || tail -3 build.log
echo "logs in $dir/clone (setup.log, build.log, run.log)"
exit "$rc"
