#!/usr/bin/env bash
# Runs the whole test command again and again, alternating a quiet machine with one whose two
# cores are loaded by two busy loops (`yes`), and prints a line per run: when it ended, the
# commit, quiet or loaded, cargo's exit code, seconds, test binaries that passed, the tests that
# failed. Each run's output is kept in OUT/run-I.txt. For the steadiness evidence of the timing
# verdicts (docs/measured.md, "The test command, again and again").
#
#   bash tests/repeat.sh [--runs N] [--first quiet|loaded] [--same] [--out DIR]
#
# --same keeps every run in the first run's mode instead of alternating.
#
# A file OUT/stop ends it after the current run. Needs the release build of the workspace
# (`cargo build --release --workspace --all-targets`) so the runs time tests, not compiling.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=10 mode=quiet out=target/repeat same=0
while (($#)); do
    case $1 in
    --runs) runs=$2; shift 2 ;;
    --first) mode=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --same) same=1; shift ;;
    *) echo "repeat.sh: unknown argument '$1' (--runs N, --first quiet|loaded, --same, --out DIR)" >&2; exit 2 ;;
    esac
done
[[ $runs =~ ^[1-9][0-9]*$ ]] || { echo "repeat.sh: --runs wants a positive count, not '$runs'" >&2; exit 2; }
[[ $mode == quiet || $mode == loaded ]] || { echo "repeat.sh: --first is quiet or loaded, not '$mode'" >&2; exit 2; }
mkdir -p "$out"
load=()
trap 'kill "${load[@]}" 2>/dev/null || true' EXIT
for i in $(seq 1 "$runs"); do
    if [[ -e $out/stop ]]; then
        echo "$(date -u +%T) stopped before run $i"
        break
    fi
    load=()
    if [[ $mode == loaded ]]; then
        yes >/dev/null & load+=($!)
        yes >/dev/null & load+=($!)
    fi
    start=$(date +%s)
    rc=0
    cargo test --workspace --release --no-fail-fast >"$out/run-$i.txt" 2>&1 || rc=$?
    end=$(date +%s)
    ((${#load[@]})) && kill "${load[@]}"
    load=()
    ok=$(grep -c '^test result: ok' "$out/run-$i.txt" || true)
    failed=$(grep -E '^test .* FAILED$' "$out/run-$i.txt" | sed 's/^test //; s/ \.\.\. FAILED$//' | paste -sd ' ' - || true)
    echo "$(date -u +%T) run $i $(git rev-parse --short HEAD) $mode exit $rc $((end - start)) s, $ok binaries ok${failed:+, failed: $failed}"
    if ((same)); then :; elif [[ $mode == quiet ]]; then mode=loaded; else mode=quiet; fi
done
