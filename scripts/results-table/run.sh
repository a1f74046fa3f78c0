#!/bin/bash
# The comparison of the paper's Table "main_syn" at laptop scale: the Spectral Graphormer,
# the same without spectral filtering, the parametric baseline and multi-view METRO, trained
# on the same rendered dataset under the same budget (steps × batch), then evaluated on its
# test split. The configs here are `synthgen model config --backbone resnet18 --image-size 64
# --batch-size 8 --model M` with one transformer layer per block, no dropout (a short run)
# and, for the parametric baseline, 50 PCA components (its PCA sees 25 % of 300 meshes).
#
#   scripts/results-table/run.sh OUT [STEPS]
#
# OUT gets the dataset (OUT/data) and one run per model (OUT/runs/M, with eval_test.json,
# whose "mean_mesh" is the trivial reference: the training split's mean mesh scored by the
# same code). Needs a release build of synthgen (cargo build --release).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=$1
steps=${2:-200}
synthgen=${SYNTHGEN:-$here/../../target/release/synthgen}
data=$out/data
if [ ! -f "$data/splits/test.json" ]; then
  "$synthgen" render --frames 400 --sequence-length 10 --scale 0.25 --samples 8 --seed 1 --out "$data"
  "$synthgen" index "$data"
  "$synthgen" split "$data" --test 0.25
fi
for model in ours ours-no-filter parametric metro-max; do
  "$synthgen" model train --data "$data" --split train --config "$here/$model.toml" --steps "$steps" \
    --checkpoint-every 50 --seed 0 --out "$out/runs/$model"
  "$synthgen" model eval --data "$data" --split test --run "$out/runs/$model" --out "$out/runs/$model/eval_test.json"
done
