#!/usr/bin/env bash
# One shard of a fluoreg experiment: a SLURM job array task (one task per shard), or run
# directly (GNU parallel, a loop). Shard I of N goes to OUT/shard-I and is resumed if it was
# started before, so that a requeued or resubmitted task does only the runs it lacks.
#
#   FLUOREG=$PWD/target/release/fluoreg sbatch --array=1-8 scripts/cluster/experiment.sbatch \
#       results/chest two-view --runs 400 --volume ct.nii.gz --optimizers mrf,simplex
#   # one task again (its shard count from --shards, SHARDS, else the array's size):
#   FLUOREG=... sbatch --array=2 scripts/cluster/experiment.sbatch --shards 8 results/chest ...
#   # when every task has ended (refused while runs are missing):
#   fluoreg experiment merge results/chest/shard-* --out results/chest/merged
#
# Usage: experiment.sbatch [--shards N] OUT PROTOCOL [fluoreg experiment flags...]
#   I = $SLURM_ARRAY_TASK_ID (1-based); N = --shards, else $SHARDS, else
#   $SLURM_ARRAY_TASK_COUNT; threads = $SLURM_CPUS_PER_TASK (1 unless sbatch is given
#   --cpus-per-task); the binary = $FLUOREG, else `fluoreg` on PATH. sbatch passes the
#   environment on, and runs a copy of this script: it needs no other file of the repository,
#   so it works from any folder. Paths in OUT and the flags are as seen from the folder sbatch
#   was run in (SLURM starts the task there).
#SBATCH --job-name=fluoreg-experiment
#SBATCH --cpus-per-task=1
#SBATCH --time=04:00:00
#SBATCH --output=fluoreg-experiment-%A_%a.log
#SBATCH --open-mode=append
set -euo pipefail
usage() {
    echo "usage: experiment.sbatch [--shards N] OUT PROTOCOL [experiment flags...]" >&2
    exit 2
}
shards=${SHARDS:-}
if [ "${1:-}" = "--shards" ]; then
    [ "$#" -ge 2 ] || usage
    shards=$2
    shift 2
fi
[ "$#" -ge 2 ] || usage
out=$1
protocol=$2
shift 2
i=${SLURM_ARRAY_TASK_ID:-}
n=${shards:-${SLURM_ARRAY_TASK_COUNT:-}}
if [ -z "$i" ] || [ -z "$n" ]; then
    echo "experiment.sbatch: set SLURM_ARRAY_TASK_ID (the 1-based shard number, sbatch --array" \
        "sets it) and the shard count (--shards N, SHARDS or sbatch --array=1-N)" >&2
    exit 2
fi
if ! [ "$i" -ge 1 ] 2>/dev/null || ! [ "$i" -le "$n" ] 2>/dev/null; then
    echo "experiment.sbatch: shard $i of $n: expected 1 <= I <= N (--array=1-N, or give" \
        "--shards N when resubmitting one task)" >&2
    exit 2
fi
fluoreg=${FLUOREG:-fluoreg}
if ! command -v "$fluoreg" > /dev/null; then
    echo "experiment.sbatch: cannot run '$fluoreg': set FLUOREG to the binary's path" \
        "(FLUOREG=\$PWD/target/release/fluoreg sbatch ...) or put fluoreg on PATH" >&2
    exit 2
fi
echo "experiment.sbatch: shard $i of $n into $out/shard-$i on ${SLURM_CPUS_PER_TASK:-1}" \
    "thread(s), $(date -u +%FT%TZ), host $(hostname)"
mkdir -p "$out"
exec "$fluoreg" experiment "$protocol" --shard "$i/$n" \
    --threads "${SLURM_CPUS_PER_TASK:-1}" --out "$out/shard-$i" --resume "$@"
