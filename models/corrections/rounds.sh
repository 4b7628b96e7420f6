#!/usr/bin/env bash
# Correction rounds (DAgger with the virtual corrector, issue 33), in virtual time, all of it
# from the committed model 2 (round 0):
#
#   1. the 15 demonstrations model 2 was trained on, recorded again (JSON, as they were);
#   2. round r = 1, 2: assisted runs of round r-1's model at the training inclinations
#      (0, 30, 60 deg, 4 seeds each from 20000 + 1000 (r-1), hard conditions), the runs the
#      corrector took over in written to corrections/ (every round's are kept: DAgger aggregates);
#      model r trained from scratch on the demonstrations and every correction so far, with
#      model 2's own settings and seed;
#   3. rounds 0, 1, 2 on the held-out test trials (seeds from 50000), hard conditions, 15 and
#      45 deg, 20 trials each: autonomous (`bilateral eval`: clean success, excursions after the
#      line) and assisted (`bilateral assist`: the corrector's takeovers and the controller's
#      interventions per run).
#
# Writes OUT (default models/corrections/): model2-round1.onnx and model2-round2.onnx with their
# cards, the assisted runs of each round (round-R-assist-training.json, round-R-assist-test.json)
# and the evaluation (eval/, JSON and Markdown). CORRECTION_WEIGHT (default 1) sets
# `training.correction_weight`. About 15 min of one CPU (training is most of it). Needs
# `cargo build --release` first.
set -euo pipefail
cd "$(dirname "$0")/../.."
bilateral="${BILATERAL:-$PWD/target/release/bilateral}"
out=$(realpath -m "${OUT:-models/corrections}")
repo=$PWD
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
printf '[logger]\nencoding = "json"\n' > "$work/json.toml"
printf '[training]\ncorrection_weight = %s\n' "${CORRECTION_WEIGHT:-1}" > "$work/train.toml"
# The data by relative names, so that the cards name `demos/` and `corrections/`.
cd "$work"
"$bilateral" --config json.toml record --fast --angle 0,30,60 --count 5 --seconds 18 \
    --out demos > /dev/null
mkdir -p corrections "$out/eval"
models=("$repo/models/model2.onnx")
for round in 1 2; do
    previous=${models[-1]}
    seed=$((20000 + 1000 * (round - 1)))
    "$bilateral" assist --model "$previous" --angles 0,30,60 --runs 4 --seed "$seed" \
        --conditions hard --out corrections --prefix "r$round" --json \
        > "$out/round-$((round - 1))-assist-training.json"
    "$bilateral" --config train.toml train --model 2 --data demos --corrections corrections \
        --round "$round" --out "$out/model2-round$round.onnx"
    models+=("$out/model2-round$round.onnx")
done
list=$(IFS=,; echo "${models[*]}")
"$bilateral" eval --model "$list" --conditions hard --angles 15,45 --trials 20 \
    --trials-from test --out "$out/eval" --name rounds-hard-test
# The tables only: the figures of the evaluation's trials stay out of the repository.
rm -f "$out/eval/"*.png
for i in 0 1 2; do
    "$bilateral" assist --model "${models[$i]}" --angles 15,45 --runs 20 --seed 50000 \
        --conditions hard --json > "$out/round-$i-assist-test.json"
done
"$bilateral" rounds --eval "$out/eval/rounds-hard-test.json" \
    --assist "$out/round-0-assist-test.json,$out/round-1-assist-test.json,$out/round-2-assist-test.json" \
    --out "$out" --caption "Correction rounds from the committed model 2 (\`models/corrections/rounds.sh\`, training.correction_weight = ${CORRECTION_WEIGHT:-1}): held-out test trials (seeds from 50000), hard conditions, 20 trials per angle. Autonomous: \`bilateral eval\`; assisted: \`bilateral assist\` on the same seeds, the virtual corrector at the master."
echo "wrote $out"
