#!/bin/bash
# Render a synthgen dataset as a Slurm job array into one shared directory.
#
#   sbatch --array=0-63 scripts/slurm/render.sbatch /shared/data --frames 1M [render options…]
#
# Each array task renders the sequences s with s % ARRAY_SIZE == task index (synthgen reads
# SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT itself), so any range works: 0-63, 1-64,
# 0-630:10. Re-submitting the same command resumes: finished shards are checked and
# skipped, interrupted ones redone. Every task must get the same options. When all tasks
# are done, index the dataset (the dependent job at the end does it):
#
#   jobid=$(sbatch --parsable --array=0-63 scripts/slurm/render.sbatch /shared/data --frames 1M)
#   sbatch --dependency=afterok:$jobid --wrap "synthgen index /shared/data --require-complete"
#
#SBATCH --job-name=synthgen-render
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=24:00:00
#SBATCH --output=synthgen-render-%A_%a.log
#SBATCH --requeue

set -euo pipefail

if [[ $# -lt 1 ]]; then
    echo "usage: sbatch --array=0-N $0 OUTPUT_DIR [synthgen render options…]" >&2
    exit 2
fi
out=$1
shift
# SYNTHGEN: the synthgen command (default: the one on PATH), split into words, so that nodes
# without synthgen can run the container image's (scripts/container/Containerfile), e.g. with
# SYNTHGEN="apptainer exec --nv /shared/synthgen.sif synthgen" after
# `apptainer build /shared/synthgen.sif docker-daemon://synthgen:optix`.
read -ra synthgen <<< "${SYNTHGEN:-synthgen}"

echo "task ${SLURM_ARRAY_TASK_ID:-?} of ${SLURM_ARRAY_TASK_COUNT:-?} on $(hostname), output $out"
exec "${synthgen[@]}" render --out "$out" "$@"
