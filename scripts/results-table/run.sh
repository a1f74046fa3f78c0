#!/bin/bash
# The comparison of the paper's Table "main_syn" at laptop scale: the Spectral Graphormer,
# the same without spectral filtering, the parametric baseline and multi-view METRO, trained
# on the same rendered dataset under the same budget (steps × batch), then evaluated on its
# test split. Every model trains with the cpu-small recipe (model/README.md): Adam at the
# paper's 1e-4 as the peak (from 3e-4 up, random batches collapse the network to the mean
# mesh), 20 warm-up steps, a cosine decay to 1 % at the last step, batch 8, ResNet-18 at
# 128 × 128, the images augmented photometrically. Ours is the cpu-small preset (GroupNorm,
# the last stage dilated so that the fusion's map is 26 × 26, fusion 64 channels with K
# regions per hand, the regions triangulated, one transformer layer per block, 2 heads);
# METRO keeps its own widths and the parametric baseline 50 PCA components of the right hand.
#
#   scripts/results-table/run.sh OUT [STEPS]
#   DEVICE=torch SYNTHGEN=target/tch/release/synthgen scripts/results-table/run.sh OUT
#   (libtorch's kernels, 2.5× faster on two cores: scripts/libtorch.sh builds that binary)
#
# The dataset: 1920 sequences of one frame (1920 hand placements, each a new pose, head pose,
# skin, environment, exposure and sensor noise; the test split holds a quarter of them),
# rendered at a fifth of the rig's resolution (128 × 96, what the network sees) with 4
# samples. With sequences of several frames the training frames hold fewer placements, and
# what the network learns there is the placements, not a function of the image. STEPS
# (default 1600, the budget of model/README.md's table: 9 passes over the training split) is
# also where the cosine decay ends.
#
# OUT gets the dataset (OUT/data) and one run per model (OUT/runs/M, with eval_test.json,
# whose "mean_mesh" is the trivial reference: the training split's mean mesh scored by the
# same code). Runs resume: re-running the script continues a killed one from its last
# checkpoint. Needs a build of synthgen (cargo build --release -p synthgen; SYNTHGEN=PATH
# for another binary).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=$1
steps=${2:-1600}
synthgen=${SYNTHGEN:-$here/../../target/release/synthgen}
device=${DEVICE:-cpu}
data=$out/data
if [ ! -f "$data/splits/test.json" ]; then
  "$synthgen" render --frames 1920 --sequence-length 1 --scale 0.2 --samples 4 --seed 1 --out "$data"
  "$synthgen" index "$data"
  "$synthgen" split "$data" --test 0.25
fi
mkdir -p "$out/configs"
for model in ours parametric metro-max ours-no-filter; do
  # The cosine decay ends at the run's last step.
  sed "s/^decay_steps = .*/decay_steps = $steps/" "$here/$model.toml" > "$out/configs/$model.toml"
  "$synthgen" model train --data "$data" --split train --config "$out/configs/$model.toml" --steps "$steps" \
    --checkpoint-every 100 --seed 0 --device "$device" --out "$out/runs/$model"
  "$synthgen" model eval --device "$device" --data "$data" --split test --run "$out/runs/$model" --out "$out/runs/$model/eval_test.json"
done
