#!/bin/bash
# Slurm integration test of sharded rendering (issue 5).
#
# Installs Debian's slurm-wlm and munge when missing, starts a one-node Slurm cluster on
# this machine (as root), renders a tiny labels-only dataset as a job array of 4 tasks
# through scripts/slurm/render.sbatch into one shared directory, indexes it, renders the
# same dataset with one local process, and checks that both are byte-identical. It stops
# every daemon it started, whatever happens.
#
#   sudo tests/slurm/run_array_test.sh            # builds synthgen with cargo
#   SYNTHGEN=/path/to/synthgen sudo -E tests/slurm/run_array_test.sh
#
# Needs root (Slurm daemons, apt-get). Exit status 0 only when the datasets are identical.

set -euo pipefail

repo=$(cd "$(dirname "$0")/../.." && pwd)
if [[ $(id -u) -ne 0 ]]; then
    echo "error: run as root (it starts munged, slurmctld and slurmd)" >&2
    exit 2
fi

# --- dependencies -------------------------------------------------------------------
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    echo "installing slurm-wlm and munge (apt-get)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi
if [[ -z ${SYNTHGEN:-} ]]; then
    export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$repo/target-slurm-test}
    (cd "$repo" && cargo build -q -p synthgen --bin synthgen)
    SYNTHGEN=$CARGO_TARGET_DIR/debug/synthgen
fi
export SYNTHGEN

work=$(mktemp -d /tmp/synthgen-slurm.XXXXXX)
chmod 755 "$work"
pids=()
cleanup() {
    local status=$?
    # Stop only what this script started, by process id.
    for pid in "${pids[@]}"; do
        kill "$pid" 2>/dev/null || true
    done
    for pid in "${pids[@]}"; do
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    done
    if [[ $status -ne 0 ]]; then
        echo "--- FAILED; logs in $work" >&2
        tail -n 20 "$work"/*.log >&2 || true
    else
        rm -rf "$work"
    fi
    exit $status
}
trap cleanup EXIT

# --- munge ----------------------------------------------------------------------------
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    if [[ ! -s /etc/munge/munge.key ]]; then
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    fi
    chown munge:munge /etc/munge/munge.key
    chmod 400 /etc/munge/munge.key
    mkdir -p /run/munge /var/lib/munge /var/log/munge
    chown munge:munge /run/munge /var/lib/munge /var/log/munge
    chmod 755 /run/munge
    runuser -u munge -- /usr/sbin/munged --pid-file=/run/munge/munged.pid
    for _ in $(seq 50); do [[ -s /run/munge/munged.pid ]] && break; sleep 0.1; done
    pids+=("$(cat /run/munge/munged.pid)")
    munge -n | unmunge >/dev/null
fi

# --- a one-node cluster -----------------------------------------------------------------
node=$(hostname)
cpus=$(nproc)
memory=$(awk '/MemTotal/ {print int($2 / 1024)}' /proc/meminfo)
mkdir -p "$work/state" "$work/spool"
export SLURM_CONF=$work/slurm.conf
cat >"$SLURM_CONF" <<CONF
ClusterName=synthgen-test
SlurmctldHost=$node
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/pgid
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
NodeName=$node CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld -i
for _ in $(seq 100); do [[ -s $work/slurmctld.pid ]] && break; sleep 0.1; done
pids+=("$(cat "$work/slurmctld.pid")")
slurmd
for _ in $(seq 100); do [[ -s $work/slurmd.pid ]] && break; sleep 0.1; done
pids+=("$(cat "$work/slurmd.pid")")
for _ in $(seq 120); do
    state=$(sinfo -h -n "$node" -o %t 2>/dev/null || true)
    [[ $state == idle ]] && break
    sleep 0.5
done
[[ $state == idle ]] || { echo "error: node $node is '$state', not idle" >&2; exit 1; }
echo "slurm cluster up: $node, $cpus CPUs"

# --- the same tiny dataset, by 4 array tasks and by one process ---------------------------
# 7 sequences of 5 frames (the last one 2 frames), so the tasks own 2, 2, 2 and 1.
render_args=(--labels-only --frames 32 --sequence-length 5 --seed 11)

sbatch --wait --array=0-3 --cpus-per-task=1 --mem=256M --time=10 \
    --output="$work/task-%a.log" \
    "$repo/scripts/slurm/render.sbatch" "$work/array" "${render_args[@]}"
"$SYNTHGEN" index "$work/array" --require-complete
grep -h "^task " "$work"/task-*.log

"$SYNTHGEN" render --out "$work/local" "${render_args[@]}" >"$work/local.log" 2>&1
"$SYNTHGEN" index "$work/local" --require-complete >/dev/null

# --- identical? ---------------------------------------------------------------------
diff -r "$work/array/shards" "$work/local/shards"
cmp "$work/array/shardindex.json" "$work/local/shardindex.json"
cmp "$work/array/dataset.json" "$work/local/dataset.json"
shards=$(ls "$work/array/shards" | wc -l)
[[ $shards -eq 7 ]] || { echo "error: $shards shards, expected 7" >&2; exit 1; }
echo "OK: the 4-task Slurm array and one local process made identical datasets ($shards shards)"
