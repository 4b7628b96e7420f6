#!/usr/bin/env bash
# Runs the whole test command again and again, alternating a quiet machine with one whose two
# cores are loaded by two busy loops (`yes`), and prints a line per run: when it ended, the
# commit, quiet or loaded, cargo's exit code, seconds, test binaries that passed, the timing
# verdicts' host noise (the largest share of late witness deadlines they printed) and how many
# attempts were not judged, what the hypervisor took (the steal share of both CPUs over the run
# and in its worst 10 s window, from /proc/stat) and the major page faults (/proc/vmstat), the
# tests that failed. Each run's output is kept in OUT/run-I.txt, its /proc/stat samples in
# OUT/stat-I.txt.
# For the steadiness evidence of the timing verdicts (docs/measured.md, "The test command, again
# and again").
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
load=() sampler=()
trap 'kill "${load[@]}" "${sampler[@]}" 2>/dev/null || true' EXIT
majfaults() { awk '$1 == "pgmajfault" {print $2}' /proc/vmstat; }
# The steal share (percent of all CPU time) between the first and last line of a file of
# /proc/stat "cpu" lines, and the largest share between two neighbouring lines.
steal() {
    awk '{t = 0; for (i = 2; i <= 9; i++) t += $i; s = $9}
         NR == 1 {t0 = t; s0 = s}
         NR > 1 && t > pt {w = 100 * (s - ps) / (t - pt); if (w > m) m = w}
         {pt = t; ps = s}
         END {if (t > t0) printf "steal %.1f %% (worst 10 s %.1f %%)", 100 * (s - s0) / (t - t0), m; else printf "steal not measured"}' "$1"
}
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
    faults0=$(majfaults)
    head -1 /proc/stat >"$out/stat-$i.txt"
    # Bounded by the run: killed when cargo returns.
    (while sleep 10; do head -1 /proc/stat; done >>"$out/stat-$i.txt") & sampler=($!)
    rc=0
    # --show-output: what each passing test printed (every timing test's host noise) stays in
    # the run's file.
    cargo test --workspace --release --no-fail-fast -- --show-output >"$out/run-$i.txt" 2>&1 || rc=$?
    end=$(date +%s)
    ((${#load[@]})) && kill "${load[@]}"
    kill "${sampler[@]}" 2>/dev/null || true
    wait "${sampler[@]}" 2>/dev/null || true
    sampler=()
    head -1 /proc/stat >>"$out/stat-$i.txt"
    host="$(steal "$out/stat-$i.txt"), $(($(majfaults) - faults0)) major page faults"
    load=()
    ok=$(grep -c '^test result: ok' "$out/run-$i.txt" || true)
    failed=$(grep -E '^test .* FAILED$' "$out/run-$i.txt" | sed 's/^test //; s/ \.\.\. FAILED$//' | paste -sd ' ' - || true)
    # The host noise the timing tests printed: how many verdicts, the largest share, and how
    # many attempts the host left unjudged.
    noise=$(grep -o 'host noise: [0-9.]* %' "$out/run-$i.txt" | awk '{n++; if ($3 > m) m = $3} END {printf "%d timing verdicts, host noise up to %.2f %%", n, m}')
    unjudged=$(grep -c 'not judged' "$out/run-$i.txt" || true)
    echo "$(date -u +%T) run $i $(git rev-parse --short HEAD) $mode exit $rc $((end - start)) s, $ok binaries ok, $noise, $unjudged not judged, $host${failed:+, failed: $failed}"
    if ((same)); then :; elif [[ $mode == quiet ]]; then mode=loaded; else mode=quiet; fi
done
