#!/bin/bash
# The comparison of the paper's Table "main_syn" at laptop scale: the Spectral Graphormer,
# the same without spectral filtering, the parametric baseline and multi-view METRO, trained
# on the same rendered dataset under the same budget (steps × batch), then evaluated on its
# test split. Every model trains with the cpu-small recipe (model/README.md): Adam at the
# paper's 1e-4 as the peak (from 3e-4 up, random batches collapse the network to the mean
# mesh), 20 warm-up steps, a cosine decay to 1 % at the last step, batch 8, ResNet-18 at
# 128 × 128 (the rendered 64 × 48 upsampled: the fusion's map is then 10 × 10, not 2 × 2).
# Ours is the cpu-small preset (GroupNorm, fusion 64 channels with K regions per hand, one
# transformer layer per block, 2 heads); METRO keeps its own widths and the parametric
# baseline 50 PCA components of the right hand.
#
#   scripts/results-table/run.sh OUT [STEPS]
#
# The dataset: 640 frames in sequences of 4 (160 hand placements; the test split holds a
# quarter of the sequences), rendered at a tenth of the rig's resolution (64 × 48, what the
# network sees) with 4 samples.
#
# OUT gets the dataset (OUT/data) and one run per model (OUT/runs/M, with eval_test.json,
# whose "mean_mesh" is the trivial reference: the training split's mean mesh scored by the
# same code). Needs a release build of synthgen (cargo build --release).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=$1
steps=${2:-500}
synthgen=${SYNTHGEN:-$here/../../target/release/synthgen}
data=$out/data
if [ ! -f "$data/splits/test.json" ]; then
  "$synthgen" render --frames 640 --sequence-length 4 --scale 0.1 --samples 4 --seed 1 --out "$data"
  "$synthgen" index "$data"
  "$synthgen" split "$data" --test 0.25
fi
mkdir -p "$out/configs"
for model in ours parametric metro-max ours-no-filter; do
  # The cosine decay ends at the run's last step.
  sed "s/^decay_steps = .*/decay_steps = $steps/" "$here/$model.toml" > "$out/configs/$model.toml"
  "$synthgen" model train --data "$data" --split train --config "$out/configs/$model.toml" --steps "$steps" \
    --checkpoint-every 50 --seed 0 --out "$out/runs/$model"
  "$synthgen" model eval --data "$data" --split test --run "$out/runs/$model" --out "$out/runs/$model/eval_test.json"
done
