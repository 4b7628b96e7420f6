#!/usr/bin/env bash
# Writes every committed evaluation table again, in virtual time: the ruler under paper and hard
# conditions, the protractor and the sweep, on the development trials (seeds from 1000, which
# the committed models were tuned after) and on the held-out test trials (seeds from 50000,
# chosen once and never tuned on; files with `-test`), into models/eval/; and the tables over
# three training seeds into models/seeds/ (results-paper*.md, results-hard*.md). About 25 min of
# one CPU. Needs `cargo build --release` first.
set -euo pipefail
cd "$(dirname "$0")/../.."
bilateral="${BILATERAL:-$PWD/target/release/bilateral}"
models=models/model1.onnx,models/model2.onnx,models/model2-position-only.onnx,models/model3.onnx,models/model3-position-only.onnx
# The held-out runs keep their tables only (the figures are the development runs'), so that the
# repository does not carry a second set of pictures.
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for set in dev test; do
    out=models/eval
    suffix=""
    if [[ $set == test ]]; then
        out="$work/eval"
        suffix="-test"
    fi
    "$bilateral" eval --model "$models" --baselines --conditions paper --angles 15,45 --trials 20 \
        --trials-from "$set" --out "$out" --name "ruler-paper$suffix"
    "$bilateral" eval --model "$models" --baselines --conditions hard --angles 15,45 --trials 20 \
        --trials-from "$set" --out "$out" --name "ruler-hard$suffix"
    "$bilateral" eval --model models/model2.onnx,models/model1.onnx,models/model2-position-only.onnx,models/model3.onnx \
        --baselines --edge protractor --trials 20 --trials-from "$set" --out "$out" \
        --name "protractor-paper$suffix"
    "$bilateral" eval --model "$models" --baselines --sweep -30:90:5 --trials 10 \
        --trials-from "$set" --out "$out" --name "sweep-paper$suffix"
done
cp "$work"/eval/*.md "$work"/eval/*.json models/eval/

# Three training seeds per model: run where the seed-2 and seed-3 files sit beside copies of the
# seed-1 models, so that the JSON names them as models/seeds/README.md describes.
cp models/seeds/*.onnx models/model1.onnx models/model2.onnx models/model2-position-only.onnx models/model3.onnx "$work/"
seeds=model1.onnx,model1-seed2.onnx,model1-seed3.onnx,model2.onnx,model2-seed2.onnx,model2-seed3.onnx,model2-position-only.onnx,model2-position-only-seed2.onnx,model2-position-only-seed3.onnx,model3.onnx,model3-seed2.onnx,model3-seed3.onnx
for set in dev test; do
    suffix=""
    [[ $set == test ]] && suffix="-test"
    for conditions in paper hard; do
        (cd "$work" && "$bilateral" eval --model "$seeds" --conditions "$conditions" --angles 15,45 \
            --trials 20 --trials-from "$set" --out "$work/out" --name "results-$conditions$suffix")
        cp "$work/out/results-$conditions$suffix.md" "$work/out/results-$conditions$suffix.json" models/seeds/
    done
done
