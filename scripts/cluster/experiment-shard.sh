#!/usr/bin/env bash
# One shard of a fluoreg experiment, for a SLURM job array or GNU parallel: shard I of N goes
# to OUT/shard-I (resumed if it was started before), so that a requeued or repeated task does
# only the runs it lacks. Join the shards afterwards with
#   fluoreg experiment merge OUT/shard-* --out OUT/merged
#
# Usage: experiment-shard.sh OUT PROTOCOL [fluoreg experiment flags...]
#   I = $SLURM_ARRAY_TASK_ID (1-based), N = $SLURM_ARRAY_TASK_COUNT (or $SHARDS);
#   threads = $SLURM_CPUS_PER_TASK (default 1); the binary = $FLUOREG (default: fluoreg).
set -euo pipefail
if [ "$#" -lt 2 ]; then
    echo "usage: $0 OUT PROTOCOL [experiment flags...]" >&2
    exit 2
fi
out=$1
protocol=$2
shift 2
i=${SLURM_ARRAY_TASK_ID:?"set SLURM_ARRAY_TASK_ID (1-based shard number)"}
n=${SLURM_ARRAY_TASK_COUNT:-${SHARDS:?"set SLURM_ARRAY_TASK_COUNT or SHARDS (shard count)"}}
if ! [ "$i" -ge 1 ] 2>/dev/null || ! [ "$i" -le "$n" ] 2>/dev/null; then
    echo "$0: shard $i of $n: expected 1 <= I <= N (use --array=1-N)" >&2
    exit 2
fi
mkdir -p "$out"
exec "${FLUOREG:-fluoreg}" experiment "$protocol" --shard "$i/$n" \
    --threads "${SLURM_CPUS_PER_TASK:-1}" --out "$out/shard-$i" --resume "$@"
