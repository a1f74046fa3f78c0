#!/usr/bin/env bash
# The training step of `synthgen model train` beside PyTorch's on the same network, one after
# the other on this machine in this run: the median seconds per step of each (from step 3 on),
# its peak resident memory, and each synthgen device's ratio to PyTorch.
#
#   scripts/bench-train-step.sh SYNTHGEN DATA CONFIG -- PYTORCH COMMAND...
#
# SYNTHGEN   the binary; one built by scripts/libtorch.sh also offers `--device torch`
# DATA       a rendered dataset (any size: the images are resized to the configuration's)
# CONFIG     a training configuration, e.g. `synthgen model config --preset paper` with the
#            batch_size to measure
# PYTORCH…   the reference's timing command for the same network, e.g.
#            python graphormer.py time --model ours --backbone resnet50 --res 224 --batch 2
#            --views 2 --steps 5 --threads 2 (it prints "median S s/step")
# DEVICES    environment: the synthgen devices to time (default "cpu torch"), STEPS (default 8).
set -euo pipefail
[ $# -ge 5 ] && [ "$4" = "--" ] || { sed -n '2,15p' "$0" >&2; exit 2; }
synthgen=$1 data=$2 config=$3
shift 4
steps=${STEPS:-8}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Peak resident memory (MiB) of a command whose output goes to $work/out.
measure() {
  /usr/bin/time -f '%M' -o "$work/rss" "$@" > "$work/out" 2>&1 || { cat "$work/out" >&2; exit 1; }
  echo $(( $(tail -1 "$work/rss") / 1024 ))
}

rss=$(measure "$@")
reference=$(sed -n 's/^median \([0-9.]*\) s\/step.*/\1/p' "$work/out")
[ -n "$reference" ] || { echo "no 'median … s/step' line from: $*" >&2; cat "$work/out" >&2; exit 1; }
echo "| candidate | s/step | × PyTorch | peak RSS |"
echo "|---|---|---|---|"
echo "| PyTorch ($*) | $reference | 1.00 | $rss MiB |"
for device in ${DEVICES:-cpu torch}; do
  rm -rf "$work/run"
  rss=$(measure "$synthgen" model train --data "$data" --config "$config" --steps "$steps" \
    --checkpoint-every 1000000 --device "$device" --out "$work/run")
  median=$(python3 -c '
import json, statistics, sys
seconds = [json.loads(l)["seconds"] for l in open(sys.argv[1])][2:]
print(f"{statistics.median(seconds):.3f}")' "$work/run/metrics.jsonl")
  ratio=$(python3 -c "print(f'{$median / $reference:.2f}')")
  echo "| synthgen --device $device | $median | $ratio | $rss MiB |"
done
echo
echo "(scripts/bench-train-step.sh $synthgen $data $config -- $*; STEPS=$steps, $(nproc) cores)"
